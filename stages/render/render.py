"""Render a retargeted reference (``reference.npz``) in its task-hand scene, offscreen.

    frames = render_reference(f"runs/{pair}/reference.npz", width=640, height=480, fps=30)
    write_video("reference.mp4", frames, fps=30)
    write_contact_sheet("reference.png", frames[::20])

The scene is ``stages.common.models.scene.build_scene(meta.task, meta.hand)`` unless given (a
``Scene``, an ``MjModel`` or an MJCF path such as ``runs/<task>-<hand>/scene.xml``). Each
rendered frame sets the full scene qpos of one reference frame and runs forward kinematics (no
physics). Markers (small spheres drawn into the MuJoCo scene after ``mjv_updateScene``):
object keypoints yellow, robot keypoints red, human keypoints (scaled) cyan.

Camera: MuJoCo's free camera (``mjvCamera``) looking at ``lookat`` (default: the object's mean
position over the rendered frames; with ``track`` the object's position per frame) from
``distance`` (default: fits every moving body of the rendered frames), ``azimuth`` and
``elevation`` [deg]. ``camera_pose`` gives the resulting pinhole camera (for projecting points).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from stages.common.errors import InputError
from stages.common.gl import RenderError
from stages.common.offscreen import (
    MARKER_RADIUS,
    PinholeCamera,
    contact_sheet,
    fit_distance,
    free_camera_pose,
    has_visual_geoms,
    render_frames,
    write_png,
)

MARKERS = {  # reference array -> rgba
    "object_keypoints": (1.0, 0.85, 0.0, 1.0),
    "robot_keypoints": (0.95, 0.1, 0.1, 1.0),
    "human_keypoints": (0.0, 0.8, 0.9, 1.0),
}
MARKER_ALIASES = {"object": "object_keypoints", "robot": "robot_keypoints", "human": "human_keypoints"}


@dataclass(frozen=True)
class CameraSpec:
    """Free camera; None fields are chosen from the frames (see the module doc)."""

    lookat: tuple[float, float, float] | None = None
    distance: float | None = None
    azimuth: float = 125.0  # [deg], MuJoCo convention: view direction (cos az, sin az) in x-y
    elevation: float = -30.0  # [deg], negative looks down
    track: bool = False  # follow the object's position (lookat per frame)


# --------------------------------------------------------------------------------------------
# inputs


def load_reference(reference: str | Path | Mapping[str, Any]) -> tuple[dict[str, np.ndarray], dict, str]:
    """(arrays, meta, source name) from a reference.npz path, an Artifact or a dict of arrays
    (optionally with a ``meta`` dict entry)."""
    if isinstance(reference, (str, Path)):
        from stages.common.artifacts import read_npz

        art = read_npz(reference, "reference")
        return dict(art.data), dict(art.meta), str(reference)
    if hasattr(reference, "data") and hasattr(reference, "meta"):  # an Artifact
        return dict(reference.data), dict(reference.meta), str(getattr(reference, "path", "reference"))
    arrays = {k: v for k, v in dict(reference).items() if k not in ("meta", "source")}
    return arrays, dict(reference.get("meta", {}) or {}), str(reference.get("source", "the given arrays"))


def load_rollout(path: str | Path, episode: int = 0) -> dict[str, Any]:
    """One episode of a ``rollouts`` artifact (regrind-evaluate --rollouts) as reference-like
    arrays for ``render_reference``: ``qpos`` (T, NQ) at the policy rate, ``t``, and, where the
    reference it tracked is still at ``meta.reference``, that reference's ``object_keypoints`` at
    the frames the steps tracked (drawn as the object markers: the target the object should be on)."""
    from stages.common.artifacts import read_npz

    art = read_npz(path, "rollouts")
    n = int(art.data["length"].shape[0])
    if not 0 <= episode < n:
        raise InputError(path, "--episode", f"is {episode}; the file holds episodes 0..{n - 1}")
    length = int(art.data["length"][episode])
    dt = float(art.meta["dt_s"])
    out: dict[str, Any] = {"qpos": np.asarray(art.data["qpos"][episode, :length], float),
                           "t": np.arange(length) * dt,
                           "meta": {"task": art.meta["task"], "hand": art.meta["hand"], "rate_hz": 1.0 / dt},
                           "source": f"{path} (episode {episode})"}  # what error messages name
    ref = Path(art.meta["reference"])
    if ref.is_file():
        kp = read_npz(ref, "reference").data["object_keypoints"]
        out["object_keypoints"] = np.asarray(kp)[np.asarray(art.data["ref_index"][episode, :length])]
    return out


def load_model(scene: Any, meta: Mapping[str, Any], source: str):
    """(MjModel, qpos slice of the object position or None) for a Scene, MjModel, MJCF path, or
    None (build the reference's task-hand scene)."""
    import mujoco

    if scene is None or isinstance(scene, (str, Path)):
        from stages.common.scene_source import load_scene

        if scene is None:
            for k in ("task", "hand"):
                if k not in meta:
                    raise InputError(source, f"meta.{k}", "is missing; pass a scene (--scene)")
        elif "task" in meta:  # a scene file of another pair is named as such, as the other stages do
            from stages.common.scene_check import check_scene_pair

            check_scene_pair(scene, meta["task"], meta.get("hand"), f"the reference {source}")
        m = load_scene(meta.get("task"), meta.get("hand"), scene=scene, visual=True).model
        return m, _object_slice(m)
    if isinstance(scene, mujoco.MjModel):
        import copy

        return copy.copy(scene), _object_slice(scene)  # a copy: we change its visual settings
    m = scene.mj_model()  # a Scene: a fresh model (we change its offscreen buffer size)
    return m, slice(scene.qpos_object.start, scene.qpos_object.start + 3)


def _object_slice(m) -> slice | None:
    import mujoco

    try:
        a = int(m.jnt_qposadr[m.joint("object_free").id])
    except KeyError:
        free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        if not free:
            return None
        a = int(m.jnt_qposadr[free[-1]])
    return slice(a, a + 3)


def frame_indices(n: int, rate_hz: float | None, fps: float, stride: int | None) -> np.ndarray:
    """Reference frames to render: every ``stride``-th (default: rate_hz / fps, i.e. real time)."""
    if stride is None:
        stride = max(1, int(round((rate_hz or fps) / fps)))
    if stride < 1:
        raise InputError(None, "stride", f"must be >= 1, got {stride}")
    return np.arange(0, n, stride)


# --------------------------------------------------------------------------------------------
# rendering


def render_reference(
    reference: str | Path | Mapping[str, Any],
    scene: Any = None,
    *,
    width: int = 640,
    height: int = 480,
    fps: float = 30.0,
    stride: int | None = None,
    camera: CameraSpec = CameraSpec(),
    markers: Sequence[str] = ("object", "robot", "human"),
    marker_radius: float = MARKER_RADIUS,
    frames: Sequence[int] | None = None,
    extra_points: Sequence[tuple[np.ndarray, Sequence[float]]] = (),
    collision: bool | None = None,
    return_camera: bool = False,
):
    """Render reference frames; returns (N, height, width, 3) uint8 RGB (and, with
    ``return_camera``, the list of N ``PinholeCamera`` poses used).

    ``collision``: also draw the collision geoms (group 3); None = only where the moving bodies
    have no visual geom (a physics-only scene, ``regrind-scene --no-visual``).
    ``frames`` (indices) overrides ``fps``/``stride``. ``markers``: any of object, robot, human
    (reference arrays ``<name>_keypoints``; absent arrays are skipped). ``extra_points``: (points
    (N, P, 3) or (P, 3), rgba) drawn as further markers."""
    import mujoco

    arrays, meta, source = load_reference(reference)
    if "qpos" not in arrays:
        raise InputError(source, "qpos", "is missing: need the full scene qpos (T, NQ)")
    qpos = np.asarray(arrays["qpos"], float)
    if qpos.ndim != 2 or len(qpos) == 0:
        raise InputError(source, "qpos", f"expected shape (T, NQ) with T >= 1, got {qpos.shape}")
    m, obj_slice = load_model(scene, meta, source)
    if isinstance(scene, (str, Path)) and meta.get("joint_names") is not None:
        from stages.common.scene_check import check_reference_scene

        # a scene file without a pair in its header (an edited or re-exported one) is still
        # checked by its hand joints, as the other stages do
        check_reference_scene(source, meta, qpos.shape[1], m, scene)
    if qpos.shape[1] != m.nq:
        raise InputError(source, "qpos", f"has {qpos.shape[1]} columns but the scene has nq = {m.nq} "
                         f"(task {meta.get('task')}, hand {meta.get('hand')}): wrong scene?")
    if width < 8 or height < 8:
        raise InputError(None, "width/height", f"must be >= 8 pixels, got {width}x{height}")
    idx = np.asarray(frames, dtype=np.int64) if frames is not None else frame_indices(
        len(qpos), meta.get("rate_hz"), fps, stride)
    if len(idx) == 0 or idx.min() < 0 or idx.max() >= len(qpos):
        raise InputError(source, "frames", f"indices must lie in [0, {len(qpos)}), got {len(idx)} indices")
    kinds = [MARKER_ALIASES.get(k, k) for k in markers]
    for k in kinds:
        if k not in MARKERS:
            raise InputError(None, "markers", f"unknown marker set {k!r}; expected object, robot, human")
    points = [(np.asarray(arrays[k], float), MARKERS[k]) for k in kinds if k in arrays]
    points += [(np.asarray(p, float), rgba) for p, rgba in extra_points]

    # camera: fixed lookat/distance from the rendered frames unless given
    obj = qpos[idx][:, obj_slice] if obj_slice is not None else None
    lookat = np.asarray(camera.lookat, float) if camera.lookat is not None else (
        obj.mean(0) if obj is not None else np.zeros(3))
    d = mujoco.MjData(m)
    distance = camera.distance
    if distance is None:
        distance = fit_distance(m, d, qpos[idx], lookat if not camera.track else None, obj,
                                float(m.vis.global_.fovy), width / height)
    out, cams = render_frames(m, qpos[idx], width=width, height=height,
                              lookat=obj if (camera.track and obj is not None) else lookat, distance=distance,
                              azimuth=camera.azimuth, elevation=camera.elevation,
                              points=[(p[idx] if p.ndim == 3 else p, rgba) for p, rgba in points],
                              marker_radius=marker_radius, collision=collision, d=d)
    return (out, cams) if return_camera else out


# --------------------------------------------------------------------------------------------
# writers


def write_video(path: str | Path, frames: np.ndarray, fps: float = 30.0, force: bool = False) -> Path:
    """Write frames (N, H, W, 3) uint8 as MP4 (H.264 via imageio-ffmpeg's bundled ffmpeg) or GIF
    (pillow), chosen by the suffix; atomic, refusing to overwrite without ``force``."""
    from stages.common.artifacts import atomic_path

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise InputError(path, None, "video must end in .mp4 or .gif")
    frames = np.asarray(frames, np.uint8)
    with atomic_path(path, force=force) as tmp:
        if suffix == ".gif":
            from PIL import Image

            imgs = [Image.fromarray(f) for f in frames]
            imgs[0].save(tmp, format="GIF", save_all=True, append_images=imgs[1:],
                         duration=max(10, int(round(1000 / fps))), loop=0)
        else:
            try:
                import imageio_ffmpeg
            except ImportError:
                raise RenderError("MP4 writing needs imageio-ffmpeg (pip install imageio-ffmpeg) or write a .gif") from None
            # H.264 4:2:0 needs even sizes: pad the last row/column by repetition
            h, w = frames.shape[1:3]
            frames = np.pad(frames, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")
            # the temporary name has no .mp4 suffix: name the container; bitexact: no encoder
            # version or time stamps in the file
            wr = imageio_ffmpeg.write_frames(str(tmp), (w + w % 2, h + h % 2), fps=fps, codec="libx264", quality=8,
                                             macro_block_size=1, ffmpeg_log_level="error",
                                             output_params=["-f", "mp4", "-fflags", "+bitexact", "-map_metadata", "-1"])
            try:
                wr.send(None)
                for f in frames:
                    wr.send(np.ascontiguousarray(f))
            except (OSError, RuntimeError) as e:
                raise RenderError(f"MP4 writing failed ({str(e).splitlines()[0]})") from None
            finally:
                wr.close()
    return path


def sheet_indices(n: int, count: int = 6) -> np.ndarray:
    """``count`` evenly spaced indices into n frames (first and last included)."""
    return np.unique(np.linspace(0, n - 1, min(count, n)).round().astype(int))


__all__ = ["CameraSpec", "PinholeCamera", "free_camera_pose", "render_reference", "write_video", "contact_sheet",
           "write_png", "sheet_indices", "frame_indices", "load_reference", "has_visual_geoms"]
