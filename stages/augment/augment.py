"""Sample N augmented references from one reference with the env's own augmentation function
(`stages.common.augmentation.augment_frame`), and plot them."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from stages.common import augmentation as aug
from stages.common.geometry import reference_object_velocities

OUT_FIELDS = ("qpos", "object_pos", "object_quat", "object_lin_vel", "object_ang_vel", "object_keypoints",
              "wrist_pos", "wrist_quat")


def reference_frames(arrays: dict) -> dict:
    """The per-frame arrays `augment_frame` reads, with the env's object velocities
    (`reference_object_velocities`: central differences, zero while the object rests)."""
    lin, ang = reference_object_velocities(np.asarray(arrays["t"], float), np.asarray(arrays["object_pos"], float),
                                           np.asarray(arrays["object_quat"], float), arrays["object_keypoints"])
    keys = ("qpos", "wrist_pos", "wrist_quat", "object_pos", "object_quat", "object_keypoints")
    frames = {k: jnp.asarray(np.asarray(arrays[k], np.float64), jnp.float32) for k in keys}
    frames["object_lin_vel"] = jnp.asarray(lin, jnp.float32)
    frames["object_ang_vel"] = jnp.asarray(ang, jnp.float32)
    return frames


def augment_reference(arrays: dict, meta: dict, chain: aug.WristChain, object_qadr: int, num: int, seed: int,
                      max_dxy: float = 0.05, max_dpsi: float = float(np.deg2rad(30.0))) -> dict:
    """N augmented copies of a reference: {t, blend_weight, dp, dpsi, <OUT_FIELDS> (N, T, ...)}."""
    t = np.asarray(arrays["t"], np.float64)
    t_rel = jnp.asarray(t - t[0], jnp.float32)
    pick = int(meta["pickup_index"])
    use = max(int(meta["use_index"]), pick)
    t_pick, t_use = jnp.float32(t[pick] - t[0]), jnp.float32(t[use] - t[0])
    frames = reference_frames(arrays)
    keys = jax.random.split(jax.random.PRNGKey(seed), num)
    offs = jax.vmap(lambda k: aug.sample_offsets(k, max_dxy, max_dpsi))(keys)

    def one(off):
        return jax.vmap(lambda f, ti: aug.augment_frame(f, ti, t_pick, t_use, off, chain, object_qadr))(frames, t_rel)

    out = jax.jit(jax.vmap(one))(offs)
    res = {k: np.asarray(out[k], np.float64) for k in OUT_FIELDS}
    res["t"] = t
    res["blend_weight"] = np.asarray(aug.blend_weight(t_rel, t_pick, t_use), np.float64)
    res["dp"] = np.asarray(offs.dp, np.float64)
    res["dpsi"] = np.asarray(offs.dpsi, np.float64)
    return res


def plot_augmented(res: dict, arrays: dict, meta: dict, path: str | Path) -> Path:
    """Top view of the object and wrist paths (reference in black) and the blend weight."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(11, 4.6))
    ax = axs[0]
    n = res["object_pos"].shape[0]
    cmap = plt.get_cmap("viridis")
    for i in range(n):
        c = cmap(i / max(n - 1, 1))
        ax.plot(res["object_pos"][i, :, 0], res["object_pos"][i, :, 1], color=c, lw=1.0, alpha=0.8)
        ax.plot(res["wrist_pos"][i, :, 0], res["wrist_pos"][i, :, 1], color=c, lw=0.6, ls="--", alpha=0.6)
        ax.plot(*res["object_pos"][i, 0, :2], "o", color=c, ms=3)
    ref_p = np.asarray(arrays["object_pos"])
    ref_w = np.asarray(arrays["wrist_pos"])
    ax.plot(ref_p[:, 0], ref_p[:, 1], "k-", lw=2, label="reference object")
    ax.plot(ref_w[:, 0], ref_w[:, 1], "k--", lw=1.5, label="reference wrist")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{meta.get('task', '')}-{meta.get('hand', '')}: {n} augmented references (top view)")
    ax.legend(loc="best", fontsize=8)
    ax = axs[1]
    ax.plot(res["t"], res["blend_weight"], "k-", lw=2, label="w(t)")
    for i in range(n):
        ax.plot(res["t"], res["blend_weight"] * np.rad2deg(res["dpsi"][i]) / 30.0, color=cmap(i / max(n - 1, 1)),
                lw=0.8, alpha=0.7)
    ax.axvline(res["t"][int(meta["pickup_index"])], color="gray", ls=":", label="pickup")
    ax.axvline(res["t"][int(meta["use_index"])], color="gray", ls="-.", label="use")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("w(t); w dpsi / 30 deg (colours)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, format="png")
    plt.close(fig)
    return path
