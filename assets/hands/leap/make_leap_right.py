"""Generate `leap_right.xml`, the project's own MJCF of the LEAP hand (right, 16 DoF).

Run `python assets/hands/leap/make_leap_right.py` to regenerate the XML after changing a number here.

Sources of the numbers (facts, not files):
- joint origins, axes, ranges and link masses: the official LEAP URDF (leap-hand/LEAP_Hand_Sim,
  joints "0".."15"), tabulated in the project's reference notes. The URDF joint frames are used
  as MuJoCo body frames, so the `palm` body frame IS the URDF's `palm_lower` frame: at q = 0 the
  fingers point along palm +x, the index finger is on the +y side, the palmar side is -z
  (flexion moves the tips towards -z) and the thumb sticks out along +y.
- thumb limits: the official ones (URDF / LEAP_Hand_API LEAPsim limits), not Menagerie's.
- collision and visual geometry: our own primitives (capsules and boxes), placed by hand in
  the palm frame at q = 0 around the Dynamixel XC330 motors and links (20 x 34 x 26 mm motors,
  finger centre lines 15 mm from the motor horn faces).
- inertia: official link masses; centre of mass and inertia tensor computed by MuJoCo from our
  collision primitives at uniform density per link (the URDF puts every COM at its joint).
- actuators: position servos, kp 3.0 N m/rad, kd 0.1 N m s/rad, force limit 0.22 N m: the
  LEAP_Hand_API default is a current-limited PD (350 mA on XC330-M288-T, ~0.63 N m/A -> 0.22 N m);
  kp is chosen so that the default current limit is reached at ~0.07 rad of error, kd ~ critical
  damping for the reflected rotor inertia (armature 0.0015 kg m^2, 288:1 gearing).
"""

from __future__ import annotations

import sys
from pathlib import Path
from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

HERE = Path(__file__).resolve().parent
OUT = HERE / "leap_right.xml"

# --- kinematics (URDF joint origins, parent link frame: xyz [m], rpy [rad]) ------------------
H = np.pi / 2
FINGER_ORIGINS = {
    # finger: (palm->bs, bs->px, px->md, md->ds)
    "if": ((-0.00709525, 0.02305776, -0.01872240), (H, H, 0)),
    "mf": ((-0.00709525, -0.02239224, -0.01872240), (H, H, 0)),
    "rf": ((-0.00709525, -0.06784224, -0.01872241), (H, H, 0)),
}
BS_PX = ((-0.0122, 0.0381, 0.0145), (-H, 0, H))
PX_MD = ((0.015, 0.0143, -0.013), (H, -H, 0))
MD_DS = {"if": (0.0, -0.0361, 0.0002), "mf": (0.0, -0.0361, 0.0002), "rf": (0.0, -0.0361, 0.0002)}
THUMB = {
    "th_mp": ((-0.06939525, -0.00124224, -0.02162240), (0, H, 0)),
    "th_bs": ((0.0, 0.0143, -0.013), (H, -H, 0)),
    "th_px": ((0.0, 0.0145, -0.017), (-H, 0, 0)),
    "th_ds": ((0.0, 0.0466, 0.0002), (0, 0, np.pi)),
}
# joint ranges [rad] (official)
RANGES = {
    "mcp": (-0.314, 2.23), "rot": (-1.047, 1.047), "pip": (-0.506, 1.885), "dip": (-0.366, 2.042),
    "th_cmc": (-0.349, 2.094), "th_axl": (-0.47, 2.443), "th_mcp": (-1.20, 1.90), "th_ipl": (-1.34, 1.88),
}
# link masses [kg] (official)
MASS = {"palm": 0.237, "bs": 0.044, "px": 0.032, "md": 0.037, "ds": 0.016,
        "th_mp": 0.032, "th_bs": 0.003, "th_px": 0.038, "th_ds": 0.049}
# URDF tip heads in the distal link frames
FINGER_TIP = (0.0, -0.048, 0.015)
THUMB_TIP = (0.0, -0.06, -0.015)

KP, KD, FORCE = 3.0, 0.1, 0.22
ARMATURE, DAMPING, FRICTIONLOSS = 0.0015, 0.01, 0.005
FINGERS = ("if", "mf", "rf")
HUMAN_FINGER = {"if": "index", "mf": "middle", "rf": "ring"}


def quat(rpy) -> np.ndarray:
    """URDF rpy (fixed-axis x, y, z) -> wxyz."""
    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


def f(v) -> str:
    return " ".join(f"{x:.6g}" if abs(x) > 1e-12 else "0" for x in np.asarray(v, dtype=float).ravel())


# --- skeleton: bodies with their frames, used to place geometry given in palm coordinates --------
def body_table():
    """[(name, parent, pos, quat, joint, joint class, mass key)] in tree order."""
    rows = []
    for fi in FINGERS:
        rows.append((f"{fi}_bs", "palm", FINGER_ORIGINS[fi][0], quat(FINGER_ORIGINS[fi][1]), f"{fi}_mcp", "mcp", "bs"))
        rows.append((f"{fi}_px", f"{fi}_bs", BS_PX[0], quat(BS_PX[1]), f"{fi}_rot", "rot", "px"))
        rows.append((f"{fi}_md", f"{fi}_px", PX_MD[0], quat(PX_MD[1]), f"{fi}_pip", "pip", "md"))
        rows.append((f"{fi}_ds", f"{fi}_md", MD_DS[fi], np.array([1.0, 0, 0, 0]), f"{fi}_dip", "dip", "ds"))
    for (body, (pos, rpy)), parent, joint in zip(
        THUMB.items(), ("palm", "th_mp", "th_bs", "th_px"), ("th_cmc", "th_axl", "th_mcp", "th_ipl"), strict=True
    ):
        rows.append((body, parent, pos, quat(rpy), joint, joint, body))
    return rows


def frames_at_zero() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Body name -> (R, p) in the palm frame at q = 0."""
    out = {"palm": (np.eye(3), np.zeros(3))}
    for name, parent, pos, q, *_ in body_table():
        Rp, pp = out[parent]
        R = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
        out[name] = (Rp @ R, pp + Rp @ np.asarray(pos))
    return out


# --- collision geometry, designed in the palm frame at q = 0 ---------------------------------------
def geometry_palm_frame(F):
    """[(body, name, type, size, p0 (box: centre), p1 (box: None), class)] in palm coordinates."""
    g = []
    # palm: the row of MCP motors, the palm plate, the heel below the ring finger (the thumb base
    # region y > -0.027, x < -0.058 is open: the thumb's CMC motor sits there)
    g.append(("palm", "palm_mcp_row", "box", (0.011, 0.058, 0.017), (-0.009, -0.037, -0.011), None, "col"))
    g.append(("palm", "palm_plate", "box", (0.019, 0.060, 0.023), (-0.039, -0.035, -0.0115), None, "col"))
    g.append(("palm", "palm_heel", "box", (0.020, 0.034, 0.023), (-0.078, -0.061, -0.0115), None, "col"))
    for fi in FINGERS:
        yc = F[f"{fi}_ds"][1][1] + F[f"{fi}_ds"][0] @ np.array(FINGER_TIP) @ np.array([0, 1, 0])
        g.append((f"{fi}_bs", f"{fi}_bs_plate", "box", (0.004, 0.013, 0.010), (0.011, yc, -0.0187), None, "col"))
        g.append((f"{fi}_px", f"{fi}_px_motor", "capsule", 0.0115, (0.032, yc, -0.0175), (0.045, yc, -0.0175), "col"))
        g.append((f"{fi}_md", f"{fi}_md_link", "capsule", 0.012, (0.060, yc, -0.014), (0.082, yc, -0.014), "col"))
        g.append((f"{fi}_ds", f"{fi}_ds_tip", "capsule", 0.0095, (0.097, yc, -0.0195), (0.121, yc, -0.0195), "tip"))
    xt, zt = -0.08239525, -0.0219
    g.append(("th_mp", "th_mp_motor", "box", (0.011, 0.013, 0.017), (-0.0804, -0.0014, -0.0141), None, "col"))
    g.append(("th_px", "th_px_link", "capsule", 0.011, (xt, 0.030, -0.021), (xt, 0.052, -0.021), "col"))
    g.append(("th_ds", "th_ds_tip", "capsule", 0.010, (xt, 0.075, zt), (xt, 0.127, zt), "tip"))
    return g


def sites_palm_frame(F):
    """[(body, site name, pos in palm coordinates)] keypoint sites at q = 0."""
    s = []
    ym = None
    for fi in FINGERS:
        Rds, pds = F[f"{fi}_ds"]
        tip = pds + Rds @ np.array(FINGER_TIP)
        yc = tip[1]
        if fi == "mf":
            ym = yc
        human = HUMAN_FINGER[fi]
        s.append((f"{fi}_bs", f"kp_{human}_mcp", np.array([F[f"{fi}_bs"][1][0], yc, F[f"{fi}_bs"][1][2]])))
        s.append((f"{fi}_md", f"kp_{human}_pip", np.array([F[f"{fi}_md"][1][0], yc, F[f"{fi}_md"][1][2]])))
        s.append((f"{fi}_ds", f"kp_{human}_dip", np.array([pds[0], yc, pds[2]])))
        s.append((f"{fi}_ds", f"{fi}_tip", tip))
    # the human wrist sits 95 mm behind the middle-finger MCP, on the middle finger's line
    s.insert(0, ("palm", "kp_wrist", np.array([-0.0071 - 0.095, ym, -0.0195])))
    Rds, pds = F["th_ds"]
    tip = pds + Rds @ np.array(THUMB_TIP)
    zt = tip[2]
    s.append(("th_mp", "kp_thumb_cmc", F["th_mp"][1]))
    s.append(("th_px", "kp_thumb_mcp", np.array([F["th_px"][1][0], F["th_px"][1][1], zt])))
    s.append(("th_ds", "kp_thumb_ip", np.array([pds[0], pds[1], zt])))
    s.append(("th_ds", "th_tip", tip))
    return s


def to_body(F, body, p):
    R, o = F[body]
    return R.T @ (np.asarray(p, dtype=float) - o)


def geom_xml(F, row, cls, mass=None, indent="") -> str:
    body, name, typ, size, a, b, _ = row
    m = f" mass={quoteattr(f'{mass:.6g}')}" if mass is not None else ""
    nm = f' name="{name}"' if cls != "visual" else ""
    if typ == "box":
        return f'{indent}<geom{nm} class="{cls}" type="box" size="{f(size)}" pos="{f(to_body(F, body, a))}" quat="{f(_box_quat(F, body))}"{m}/>'
    pa, pb = to_body(F, body, a), to_body(F, body, b)
    return f'{indent}<geom{nm} class="{cls}" type="capsule" size="{size:.6g}" fromto="{f(np.r_[pa, pb])}"{m}/>'


def _box_quat(F, body):
    # boxes are axis-aligned in the palm frame at q = 0
    R = F[body][0].T
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    q[np.abs(q) < 1e-9] = 0.0
    return q if q[0] >= 0 else -q


def volume(row) -> float:
    typ, size = row[2], row[3]
    if typ == "box":
        return 8 * float(np.prod(size))
    L = float(np.linalg.norm(np.subtract(row[5], row[4])))
    return np.pi * size**2 * L + 4 / 3 * np.pi * size**3


def build_xml(inertials: dict[str, tuple] | None) -> str:
    F = frames_at_zero()
    geoms = geometry_palm_frame(F)
    sites = sites_palm_frame(F)
    vol = {}
    for row in geoms:
        vol[row[0]] = vol.get(row[0], 0.0) + volume(row)
    mass_key = {"palm": "palm", **{r[0]: r[6] for r in body_table()}}
    children: dict[str, list] = {}
    for row in body_table():
        children.setdefault(row[1], []).append(row)

    def body_block(name, depth) -> list[str]:
        ind = "  " * depth
        out = []
        if inertials is not None and name in inertials:
            ipos, iquat, diag = inertials[name]
            out.append(f'{ind}<inertial pos="{f(ipos)}" quat="{f(iquat)}" mass="{MASS[mass_key[name]]:.6g}" diaginertia="{f(diag)}"/>')
        elif name not in vol:  # no geometry (thumb axle bracket): a small explicit inertia
            out.append(f'{ind}<inertial pos="0 0 0" mass="{MASS[mass_key[name]]:.6g}" diaginertia="6e-07 5e-07 2e-07"/>')
        for row in geoms:
            if row[0] == name:
                m = MASS[mass_key[name]] * volume(row) / vol[name] if inertials is None else None
                out.append(geom_xml(F, row, row[6], m, ind))
                out.append(geom_xml(F, row, "visual", None, ind))
        for body, sname, p in sites:
            if body == name:
                cls = "fingertip" if sname.endswith("_tip") else "keypoint"
                out.append(f'{ind}<site name="{sname}" class="{cls}" pos="{f(to_body(F, body, p))}"/>')
        for row in children.get(name, []):
            cname, _, pos, q, joint, jcls, _ = row
            out.append(f'{ind}<body name="{cname}" pos="{f(pos)}" quat="{f(q)}">')
            out.append(f'{ind}  <joint name="{joint}" class="{jcls}"/>')
            out.extend(body_block(cname, depth + 1))
            out.append(f"{ind}</body>")
        return out

    joint_classes = "\n".join(
        f'      <default class="{c}">\n        <joint range="{f(r)}"/>\n        <position ctrlrange="{f(r)}"/>\n      </default>'
        for c, r in RANGES.items()
    )
    actuators = []
    for row in body_table():
        actuators.append(f'    <position name="{row[4]}" joint="{row[4]}" class="{row[5]}"/>')
    body = "\n".join(body_block("palm", 3))
    return f"""<!-- LEAP hand, right, 16 DoF: regrind's own model. GENERATED by make_leap_right.py (edit that, not this).
     Frames: palm = the official URDF's palm_lower frame (fingers +x, index +y, palmar side -z).
     Joints: hinges about body -z, URDF motor ids: if_rot 0, if_mcp 1, if_pip 2, if_dip 3, mf_rot 4, mf_mcp 5,
     mf_pip 6, mf_dip 7, rf_rot 8, rf_mcp 9, rf_pip 10, rf_dip 11, th_cmc 12, th_axl 13, th_mcp 14, th_ipl 15.
     Geometry: primitives only. Collision bits: contype 1 = hand, 2 = object, 4 = world, 8 = fingertip;
     hand geoms collide with objects and the world, fingertips also with each other, nothing else
     of the hand with itself. -->
<mujoco model="leap_right">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="leap">
      <joint axis="0 0 -1" armature="{ARMATURE}" damping="{DAMPING}" frictionloss="{FRICTIONLOSS}"/>
      <position kp="{KP}" kv="{KD}" forcerange="{-FORCE} {FORCE}"/>
      <geom contype="1" conaffinity="6" condim="3" friction="0.8 0.005 0.0001" group="3" rgba="0.9 0.5 0.2 0.4"/>
      <site group="4" size="0.003" rgba="0 0.6 1 1"/>
      <default class="col"/>
      <default class="tip">
        <geom contype="9" conaffinity="14" condim="4" friction="1.0 0.005 0.0001"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" density="0" group="1" rgba="0.15 0.15 0.15 1"/>
      </default>
      <default class="keypoint">
        <site rgba="0 0.6 1 1"/>
      </default>
      <default class="fingertip">
        <site size="0.004" rgba="1 0.2 0.2 1"/>
      </default>
{joint_classes}
    </default>
  </default>
  <worldbody>
    <body name="palm" childclass="leap">
{body}
    </body>
  </worldbody>
  <actuator>
{chr(10).join(actuators)}
  </actuator>
</mujoco>
"""


def main() -> None:
    # pass 1: geoms carry the link masses; MuJoCo computes COM and inertia from them
    m = mujoco.MjModel.from_xml_string(build_xml(None))
    inertials = {}
    for b in range(1, m.nbody):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
        inertials[name] = (m.body_ipos[b].copy(), m.body_iquat[b].copy(), m.body_inertia[b].copy())
    # pass 2: explicit inertials (so Pinocchio and MuJoCo read the same numbers)
    xml = build_xml(inertials)
    m2 = mujoco.MjModel.from_xml_string(xml)
    assert abs(m2.body_mass.sum() - m.body_mass.sum()) < 1e-6
    OUT.write_text(xml)
    print(f"wrote {OUT} ({m2.nq} joints, {m2.ngeom} geoms, {m2.nsite} sites, mass {m2.body_mass.sum():.3f} kg)")


if __name__ == "__main__":
    sys.exit(main())
