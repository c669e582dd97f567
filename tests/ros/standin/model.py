# ruff: noqa: N802, N803, N806  (T_a_b: the pose of frame b in frame a, as in drivers/ros)
"""The robot model the stand-in and its checker use: URDF joint limits and mimic tags, and forward kinematics
with Pinocchio (fixed base; the planar base pose is the stand-in's own state)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
URDFS = {"hsr": REPO / "drivers/ros/urdf/hsrb.urdf", "fetch": REPO / "drivers/ros/urdf/fetch.urdf"}
#: the closed fingertips' frames in the URDFs (the points that would touch the bed first)
FINGERTIPS = {"hsr": ("hand_l_finger_tip_frame", "hand_r_finger_tip_frame"),
              "fetch": ("l_gripper_finger_link", "r_gripper_finger_link")}
CAMERA_FRAME = {"hsr": "head_rgbd_sensor_rgb_frame", "fetch": "head_camera_rgb_optical_frame"}


@dataclass(frozen=True)
class Limit:
    lower: float | None  # None: continuous
    upper: float | None
    velocity: float


def parse_urdf(xml: str) -> tuple[dict[str, Limit], dict[str, tuple[str, float, float]]]:
    """``(limits, mimics)`` of the movable joints: a :class:`Limit` per joint; ``mimic -> (joint, mult, offset)``."""
    root = ET.fromstring(xml)
    limits, mimics = {}, {}
    for j in root.iter("joint"):
        kind, name = j.get("type"), j.get("name")
        if kind in ("fixed", "floating", "planar"):
            continue
        lim = j.find("limit")
        vel = float(lim.get("velocity", "inf")) if lim is not None else math.inf
        if kind == "continuous" or lim is None:
            limits[name] = Limit(None, None, vel)
        else:
            limits[name] = Limit(float(lim.get("lower", 0.0)), float(lim.get("upper", 0.0)), vel)
        m = j.find("mimic")
        if m is not None:
            mimics[name] = (m.get("joint"), float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0)))
    return limits, mimics


def planar(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x, y
    return T


class Robot:
    """Limits and forward kinematics of one robot's URDF."""

    def __init__(self, robot: str, xml: str | None = None) -> None:
        import pinocchio as pin

        self.robot = robot
        self.xml = xml if xml is not None else URDFS[robot].read_text()
        self.limits, self.mimics = parse_urdf(self.xml)
        self._pin = pin
        self.model = pin.buildModelFromXML(self.xml)
        self.data = self.model.createData()

    def q_vector(self, joints: dict[str, float]) -> np.ndarray:
        pin, m = self._pin, self.model
        values = dict(joints)
        for name, (src, mult, off) in self.mimics.items():
            if src in values:
                values[name] = mult * values[src] + off
        q = pin.neutral(m)
        for jid in range(1, m.njoints):
            name, j = m.names[jid], m.joints[jid]
            if name not in values:
                continue
            if j.nq == 1:
                q[j.idx_q] = values[name]
            elif j.nq == 2:  # continuous: cos, sin
                q[j.idx_q], q[j.idx_q + 1] = math.cos(values[name]), math.sin(values[name])
        return q

    def frames(self, joints: dict[str, float], names) -> list[np.ndarray]:
        """4x4 poses of the frames ``names`` in the URDF's root frame."""
        pin, m = self._pin, self.model
        pin.framesForwardKinematics(m, self.data, self.q_vector(joints))
        return [self.data.oMf[m.getFrameId(n)].homogeneous.copy() for n in names]
