"""What a new hand looks like to the pipeline, before anything is trained on it (`regrind-scene
--check`): the hand's joints and limits, fingertip and keypoint sites, collision geoms and masses,
read from the compiled task-hand scene (what every later stage loads), the problems that would
break retargeting or training, and a picture of the hand.

    report = check_hand(task, "path/to/hand.yaml")           # a dict (JSON-ready)
    sheet = hand_picture(scene, width=320, height=240)[0]    # (H, W, 3) uint8

Positions are in the palm body's frame at the hand's ``default_pose``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stages.common.models.scene import Scene, build_scene, can_collide

SELF_PENETRATION_TOL = 1e-3  # [m] hand geoms that may collide and overlap more at the default pose
TIP_RGBA = (0.95, 0.1, 0.1, 1.0)  # fingertip site markers
KEYPOINT_RGBA = (0.0, 0.8, 0.9, 1.0)  # other keypoint site markers
VIEWS = (("back", 0.0, -89.0), ("palm", 0.0, 89.0), ("side", 90.0, 0.0), ("front", 180.0, -20.0))  # (name, az, el) [deg]
GEOM_TYPES = {0: "plane", 2: "sphere", 3: "capsule", 4: "ellipsoid", 5: "cylinder", 6: "box", 7: "mesh"}


def _hand_bodies(m, scene: Scene) -> list[int]:
    """Bodies of the hand: the palm body and everything below it."""
    palm = m.body(scene.cfg.palm_body).id
    out = []
    for b in range(m.nbody):
        c = b
        while c > 0 and c != palm:
            c = m.body_parentid[c]
        if c == palm:
            out.append(b)
    return out


def check_hand(task: str, hand: str | Path, scene: Scene | None = None) -> dict:
    """The hand's report in the (task, hand) scene: ``joints``, ``fingertips``, ``keypoints``,
    ``collision_geoms``, ``bodies``, ``total_mass_kg`` and ``problems`` (one line each; empty when
    the hand is fit to use). What load_hand_config and build_scene already refuse (a default pose
    outside the limits, a joint without limits, a wrong name) never gets this far."""
    import mujoco

    scene = build_scene(task, hand) if scene is None else scene
    cfg, m = scene.cfg, scene.mj_model()
    d = mujoco.MjData(m)
    d.qpos[:] = scene.default_qpos()
    mujoco.mj_kinematics(m, d)
    palm = m.body(cfg.palm_body).id
    p0, R0 = d.xpos[palm].copy(), d.xmat[palm].reshape(3, 3).copy()

    def in_palm(x):
        return (R0.T @ (np.asarray(x, float) - p0)).round(6).tolist()

    problems: list[str] = []
    joints = []
    for k, (name, act) in enumerate(zip(cfg.joints, cfg.actuators, strict=True)):
        j = m.joint(name).id
        lo, hi = (float(v) for v in m.jnt_range[j])
        limited = bool(m.jnt_limited[j])
        default = float(cfg.default_pose[k])
        joints.append({"name": name, "lower": lo, "upper": hi, "limited": limited, "default": default,
                       "kp": act.kp, "kd": act.kd, "force_limit": act.force_limit})

    hand_geoms = [int(g) for g in scene.hand_geoms]
    geom_bodies = {int(m.geom_bodyid[g]) for g in hand_geoms}
    fingertips = []
    for finger, site in cfg.fingertip_sites.items():
        s = m.site(site).id
        body = int(m.site_bodyid[s])
        fingertips.append({"finger": finger, "site": site, "body": m.body(body).name, "pos": in_palm(d.site_xpos[s]),
                           "distance_to_palm_m": round(float(np.linalg.norm(d.site_xpos[s] - p0)), 6)})
        if body not in geom_bodies:
            problems.append(f"fingertip {finger} (site {site}): its body {m.body(body).name} has no collision "
                            f"geom, so the fingertip cannot touch anything")
    keypoints = [{"human": kp.human, "site": kp.site, "weight": kp.weight,
                  "pos": in_palm(d.site_xpos[m.site(kp.site).id])} for kp in cfg.keypoints]

    tips = {m.site_bodyid[m.site(s).id] for s in cfg.fingertip_sites.values()}
    collision_geoms = [{"name": m.geom(g).name or f"geom{g}", "body": m.body(int(m.geom_bodyid[g])).name,
                        "type": GEOM_TYPES.get(int(m.geom_type[g]), str(int(m.geom_type[g]))),
                        "size": m.geom_size[g].round(6).tolist(), "contype": int(m.geom_contype[g]),
                        "conaffinity": int(m.geom_conaffinity[g]), "fingertip": bool(m.geom_bodyid[g] in tips)}
                       for g in hand_geoms]
    # overlapping geoms that may collide: the hand would push itself apart from its first step
    excluded = scene.excluded_body_pairs
    for i, a in enumerate(hand_geoms):
        for b in hand_geoms[i + 1:]:
            if can_collide(m, a, b, excluded):
                dist = mujoco.mj_geomDistance(m, d, a, b, 0.05, None)
                if dist < -SELF_PENETRATION_TOL:
                    problems.append(f"geoms {collision_geoms[i]['name']} and {m.geom(b).name or b} overlap "
                                    f"{-dist * 1e3:.1f} mm at the default pose and may collide: exclude their "
                                    f"bodies (collision_exclude) or move them apart")

    bodies = [{"name": m.body(b).name, "mass_kg": float(m.body_mass[b]),
               "inertia": m.body_inertia[b].tolist()} for b in _hand_bodies(m, scene)]
    total = float(sum(b["mass_kg"] for b in bodies))
    return {"task": task, "hand": cfg.name, "hand_yaml": str(cfg.path), "model": str(cfg.mjcf),
            "object_scale": scene.object_scale, "dof": len(cfg.joints), "joints": joints,
            "fingertips": fingertips, "keypoints": keypoints, "collision_geoms": collision_geoms,
            "bodies": bodies, "total_mass_kg": total, "problems": problems}


def hand_picture(scene: Scene, width: int = 320, height: int = 240):
    """The hand at its default pose from the views VIEWS (the table and the object hidden, collision
    geoms drawn, fingertip sites red, other keypoint sites cyan) and the scene's home pose seen
    from aside; returns (frames (5, H, W, 3) uint8, labels, cameras)."""
    import mujoco

    from stages.common.offscreen import fit_distance, render_frames

    cfg = scene.cfg
    m = scene.mj_model()
    d = mujoco.MjData(m)
    q = scene.default_qpos()
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    tips = np.array([d.site_xpos[m.site(s).id] for s in cfg.fingertip_sites.values()])
    others = [kp.site for kp in cfg.keypoints if kp.site not in cfg.fingertip_sites.values()]
    kps = np.array([d.site_xpos[m.site(s).id] for s in others]).reshape(-1, 3)
    bodies = _hand_bodies(m, scene)
    centre = d.xipos[bodies].mean(0)
    # a distance that keeps every hand geom in view (its centre plus bounding radius)
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]
    radius = max(float(np.linalg.norm(d.geom_xpos[g] - centre) + m.geom_rbound[g]) for g in geoms)
    half = np.deg2rad(m.vis.global_.fovy) / 2
    half = min(half, np.arctan(np.tan(half) * width / height))
    dist = 1.15 * radius / np.sin(half)

    hand_only = scene.mj_model()
    hand_only.geom_rgba[~np.isin(m.geom_bodyid, bodies), 3] = 0.0  # the table and the object
    n = len(VIEWS)
    frames, cams = render_frames(hand_only, np.repeat(q[None], n, 0), width=width, height=height, lookat=centre,
                                 distance=dist, azimuth=[v[1] for v in VIEWS], elevation=[v[2] for v in VIEWS],
                                 points=[(tips, TIP_RGBA), (kps, KEYPOINT_RGBA)], marker_radius=0.004,
                                 collision=True)
    lookat = 0.5 * (centre + q[scene.qpos_object][:3])
    sd = mujoco.MjData(m)
    far = fit_distance(m, sd, q[None], lookat, None, float(m.vis.global_.fovy), width / height)
    frame, cam = render_frames(m, q[None], width=width, height=height, lookat=lookat, distance=far, azimuth=125.0,
                               elevation=-25.0, d=sd)
    labels = [f"{cfg.name}: {v[0]}" for v in VIEWS] + [f"{scene.task}-{cfg.name} home (object x{scene.object_scale:g})"]
    return np.concatenate([frames, frame]), labels, cams + cam


def format_report(report: dict) -> str:
    """The report as plain text (tables of joints, fingertips, collision geoms, masses; problems)."""
    deg = np.rad2deg
    lines = [f"hand {report['hand']} ({report['hand_yaml']}): {report['dof']} joints, total mass "
             f"{report['total_mass_kg']:.4g} kg; model {report['model']}; in {report['task']} at object scale "
             f"{report['object_scale']:g}",
             "joints (limits and default [deg], actuator kp [N m/rad], kd, force limit [N m]):"]
    for j in report["joints"]:
        lines.append(f"  {j['name']:<16} [{deg(j['lower']):8.1f}, {deg(j['upper']):7.1f}]  default {deg(j['default']):7.1f}"
                     f"  kp {j['kp']:g}  kd {j['kd']:g}  force {j['force_limit']:g}")
    lines.append("fingertips (site, body, position in the palm frame at the default pose [m]):")
    for t in report["fingertips"]:
        lines.append(f"  {t['finger']:<7} {t['site']:<14} {t['body']:<16} ({', '.join(f'{v:+.4f}' for v in t['pos'])})"
                     f"  {t['distance_to_palm_m']:.4f} from the palm origin")
    mapped = ", ".join(f"{k['human']}->{k['site']}" for k in report["keypoints"])
    lines.append(f"keypoints ({len(report['keypoints'])} of 21 human keypoints mapped): {mapped}")
    lines.append("collision geoms (type, size [m], contype/conaffinity):")
    for g in report["collision_geoms"]:
        size = " ".join(f"{v:.4g}" for v in g["size"] if v)
        lines.append(f"  {g['name']:<18} {g['body']:<16} {g['type']:<8} {size:<22} {g['contype']}/{g['conaffinity']}"
                     + ("  fingertip" if g["fingertip"] else ""))
    lines.append("bodies (mass [kg]):")
    lines += [f"  {b['name']:<18} {b['mass_kg']:.4g}" for b in report["bodies"]]
    if report["problems"]:
        lines.append(f"{len(report['problems'])} problem(s):")
        lines += [f"  problem: {p}" for p in report["problems"]]
    else:
        lines.append("no problems found")
    return "\n".join(lines)
