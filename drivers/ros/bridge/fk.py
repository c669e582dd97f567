"""The bridge's forward kinematics: link poses from a URDF and joint values, in plain NumPy.

Written separately from the drivers' kinematics (``bedtask_drivers.ros.kinematics``, on Pinocchio) on purpose:
the simulated robot moves its gripper by this module's forward kinematics, so a test that drives it
through the driver's inverse kinematics checks one implementation against another, not against
itself.  It is what ``robot_state_publisher`` does: every joint's transform is its URDF origin times
the motion of its type (revolute/continuous: rotation about the axis; prismatic: translation along
it; fixed: none); mimic joints follow ``multiplier * q[primary] + offset``.

``RobotModel(urdf_xml, planar_base=True)`` puts the HSR's virtual planar base joints above the URDF's
root link: ``odom`` -> (``odom_x``, ``odom_y``, ``odom_t``) -> root, the root frame then being ``odom``.

``RobotModel.limits``: each joint's URDF ``<limit>`` (``lower``/``upper`` for revolute and prismatic joints, ``None``
for continuous ones; ``velocity``), read here too, so that the simulated controllers check goals against the URDF
without the drivers' own reading of it (``bedtask_drivers.ros.motion``).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

PLANAR_JOINTS = ("odom_x", "odom_y", "odom_t")
PLANAR_ROOT = "odom"


def _vec(text: str | None, default=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.array([float(v) for v in text.split()]) if text else np.array(default, float)


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _axis_angle(axis: np.ndarray, a: float) -> np.ndarray:
    x, y, z = axis
    c, s, one_c = math.cos(a), math.sin(a), 1 - math.cos(a)
    return np.array([[c + x * x * one_c, x * y * one_c - z * s, x * z * one_c + y * s],
                     [y * x * one_c + z * s, c + y * y * one_c, y * z * one_c - x * s],
                     [z * x * one_c - y * s, z * y * one_c + x * s, c + z * z * one_c]])


@dataclass(frozen=True)
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray           # 4x4
    axis: np.ndarray             # unit 3-vector
    mimic: tuple[str, float, float] | None
    limit: JointLimit | None = None


@dataclass(frozen=True)
class JointLimit:
    """A joint's URDF ``<limit>``: position range (``None`` for a continuous joint) and speed (rad/s or m/s)."""

    lower: float | None
    upper: float | None
    velocity: float | None


def _limit(j: ET.Element) -> JointLimit | None:
    lim = j.find("limit")
    if lim is None or j.get("type") not in ("revolute", "prismatic", "continuous"):
        return None
    bounded = j.get("type") != "continuous"

    def num(key: str) -> float | None:
        text = lim.get(key)
        return float(text) if text is not None else None

    return JointLimit(num("lower") if bounded else None, num("upper") if bounded else None, num("velocity"))


class RobotModel:
    """Forward kinematics of a URDF (see the module docstring)."""

    def __init__(self, urdf_xml: str, planar_base: bool = False):
        robot = ET.fromstring(urdf_xml)
        self.name = robot.get("name", "")
        joints: list[_Joint] = []
        for j in robot.findall("joint"):
            o = j.find("origin")
            pose = np.eye(4)
            if o is not None:
                pose[:3, :3] = _rpy(*_vec(o.get("rpy")))
                pose[:3, 3] = _vec(o.get("xyz"))
            ax = j.find("axis")
            axis = _vec(ax.get("xyz") if ax is not None else None, (1.0, 0.0, 0.0))
            if np.linalg.norm(axis) > 0:
                axis = axis / np.linalg.norm(axis)
            m = j.find("mimic")
            mimic = (m.get("joint"), float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0))) \
                if m is not None else None
            joints.append(_Joint(j.get("name"), j.get("type"), j.find("parent").get("link"),
                                 j.find("child").get("link"), pose, axis, mimic, _limit(j)))
        links = [lk.get("name") for lk in robot.findall("link")]
        children = {j.child for j in joints}
        roots = [lk for lk in links if lk not in children]
        if len(roots) != 1:
            raise ValueError(f"URDF {self.name!r} has {len(roots)} root links, expected one")
        self.urdf_root = roots[0]
        self.planar_base = planar_base
        self.root_frame = PLANAR_ROOT if planar_base else self.urdf_root
        self.joints = joints
        self._by_child = {j.child: j for j in joints}
        self._by_name = {j.name: j for j in joints}
        self.links = ([PLANAR_ROOT] if planar_base else []) + links
        # joints in tree order (parents first) for transforms()
        order, seen, frontier = [], {self.urdf_root}, [self.urdf_root]
        kids: dict[str, list[_Joint]] = {}
        for j in joints:
            kids.setdefault(j.parent, []).append(j)
        while frontier:
            lk = frontier.pop(0)
            for j in kids.get(lk, []):
                if j.child not in seen:
                    seen.add(j.child)
                    order.append(j)
                    frontier.append(j.child)
        self._order = order

    # ------------------------------------------------------------------ joint values
    @property
    def movable_joints(self) -> list[str]:
        """Names of the non-fixed, non-mimic joints (with the planar base joints first, if any)."""
        own = [j.name for j in self.joints if j.type not in ("fixed", "floating", "planar") and j.mimic is None]
        return (list(PLANAR_JOINTS) if self.planar_base else []) + own

    @property
    def limits(self) -> dict[str, JointLimit]:
        """``{joint: JointLimit}`` for every joint whose URDF gives a ``<limit>`` (mimic joints included)."""
        return {j.name: j.limit for j in self.joints if j.limit is not None}

    def _value(self, j: _Joint, q: Mapping[str, float]) -> float:
        if j.mimic is not None:
            prim, mult, off = j.mimic
            pj = self._by_name.get(prim)
            base = self._value(pj, q) if pj is not None else float(q.get(prim, 0.0))
            return mult * base + off
        return float(q.get(j.name, 0.0))

    def joint_transform(self, j: _Joint, q: Mapping[str, float]) -> np.ndarray:
        """The parent-link-to-child-link transform of joint ``j`` at ``q``."""
        if j.type in ("revolute", "continuous"):
            motion = np.eye(4)
            motion[:3, :3] = _axis_angle(j.axis, self._value(j, q))
            return j.origin @ motion
        if j.type == "prismatic":
            motion = np.eye(4)
            motion[:3, 3] = j.axis * self._value(j, q)
            return j.origin @ motion
        return j.origin.copy()

    def base_transform(self, q: Mapping[str, float]) -> np.ndarray:
        """``odom`` -> the URDF root at the planar base joints in ``q`` (identity without a planar base)."""
        pose = np.eye(4)
        if self.planar_base:
            t = float(q.get("odom_t", 0.0))
            pose[:2, :2] = [[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]
            pose[0, 3], pose[1, 3] = float(q.get("odom_x", 0.0)), float(q.get("odom_y", 0.0))
        return pose

    # ------------------------------------------------------------------ poses
    def frame_pose(self, q: Mapping[str, float], frame: str) -> np.ndarray:
        """4x4 pose of link ``frame`` in the root frame (``odom`` with a planar base) at joint values ``q``
        (missing joints: 0)."""
        if frame == self.root_frame:
            return np.eye(4)
        chain = []
        lk = frame
        while lk != self.urdf_root:
            j = self._by_child.get(lk)
            if j is None:
                raise KeyError(f"frame {frame!r} is not a link of URDF {self.name!r}")
            chain.append(j)
            lk = j.parent
        pose = self.base_transform(q)
        for j in reversed(chain):
            pose = pose @ self.joint_transform(j, q)
        return pose

    def transforms(self, q: Mapping[str, float], include_base: bool = False) -> list[tuple[str, str, np.ndarray]]:
        """``[(parent_link, child_link, 4x4)]`` for every joint of the URDF, parents first: what
        ``robot_state_publisher`` would publish.  ``include_base`` adds ``(odom, root, T)`` for the
        planar base first (on a robot the base's odometry publishes that one)."""
        out = []
        if include_base and self.planar_base:
            out.append((PLANAR_ROOT, self.urdf_root, self.base_transform(q)))
        out += [(j.parent, j.child, self.joint_transform(j, q)) for j in self._order]
        return out
