"""Hardware robots: a hand backend + an arm + a mocap source on the wall clock (`Composite`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from stages.common.errors import InputError

from . import hands
from .backend import Composite, HeldWrist, WallClock


def make_hardware_robot(s, backend: str, hw: dict[str, Any]):
    """The hand of driver ``backend`` (`stages.deploy.hands`), the arm and the mocap source named in
    ``hw``, on one wall clock."""
    clock = WallClock()
    hand = hands.driver(backend).make(s, hw, clock)
    arm = make_arm(s, hw.get("arm", "none"), hw, clock)
    mocap = None
    if hw.get("mocap", "natnet") == "natnet":
        from .natnet import NatNetMocap

        mocap = NatNetMocap(hw.get("natnet_server", "127.0.0.1"), hw.get("natnet_port", 1511), hw.get("rigid_body", 1),
                            clock, command_port=hw.get("natnet_command_port", 1510),
                            unicast=bool(hw.get("natnet_unicast", False)))
    elif hw.get("mocap") == "replay":
        from .mocap_replay import ReplayMocap

        if hw.get("mocap_log") is None:
            raise InputError(None, "--mocap-log", "is required with --mocap replay (a demo or deploy log .mcap)")
        mocap = ReplayMocap(hw["mocap_log"], clock)
    return Composite(hand, arm, mocap, clock)


def wrist_mount(m) -> np.ndarray:
    """R0: the rotation of the wrist chain's base (body ``wrist_link_tx``) in the scene."""
    from stages.common.models.scene import mount_of

    return mount_of(m)


def make_arm(s, arm: str, hw: dict[str, Any], clock: WallClock):
    """``none`` (a fixed mount) or ``ur5e`` (needs ``ur_base`` and ``ur_mount``: the calibration)."""
    if arm == "none":
        return HeldWrist(clock)
    if arm != "ur5e":
        raise InputError(None, "--arm", f"'{arm}' is not available in this build (none, ur5e)")
    from .ur5e import UR5eArm

    for key, opt in (("ur_base", "--ur-base"), ("ur_mount", "--ur-mount")):
        if hw.get(key) is None:
            raise InputError(None, opt, "is required with --arm ur5e (x y z qw qx qy qz from the lab's calibration)")
    return UR5eArm(hw.get("ur_host", "192.168.1.10"), clock, wrist_mount(s.m), hw["ur_base"], hw["ur_mount"],
                   s.period, qd_max=hw.get("ur_speed_limit"), dry_run=bool(hw.get("dry_run", False)))
