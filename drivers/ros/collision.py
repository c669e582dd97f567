# ruff: noqa: N803, N806  (T_a_b: the pose of frame b in frame a, as in drivers/ros)
"""The collision check of every motion the ROS drivers send: the bed and the robot itself.

:class:`CollisionChecker` puts a robot's collision geometry on the Pinocchio model of its
:class:`~bedtask_drivers.ros.kinematics.Kinematics` (``pin.GeometryModel``; ``pin.computeCollisions`` runs
coal) and adds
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
FINGER_LINKS = {"hsr": ("hand_l_spring_proximal_link", "hand_r_spring_proximal_link", "hand_l_distal_link",
                        "hand_r_distal_link"),
                "fetch": ("l_gripper_finger_link", "r_gripper_finger_link")}
#: the robot's own allowed-collision list (its MoveIt SRDF's disable_collisions pairs among the shaped links)
ALLOWED = {"hsr": URDF_DIR / "hsrb_disable_collisions.srdf", "fetch": URDF_DIR / "fetch_disable_collisions.srdf"}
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
        self.disabled = self._self_pairs(robot_ids, [{}] + list(home), ALLOWED[robot].read_text())
        for i in robot_ids:
            self.geom.addCollisionPair(pin.CollisionPair(i, self._bed))
            if i in self._finger:
                self.geom.addCollisionPair(pin.CollisionPair(i, self._under))
        pairs = [(p.first, p.second) for p in self.geom.collisionPairs]
        # two geometry datas, one per set of active pairs: the strict one (every link must clear the top) and
        # the one near an allowed touch point (the fingers may go ``blanket`` into it)
        strict = [self._under not in p for p in pairs]
        touch = [not (self._bed in p and self._finger & set(p)) for p in pairs]
        self._gd = {mode: pin.GeometryData(self.geom) for mode in ("strict", "touch")}
        for mode, active in (("strict", strict), ("touch", touch)):
            for k, on in enumerate(active):
                (self._gd[mode].activateCollisionPair if on else self._gd[mode].deactivateCollisionPair)(k)
        self._active = {mode: np.array(a) for mode, a in (("strict", strict), ("touch", touch))}
        self._pairs = pairs
        self._lever = self._levers()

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

    def _self_pairs(self, ids: list[int], home: list[Mapping[str, float]], srdf: str) -> list[tuple[str, str, str]]:
        """Add every robot-robot pair worth checking; return the disabled ones as ``(link, link, why)``: same or
        adjacent links, the robot's SRDF's disabled pairs, pairs in contact at a home posture."""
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
        before = {(p.first, p.second) for p in self.geom.collisionPairs}
        pin.removeCollisionPairsFromXML(m, self.geom, srdf)
        after = {(p.first, p.second) for p in self.geom.collisionPairs}
        disabled += [(self._link(a), self._link(b), "the robot's SRDF") for a, b in sorted(before - after)]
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
    def _levers(self) -> np.ndarray:
        """Per Pinocchio joint, a bound on how far (m) any shape it carries moves per unit of its motion: 1 for a
        prismatic joint, else the joint offsets from it to the farthest shape plus that shape's reach."""
        m, objs = self.model, self.geom.geometryObjects
        lever = np.zeros(m.njoints)
        for i in range(len(self._extent)):
            chain = list(m.supports[objs[i].parentJoint])
            for pos, J in enumerate(chain[1:], start=1):
                prismatic = "P" in m.joints[J].shortname().replace("JointModel", "")[:1]
                reach = sum(float(np.linalg.norm(m.jointPlacements[k].translation)) for k in chain[pos + 1:])
                lever[J] = max(lever[J], 1.0 if prismatic else reach + self._extent[i])
        return lever

    def _driven(self, name: str, mult: float = 1.0, off: float = 0.0) -> list[tuple[str, float, float]]:
        """``(joint, factor, offset)`` of every joint ``name`` sets: itself and its mimic joints, recursively."""
        out = [(name, mult, off)]
        for mj, (prim, k, o) in self.kin.mimic.items():
            if prim == name:
                out += self._driven(mj, mult * k, k * off + o)
        return out

    def prepare(self, joints: Sequence[str], T_root_bed: np.ndarray, fixed: Mapping[str, float] | None = None,
                touch_allowed: Sequence[Sequence[float]] = ()) -> None:
        """Set up :meth:`first_contact` for paths of ``joints`` (the other joints at ``fixed``), the bed at
        ``T_root_bed`` in the model's root frame, the fingers allowed into the blanket near ``touch_allowed``."""
        T_root_bed = np.asarray(T_root_bed, float)
        for obj, top in ((self._bed, self.bed.height), (self._under, self.bed.height - self.blanket)):
            self.geom.geometryObjects[obj].placement = pin.SE3(T_root_bed) * pin.SE3(np.eye(3), np.array(
                [0.0, 0.0, top / 2]))
        self._T_bed_root = np.linalg.inv(T_root_bed)
        self._touch_xy = np.array([p[:2] for p in touch_allowed], float).reshape(-1, 2)
        self._joints = list(joints)
        self._base = self.kin._qvec({k: v for k, v in (fixed or {}).items() if k not in self._joints})
        m, info = self.model, self.kin._jinfo
        self._cols, lever, moving = [], np.zeros(len(self._joints)), set()
        for c, name in enumerate(self._joints):
            for n, k, o in self._driven(name):
                iq, _, nq = info[n][:3]
                self._cols.append((c, iq, nq, k, o))
                jid = m.getJointId(n)
                lever[c] += abs(k) * self._lever[jid]
                moving.add(jid)
        self._col_lever = lever
        # pairs whose two shapes move together (or not at all) keep their result along the path: checked at its
        # first sample only
        objs = self.geom.geometryObjects
        moves = [frozenset(m.supports[objs[i].parentJoint]) & moving for i in range(self.geom.ngeoms)]
        self._rigid = np.array([moves[a] == moves[b] for a, b in self._pairs])

    def configurations(self, positions) -> np.ndarray:
        """Pinocchio configurations (rows) of the path ``positions`` (rows in the order of the prepared joints)."""
        pos = np.atleast_2d(np.asarray(positions, float))
        Q = np.tile(self._base, (len(pos), 1))
        for c, iq, nq, k, o in self._cols:
            v = k * pos[:, c] + o
            if nq == 2:
                Q[:, iq], Q[:, iq + 1] = np.cos(v), np.sin(v)
            else:
                Q[:, iq] = v
        return Q

    def samples(self, positions) -> tuple[np.ndarray, np.ndarray]:
        """The path ``positions`` filled in (joint-space interpolation) so that no shape moves more than ``step``
        between two samples, by the joints' lever bounds; and each sample's place on the path (point index, with
        the fraction of the segment before it)."""
        pos = np.atleast_2d(np.asarray(positions, float))
        travel = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(pos, axis=0)) @ self._col_lever)])
        if travel[-1] <= 0.0:
            return pos[:1], np.zeros(1)
        s = np.linspace(0.0, travel[-1], max(1, math.ceil(travel[-1] / self.step)) + 1)
        place = np.interp(s, travel, np.arange(len(pos), dtype=float))
        return np.column_stack([np.interp(s, travel, pos[:, c]) for c in range(pos.shape[1])]), place

    def first_contact(self, positions) -> tuple[int, str] | None:
        """The first sample of :meth:`samples` in contact and the mode (``strict``, ``touch``) that found it, or
        ``None`` for a free path (after :meth:`prepare`)."""
        Q = self.configurations(positions)
        m, data, geom, tool = self.model, self.data, self.geom, self.kin._tool
        try:
            for k in range(len(Q)):
                if k == 1:
                    self._set_rigid(False)
                if not pin.computeCollisions(m, data, geom, self._gd["strict"], Q[k], True):
                    continue
                if len(self._touch_xy):
                    tip = self._T_bed_root[:2, :3] @ pin.updateFramePlacement(m, data, tool).translation
                    near = np.min(np.linalg.norm(self._touch_xy - (tip + self._T_bed_root[:2, 3]), axis=1))
                    if near <= self.touch_radius:
                        if not pin.computeCollisions(m, data, geom, self._gd["touch"], Q[k], True):
                            continue
                        return k, "touch"
                return k, "strict"
        finally:
            self._set_rigid(True)
        return None

    def set_margin(self, margin: float) -> None:
        """Count shapes nearer than ``margin`` (m) as in contact (a planner's clearance; 0: touching only)."""
        for gd in self._gd.values():
            for req in gd.collisionRequests:
                req.security_margin = margin

    def _set_rigid(self, on: bool) -> None:
        for mode, gd in self._gd.items():
            for k in np.flatnonzero(self._rigid & self._active[mode]):
                (gd.activateCollisionPair if on else gd.deactivateCollisionPair)(int(k))

    def free(self, joints: Sequence[str], positions, T_root_bed: np.ndarray, fixed: Mapping[str, float] | None = None,
             touch_allowed: Sequence[Sequence[float]] = ()) -> bool:
        """Whether :meth:`check` would pass the path (without raising)."""
        self.prepare(joints, T_root_bed, fixed, touch_allowed)
        return self.first_contact(self.samples(positions)[0]) is None

    def check(self, joints: Sequence[str], positions, T_root_bed: np.ndarray, phase: str,
              fixed: Mapping[str, float] | None = None, touch_allowed: Sequence[Sequence[float]] = ()) -> int:
        """Check the joint path ``positions`` (rows in the order of ``joints``; the other joints at ``fixed``) with
        the bed at ``T_root_bed`` in the model's root frame; ``touch_allowed``: bed-frame points near which the
        fingers may touch the blanket.  Returns the number of samples checked; raises :class:`UnsafeMotion`."""
        pos = np.atleast_2d(np.asarray(positions, float))
        if pos.shape[1] != len(joints):
            raise ValueError(f"positions have {pos.shape[1]} columns for {len(joints)} joints")
        self.prepare(joints, T_root_bed, fixed, touch_allowed)
        rows, place = self.samples(pos)
        hit = self.first_contact(rows)
        if hit is not None:
            k, mode = hit
            idx = int(math.ceil(place[k] - 1e-9))
            raise UnsafeMotion(self._describe(phase, mode, idx, float(place[k]) == idx, len(pos)))
        return len(rows)

    def _describe(self, phase: str, mode: str, k: int, at_point: bool, n: int) -> str:
        gd = self._gd[mode]
        for (first, second), r, on in zip(self._pairs, gd.collisionResults, gd.activeCollisionPairs, strict=True):
            if on and r.isCollision():
                a, b = self._name(first), self._name(second)
                what = (f"{a} would touch {b}" if second not in (self._bed, self._under) else
                        f"{a} would hit the {'bed below the blanket layer' if second == self._under else 'bed'}")
                where = f"at point {k} of {n}" if at_point or k == 0 else f"between points {k - 1} and {k} of {n}"
                return f"{phase}: {what} {where}; the motion is not sent"
        return f"{phase}: a contact at point {k} of {n}; the motion is not sent"  # pragma: no cover

    def _name(self, i: int) -> str:
        return self._link(i) if i < len(self._extent) else self.geom.geometryObjects[i].name

    def describe(self) -> str:
        """One line: the geometry's source, the shapes and the pairs checked and disabled."""
        n_self = len(self._pairs) - len(self._extent) - len(self._finger)
        return (f"collision check: {self.source}, {len(self._extent)} shapes, {n_self} self pairs checked, "
                f"{len(self.disabled)} disabled (same or adjacent links, in contact at home), the bed as a box to "
                f"its top (the fingers {self.blanket * 100:.0f} cm into it near the grasp)")
