# ruff: noqa: N803, N806  (T_a_b: the pose of frame b in frame a, as in drivers/ros)
"""The collision check of every motion the ROS drivers send: the bed and the robot itself.

:class:`CollisionChecker` puts a robot's collision geometry on the Pinocchio model of its
:class:`~drivers.ros.kinematics.Kinematics` (``pin.GeometryModel``; ``pin.computeCollisions`` runs coal) and adds
the bed: a box from the floor to the top surface (:class:`~bedtask.types.BedGeometry`, in the bed frame).  Its
:meth:`~CollisionChecker.check` takes a timed joint path as it will be sent (the points of the trajectory),
fills in samples wherever any collision shape would move more than ``step`` between two points (joint-space
interpolation, as a joint_trajectory_controller moves between its points), and raises
:class:`~bedtask.errors.UnsafeMotion` naming the first contact, its sample and the motion's phase.

The geometry is the URDF's own ``<collision>`` elements where Pinocchio can load them (meshes resolved through
``ROS_PACKAGE_PATH``); otherwise the primitive shapes shipped for the robot (``drivers/ros/urdf/*_collision.urdf``,
each size's source in the file), put on the links that have none.  :attr:`CollisionChecker.source` says which.

Pairs that are never checked, as a MoveIt SRDF's ``disable_collisions``: shapes on the same link, on links joined
by one joint (adjacent), and pairs already in contact at the robot's home postures (the URDF's zero and the
travel/observe posture).  The fingers may dip ``blanket`` m into the bed's top only within ``touch_radius`` (in
the plane) of the points passed as ``touch_allowed`` (the pick point and the pull's target), where the grasp is
meant to touch the blanket; every other link, and the fingers elsewhere, must clear the top.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from bedtask.errors import ConfigError, UnsafeMotion
from bedtask.types import BedGeometry

from .kinematics import URDF_DIR, Kinematics

try:
    import coal
    import pinocchio as pin
except ImportError:  # pragma: no cover - the extra 'ros' is missing
    coal = pin = None

#: the primitive collision shapes shipped per robot
PRIMITIVES = {"hsr": URDF_DIR / "hsrb_collision.urdf", "fetch": URDF_DIR / "fetch_collision.urdf"}
#: the finger links per robot: the only links that may touch the blanket at the grasp
FINGER_LINKS = {"hsr": ("hand_l_proximal_link", "hand_r_proximal_link", "hand_l_distal_link", "hand_r_distal_link"),
                "fetch": ("l_gripper_finger_link", "r_gripper_finger_link")}
BED, BED_UNDER_BLANKET = "bed", "bed_under_blanket"


def with_primitives(urdf_xml: str, primitives_xml: str) -> str:
    """``urdf_xml`` with the ``<collision>`` elements of ``primitives_xml`` added to the links of the same name
    that have none (a link missing from the URDF is skipped)."""
    robot = ET.fromstring(urdf_xml)
    links = {lk.get("name"): lk for lk in robot.findall("link")}
    for src in ET.fromstring(primitives_xml).findall("link"):
        dst = links.get(src.get("name"))
        if dst is not None and dst.find("collision") is None:
            dst.extend(src.findall("collision"))
    return ET.tostring(robot, encoding="unicode")


def _package_dirs() -> list[str]:
    return [d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]


def _load_geometry(model, urdf_xml: str, robot: str) -> tuple[object, str]:
    """The URDF's collision geometry if it has some Pinocchio loads, else the shipped primitives; and which."""
    if ET.fromstring(urdf_xml).find("link/collision") is not None:
        try:
            geom = pin.buildGeomFromUrdfString(model, urdf_xml, pin.GeometryType.COLLISION,
                                               package_dirs=_package_dirs())
            if geom.ngeoms:
                return geom, "the URDF's collision geometry"
        except (RuntimeError, ValueError, OSError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            source = f"shipped primitives ({PRIMITIVES[robot].name}; the URDF's collision geometry: {reason})"
        else:
            source = f"shipped primitives ({PRIMITIVES[robot].name}; the URDF's collision geometry is empty)"
    else:
        source = f"shipped primitives ({PRIMITIVES[robot].name}; the URDF has no collision geometry)"
    bare = ET.fromstring(urdf_xml)
    for link in bare.findall("link"):
        for c in link.findall("collision"):
            link.remove(c)
    xml = with_primitives(ET.tostring(bare, encoding="unicode"), Path(PRIMITIVES[robot]).read_text())
    return pin.buildGeomFromUrdfString(model, xml, pin.GeometryType.COLLISION), source


class CollisionChecker:
    """Checks joint paths of ``kin``'s robot against the bed and itself.

    Parameters
    ----------
    kin:
        the robot's kinematics (its Pinocchio model carries the geometry; mimic joints follow their primaries).
    urdf_xml:
        the robot's description (``/robot_description`` or the shipped one).
    robot:
        ``hsr`` or ``fetch``: which shipped primitives and finger links.
    bed:
        the bed's size; its frame has the origin on the floor under the top's centre, x along its length.
    home:
        postures (joint dicts) at which pairs in contact are disabled; the URDF's zero is always one.
    blanket:
        how deep (m) the fingers may go into the bed's top near an allowed touch point.
    touch_radius:
        how near (m, in the bed's plane) the tool point must be to an allowed touch point for that.
    step:
        the most (m) any collision shape moves between two checked samples.
    """

    def __init__(self, kin: Kinematics, urdf_xml: str, robot: str, bed: BedGeometry,
                 home: Sequence[Mapping[str, float]] = (), blanket: float = 0.03, touch_radius: float = 0.06,
                 step: float = 0.015) -> None:
        if pin is None:
            raise ConfigError("the collision check needs Pinocchio and coal: pip install 'pin==4.1.0'")
        if robot not in PRIMITIVES:
            raise ConfigError(f"no collision model for robot {robot!r} (known: {', '.join(PRIMITIVES)})")
        if not (0.0 <= blanket < bed.height and touch_radius >= 0.0 and step > 0.0):
            raise ConfigError(f"collision check: blanket {blanket} must lie in [0, bed height), touch_radius "
                              f"{touch_radius} >= 0, step {step} > 0")
        self.kin, self.bed, self.blanket, self.touch_radius, self.step = kin, bed, blanket, touch_radius, step
        self.model = kin.model
        self.data = self.model.createData()
        self.geom, self.source = _load_geometry(self.model, urdf_xml, robot)
        fingers = set(FINGER_LINKS[robot])
        robot_ids = list(range(self.geom.ngeoms))
        self._finger = {i for i in robot_ids if self._link(i) in fingers}
        self._bed = self._add_bed(BED, bed.height)
        self._under = self._add_bed(BED_UNDER_BLANKET, bed.height - blanket)
        self._extent = np.array([self._radius(i) for i in robot_ids])
        self.disabled = self._self_pairs(robot_ids, [{}] + list(home))
        for i in robot_ids:
            self.geom.addCollisionPair(pin.CollisionPair(i, self._bed))
            if i in self._finger:
                self.geom.addCollisionPair(pin.CollisionPair(i, self._under))
        self.gdata = pin.GeometryData(self.geom)
        pairs = list(self.geom.collisionPairs)
        self._strict = [k for k, p in enumerate(pairs) if self._under not in (p.first, p.second)]
        self._touch = [k for k, p in enumerate(pairs)
                       if not (self._bed in (p.first, p.second) and self._finger & {p.first, p.second})]
        self._mode = None

    # ------------------------------------------------------------------ building
    def _link(self, i: int) -> str:
        return self.model.frames[self.geom.geometryObjects[i].parentFrame].name

    def _radius(self, i: int) -> float:
        g = self.geom.geometryObjects[i]
        g.geometry.computeLocalAABB()
        box = g.geometry.aabb_local
        corners = np.array([box.min_, box.max_])
        return float(np.linalg.norm(np.abs(corners).max(axis=0)) + np.linalg.norm(g.placement.translation))

    def _add_bed(self, name: str, top: float) -> int:
        b = self.bed
        shape = coal.Box(b.length, b.width, top)
        obj = pin.GeometryObject(name, 0, 0, pin.SE3(np.eye(3), np.array([0.0, 0.0, top / 2])), shape)
        return self.geom.addGeometryObject(obj)

    def _self_pairs(self, ids: list[int], home: list[Mapping[str, float]]) -> list[tuple[str, str, str]]:
        """Add every robot-robot pair worth checking; return the disabled ones as ``(link, link, why)``."""
        m, objs = self.model, self.geom.geometryObjects
        disabled = []
        for i in ids:
            for j in ids[i + 1:]:
                ji, jj = objs[i].parentJoint, objs[j].parentJoint
                a, b = self._link(i), self._link(j)
                if ji == jj or m.parents[ji] == jj or m.parents[jj] == ji:
                    disabled.append((a, b, "same or adjacent link"))
                    continue
                self.geom.addCollisionPair(pin.CollisionPair(i, j))
        gdata = pin.GeometryData(self.geom)
        in_contact = set()
        for q in home:
            pin.computeCollisions(m, self.data, self.geom, gdata, self.kin._qvec(q), False)
            in_contact |= {k for k, r in enumerate(gdata.collisionResults) if r.isCollision()}
        for k in sorted(in_contact, reverse=True):
            p = self.geom.collisionPairs[k]
            disabled.append((self._link(p.first), self._link(p.second), "in contact at a home posture"))
            self.geom.removeCollisionPair(p)
        return disabled

    # ------------------------------------------------------------------ checking
    def _set_mode(self, touch: bool) -> None:
        if self._mode == touch:
            return
        active = set(self._touch if touch else self._strict)
        for k in range(len(self.geom.collisionPairs)):
            if k in active:
                self.gdata.activateCollisionPair(k)
            else:
                self.gdata.deactivateCollisionPair(k)
        self._mode = touch

    def _placements(self, qv: np.ndarray) -> np.ndarray:
        """(n_robot_geoms, 4, 4) placements of the robot's shapes at ``qv`` (also updates ``gdata``)."""
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata, qv)
        return np.array([self.gdata.oMg[i].homogeneous for i in range(len(self._extent))])

    def _subdivisions(self, a: np.ndarray, b: np.ndarray) -> int:
        """How many pieces the move between two placements needs so that no shape moves more than ``step``."""
        move = np.linalg.norm(b[:, :3, 3] - a[:, :3, 3], axis=1)
        rot = np.einsum("nij,nij->n", a[:, :3, :3], b[:, :3, :3])
        angle = np.arccos(np.clip((rot - 1.0) / 2.0, -1.0, 1.0))
        return max(1, math.ceil(float(np.max(move + angle * self._extent)) / self.step))

    def _samples(self, joints: Sequence[str], positions: np.ndarray, fixed: Mapping[str, float]):
        """``(index, fraction, q dict)`` along the path, dense enough for ``step``."""
        q = dict(fixed)

        def at(row):
            q.update(zip(joints, (float(x) for x in row), strict=True))
            return dict(q)

        prev_row, prev_q = positions[0], at(positions[0])
        yield 0, 0.0, prev_q
        prev_pl = self._placements(self.kin._qvec(prev_q))
        for k in range(1, len(positions)):
            row = positions[k]
            qk = at(row)
            pl = self._placements(self.kin._qvec(qk))
            n = self._subdivisions(prev_pl, pl)
            for s in range(1, n):
                yield k, s / n, at(prev_row + (row - prev_row) * (s / n))
            yield k, 1.0, qk
            prev_row, prev_pl = row, pl

    def check(self, joints: Sequence[str], positions, T_root_bed: np.ndarray, phase: str,
              fixed: Mapping[str, float] | None = None, touch_allowed: Sequence[Sequence[float]] = ()) -> int:
        """Check the joint path ``positions`` (rows in the order of ``joints``; the other joints at ``fixed``) with
        the bed at ``T_root_bed`` in the model's root frame; ``touch_allowed``: bed-frame points near which the
        fingers may touch the blanket.  Returns the number of samples checked; raises :class:`UnsafeMotion`."""
        pos = np.atleast_2d(np.asarray(positions, float))
        if pos.shape[1] != len(joints):
            raise ValueError(f"positions have {pos.shape[1]} columns for {len(joints)} joints")
        T_root_bed = np.asarray(T_root_bed, float)
        T_bed_root = np.linalg.inv(T_root_bed)
        for obj, top in ((self._bed, self.bed.height), (self._under, self.bed.height - self.blanket)):
            self.geom.geometryObjects[obj].placement = pin.SE3(T_root_bed) * pin.SE3(np.eye(3), np.array(
                [0.0, 0.0, top / 2]))
        touch_xy = np.array([p[:2] for p in touch_allowed], float).reshape(-1, 2)
        tool = self.kin._tool
        n = 0
        for k, frac, q in self._samples(joints, pos, fixed or {}):
            qv = self.kin._qvec(q)
            pin.forwardKinematics(self.model, self.data, qv)
            tip = (T_bed_root @ np.append(pin.updateFramePlacement(self.model, self.data, tool).translation, 1))[:2]
            self._set_mode(bool(len(touch_xy)) and float(np.min(np.linalg.norm(touch_xy - tip, axis=1)))
                           <= self.touch_radius)
            n += 1
            if pin.computeCollisions(self.model, self.data, self.geom, self.gdata, qv, True):
                raise UnsafeMotion(self._describe(phase, k, frac, len(pos)))
        return n

    def _describe(self, phase: str, k: int, frac: float, n: int) -> str:
        for p, r in zip(self.geom.collisionPairs, self.gdata.collisionResults, strict=True):
            if r.isCollision():
                a, b = (self._name(p.first), self._name(p.second))
                what = (f"{a} would touch {b}" if p.second not in (self._bed, self._under) else
                        f"{a} would hit the {'bed below the blanket layer' if p.second == self._under else 'bed'}")
                where = f"at point {k} of {n}" if frac >= 1.0 or k == 0 else f"between points {k - 1} and {k} of {n}"
                return f"{phase}: {what} {where}; the motion is not sent"
        return f"{phase}: a contact at point {k} of {n}; the motion is not sent"  # pragma: no cover

    def _name(self, i: int) -> str:
        return self._link(i) if i < len(self._extent) else self.geom.geometryObjects[i].name

    def describe(self) -> str:
        """One line: the geometry's source, the shapes and the pairs checked and disabled."""
        n_self = len(self.geom.collisionPairs) - len(self._extent) - len(self._finger)
        return (f"collision check: {self.source}, {len(self._extent)} shapes, {n_self} self pairs checked, "
                f"{len(self.disabled)} disabled (same or adjacent links, in contact at home), the bed as a box to "
                f"its top (the fingers {self.blanket * 100:.0f} cm into it near the grasp)")
