"""PNG plots of references: per-frame penetration, Laplacian energy and joint trajectories, the
interaction mesh of one frame (matplotlib 3D), and side-by-side comparisons."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stages.common.artifacts import atomic_path

COMPARE_PNG = "compare.png"
TRAJECTORIES_PNG = "trajectories.png"


def mesh_png(frame: int) -> str:
    """File name of the interaction-mesh plot of ``frame``."""
    return f"mesh_frame{frame:05d}.png"


def reference_pngs(frame: int) -> list[str]:
    """File names `plot_reference` writes for ``frame`` (so a CLI can refuse them before any work)."""
    return [TRAJECTORIES_PNG, mesh_png(frame)]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path, force: bool) -> Path:
    """Save ``fig`` as a PNG atomically; refuse an existing file unless ``force``."""
    try:
        with atomic_path(path, force) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
    finally:
        plt.close(fig)
    return path


def plot_reference(arrays: dict, meta: dict, frame: int, out_dir: str | Path, force: bool = False) -> list[Path]:
    from .mesh import InteractionMesh

    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(arrays["t"])
    paths = []

    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(t, 1e3 * np.asarray(arrays["max_penetration"]))
    ax[0].set_ylabel("max penetration [mm]")
    ax[1].semilogy(t, np.maximum(np.asarray(arrays["laplacian_energy"], float), 1e-16))
    ax[1].set_ylabel("Laplacian energy [m^2]")
    jp = np.asarray(arrays["joint_pos"])
    for j in range(jp.shape[1]):
        ax[2].plot(t, jp[:, j], lw=0.8, label=meta["joint_names"][j] if j < len(meta["joint_names"]) else None)
    ax[2].set_ylabel("joint [rad]")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        for k, c in (("pickup_index", "g"), ("use_index", "r")):
            if k in meta and meta[k] < len(t):
                a.axvline(t[meta[k]], color=c, ls="--", lw=0.8)
    if jp.shape[1] <= 20:
        ax[2].legend(fontsize=6, ncol=4)
    fig.suptitle(f"{meta['task']} / {meta['hand']} / {meta['method']}")
    fig.tight_layout()
    paths.append(_save(plt, fig, out / TRAJECTORIES_PNG, force))

    k = int(np.clip(frame, 0, len(t) - 1))
    okp, hkp, rkp = (np.asarray(arrays[n])[k] for n in ("object_keypoints", "human_keypoints", "robot_keypoints"))
    mesh = InteractionMesh(okp, hkp)
    fig = plt.figure(figsize=(12, 6))
    for i, (title, pts) in enumerate((("source (object + human)", mesh.source),
                                      ("target (object + robot)", mesh.target(rkp)))):
        a = fig.add_subplot(1, 2, i + 1, projection="3d")
        for e0, e1 in mesh.edges:
            a.plot(*pts[[e0, e1]].T, color="0.7", lw=0.4)
        a.scatter(*pts[:mesh.num_object].T, s=6, c="tab:blue", label="object")
        a.scatter(*pts[mesh.num_object:].T, s=10, c="tab:red", label="hand")
        a.set_title(title)
        lo, hi = pts.min(0), pts.max(0)
        c, r = (lo + hi) / 2, (hi - lo).max() / 2
        a.set_xlim(c[0] - r, c[0] + r)
        a.set_ylim(c[1] - r, c[1] + r)
        a.set_zlim(c[2] - r, c[2] + r)
        a.legend(fontsize=7)
    fig.suptitle(f"interaction mesh, frame {k} (t = {t[k]:.3f} s)")
    paths.append(_save(plt, fig, out / mesh_png(k), force))
    return paths


def plot_compare(names: list[str], arrays_list: list[dict], out_dir: str | Path, force: bool = False) -> Path:
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for n, a in zip(names, arrays_list, strict=False):
        ax[0].plot(a["t"], 1e3 * np.asarray(a["max_penetration"]), label=n)
        ax[1].semilogy(a["t"], np.maximum(np.asarray(a["laplacian_energy"], float), 1e-16), label=n)
    ax[0].set_ylabel("max penetration [mm]")
    ax[1].set_ylabel("Laplacian energy [m^2]")
    ax[1].set_xlabel("t [s]")
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    return _save(plt, fig, out / COMPARE_PNG, force)


def plot_feedforward(ff, dt: float, pickup_step: int, termination: float, alpha: np.ndarray, names: list[str],
                     path: str | Path, force: bool = False) -> Path:
    """The feedforward's search (`feedforward.Feedforward`): the object keypoint error per policy
    step with and without the offsets (nominal physics, the env's termination dashed), and the
    offsets in units of each actuator's residual range."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(10, 8), sharex=True, gridspec_kw={"height_ratios": [1, 1.4]})
    steps = np.arange(len(ff.zero_error))
    ax[0].semilogy(steps * dt, 1e3 * np.maximum(ff.zero_error, 1e-4), label="reference targets only")
    at = ff.start_step + np.arange(len(ff.error))
    ax[0].semilogy(at * dt, 1e3 * np.maximum(ff.error, 1e-4), label="with the feedforward")
    ax[0].axhline(1e3 * termination, color="k", ls="--", lw=0.8, label="env's termination")
    ax[0].axvline(pickup_step * dt, color="gray", ls=":", lw=0.8, label="pickup")
    ax[0].set_ylabel("object keypoint error [mm]")
    ax[0].legend(loc="upper left", fontsize=8)
    unit = ff.offsets / np.where(alpha > 0, alpha, 1.0)
    full = np.zeros((len(steps), unit.shape[1]))
    full[ff.start_step:ff.start_step + len(unit)] = unit[:len(steps) - ff.start_step]
    im = ax[1].imshow(full.T, aspect="auto", cmap="coolwarm", vmin=-1, vmax=1, interpolation="nearest",
                      extent=(0, len(steps) * dt, len(names) - 0.5, -0.5))
    ax[1].set_yticks(range(len(names)), names, fontsize=7)
    ax[1].set_xlabel("time [s]")
    fig.colorbar(im, ax=ax[1], label="offset / residual range")
    fig.tight_layout()
    return _save(plt, fig, Path(path), force)
