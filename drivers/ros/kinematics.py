"""The ROS drivers' kinematics: forward and inverse kinematics over a robot's own URDF, on Pinocchio.

:class:`Kinematics` wraps a Pinocchio model built from the URDF text (the robot's ``/robot_description``,
or the descriptions shipped in ``drivers/ros/urdf``):

* :meth:`Kinematics.fk` -- the pose of the tool point (a point fixed in the tool frame: between the
  fingertips, where the cloth is pinched) in the root frame;
* :meth:`Kinematics.ik` -- joint values that put the tool point on a position with the gripper pointing
  along ``approach`` (free rotation about it), within the joint limits and per-call bounds: damped least
  squares on Pinocchio's frame Jacobian (the closed-loop IK pattern of Pinocchio's documentation), clamped
  to the limits, raising :class:`bedtask.errors.TargetUnreachable` saying why when it cannot get within
  5 mm and 10 degrees;
* :meth:`Kinematics.cartesian_path` -- IK along straight lines, sampled every ``step`` m, warm-started;
* :meth:`Kinematics.look_at` -- head pan/tilt so that a camera's optical axis passes through a point.

Mimic joints (the HSR's ``torso_lift_joint`` = 0.5 x ``arm_lift_joint``; its finger joints) are honoured
by mapping: Pinocchio 4.1's URDF parser refuses the HSR's mimic (its primary joint lies below the mimic
joint in the tree), so the model is built without mimic and this module sets each mimic joint from its
primary (``multiplier * q + offset``) and folds its Jacobian column into the primary's.

With ``planar_base=True`` three virtual joints are put above the URDF's root link, the HSR whole-body
convention (what its omni base controller takes): ``odom_x``, ``odom_y`` (prismatic along the odom
frame's x, y) and ``odom_t`` (about z); the root frame is then ``odom``.

The per-robot facts the drivers read (frames, joints, tool point, postures, stand-off distances) are
:data:`bedtask_drivers.ros.bodies.ROBOT_KINEMATICS`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from bedtask.errors import ConfigError, TargetUnreachable

try:  # the ``pin`` wheel (extra ``ros``); imported lazily so that this module can be read without it
    import pinocchio as pin
except ImportError:  # pragma: no cover - exercised where pin is missing
    pin = None

URDF_DIR = Path(__file__).resolve().parent / "urdf"

#: names of the virtual planar-base joints and of the root link above them
PLANAR_JOINTS = ("odom_x", "odom_y", "odom_t")
PLANAR_ROOT = "odom"

#: acceptance of an IK solution (the interface's promise) and the solver's own target
POS_TOL = 0.005
ANG_TOL = math.radians(10.0)
_POS_EPS = 1e-4
_ANG_EPS = 1e-3
#: largest change of any joint between two samples of a Cartesian path (rad, or m for prismatic joints)
MAX_JUMP = 0.5


# --------------------------------------------------------------------------------------------------
# URDF helpers (plain XML, shared by nothing outside this module)
# --------------------------------------------------------------------------------------------------

def _root_link(robot: ET.Element) -> str:
    children = {j.find("child").get("link") for j in robot.findall("joint")}
    roots = [lk.get("name") for lk in robot.findall("link") if lk.get("name") not in children]
    if len(roots) != 1:
        raise ConfigError(f"URDF has {len(roots)} root links ({', '.join(roots[:4])}), expected one")
    return roots[0]


def with_planar_base(urdf_xml: str) -> str:
    """``urdf_xml`` with ``odom`` -> odom_x -> odom_y -> odom_t -> (the URDF's root link) put above it."""
    robot = ET.fromstring(urdf_xml)
    root = _root_link(robot)
    chain = [("odom_x", "prismatic", "1 0 0", PLANAR_ROOT, "odom_x_link"),
             ("odom_y", "prismatic", "0 1 0", "odom_x_link", "odom_y_link"),
             ("odom_t", "continuous", "0 0 1", "odom_y_link", root)]
    for pos, name in enumerate((PLANAR_ROOT, "odom_x_link", "odom_y_link")):
        robot.insert(pos, ET.Element("link", name=name))
    for k, (name, typ, axis, parent, child) in enumerate(chain):
        j = ET.Element("joint", name=name, type=typ)
        ET.SubElement(j, "origin", xyz="0 0 0", rpy="0 0 0")
        ET.SubElement(j, "axis", xyz=axis)
        ET.SubElement(j, "parent", link=parent)
        ET.SubElement(j, "child", link=child)
        lim = {"effort": "100", "velocity": "1"}
        if typ == "prismatic":
            lim.update(lower="-100", upper="100")
        ET.SubElement(j, "limit", **lim)
        robot.insert(3 + k, j)
    return ET.tostring(robot, encoding="unicode")


def _mimics(urdf_xml: str) -> dict[str, tuple[str, float, float]]:
    out = {}
    for j in ET.fromstring(urdf_xml).findall("joint"):
        m = j.find("mimic")
        if m is not None:
            out[j.get("name")] = (m.get("joint"), float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0)))
    return out


def _rot_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1 + 1e-9:
        p = np.cross(a, [1.0, 0, 0])
        if np.linalg.norm(p) < 1e-6:
            p = np.cross(a, [0, 1.0, 0])
        p /= np.linalg.norm(p)
        return 2 * np.outer(p, p) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


# --------------------------------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------------------------------

class Kinematics:
    """Forward/inverse kinematics of one robot's arm on its URDF.

    Parameters
    ----------
    urdf_xml:
        the URDF text.
    tool_frame:
        a link (frame) of the URDF the tool point is fixed in.
    tool_offset:
        the tool point in ``tool_frame`` (m).
    joints:
        the joints IK may move, in order (others keep the values given in the seed, or 0); mimic joints
        follow their primaries and cannot be listed.  ``None``: every movable, non-mimic joint.
    planar_base:
        put the virtual ``odom_x``, ``odom_y``, ``odom_t`` joints above the root link (they may then be
        listed in ``joints``; their default limits are +-100 m and free rotation, restrict them per call
        with ``bounds``).
    tool_axis:
        the axis of ``tool_frame`` that points out of the gripper (the approach direction of a grasp).
    """

    def __init__(self, urdf_xml: str, tool_frame: str, tool_offset: Sequence[float] = (0.0, 0.0, 0.0),
                 joints: Sequence[str] | None = None, planar_base: bool = False,
                 tool_axis: Sequence[float] = (0.0, 0.0, 1.0)):
        if pin is None:
            raise ConfigError("the ROS drivers' kinematics need Pinocchio: pip install 'pin==4.1.0' "
                              "(the extra 'ros')")
        xml = with_planar_base(urdf_xml) if planar_base else urdf_xml
        self.planar_base = planar_base
        self.root_frame = _root_link(ET.fromstring(xml))
        self.model = pin.buildModelFromXML(xml)  # mimic handled here (see the module docstring)
        self.data = self.model.createData()
        self.mimic = _mimics(xml)
        m = self.model
        # per joint: (idx_q, idx_v, nq, lower, upper, kind)
        self._jinfo: dict[str, tuple[int, int, int, float, float, str]] = {}
        for jid in range(1, m.njoints):
            jm, name = m.joints[jid], m.names[jid]
            if jm.nq == 2:  # continuous (cos, sin)
                lo, hi, kind = -math.inf, math.inf, "continuous"
            else:
                lo, hi = float(m.lowerPositionLimit[jm.idx_q]), float(m.upperPositionLimit[jm.idx_q])
                kind = "prismatic" if "P" in jm.shortname().replace("JointModel", "")[:1] else "revolute"
            self._jinfo[name] = (jm.idx_q, jm.idx_v, jm.nq, lo, hi, kind)
        for mj, (prim, _, _) in self.mimic.items():
            if mj not in self._jinfo or prim not in self._jinfo:
                raise ConfigError(f"URDF mimic joint {mj!r} -> {prim!r}: joint not in the model")
        movable = [n for n in self._jinfo if n not in self.mimic]
        self.joints = list(joints) if joints is not None else movable
        for n in self.joints:
            if n not in self._jinfo:
                hint = " (planar_base is off)" if n in PLANAR_JOINTS else ""
                raise ConfigError(f"joint {n!r} is not in the URDF{hint}")
            if n in self.mimic:
                raise ConfigError(f"joint {n!r} mimics {self.mimic[n][0]!r}: list the primary instead")
        # the tool point as an operational frame
        if not m.existFrame(tool_frame):
            raise ConfigError(f"tool frame {tool_frame!r} is not in the URDF")
        f = m.frames[m.getFrameId(tool_frame)]
        self.tool_frame = tool_frame
        self.tool_offset = np.asarray(tool_offset, float)
        self.tool_axis = np.asarray(tool_axis, float) / np.linalg.norm(tool_axis)
        place = f.placement * pin.SE3(np.eye(3), self.tool_offset)
        self._tool = m.addFrame(pin.Frame("bedtask_tool_point", f.parentJoint, m.getFrameId(tool_frame), place,
                                          pin.FrameType.OP_FRAME))
        self.data = m.createData()
        # mimic folding: for each listed joint, the (v index, factor) columns it drives
        self._cols = {n: self._driven(n) for n in self._jinfo if n not in self.mimic}

    # ---------------------------------------------------------------- joint bookkeeping
    def _driven(self, name: str) -> list[tuple[int, float]]:
        cols = [(self._jinfo[name][1], 1.0)]
        for mj, (prim, mult, _) in self.mimic.items():
            if prim == name:
                cols += [(v, mult * k) for v, k in self._driven(mj)]
        return cols

    @property
    def joint_limits(self) -> dict[str, tuple[float, float]]:
        """``{joint: (lower, upper)}`` of every movable, non-mimic joint (continuous joints: +-inf)."""
        return {n: (i[3], i[4]) for n, i in self._jinfo.items() if n not in self.mimic}

    def _full(self, q: Mapping[str, float]) -> dict[str, float]:
        vals = {n: float(q.get(n, 0.0)) for n in self._jinfo if n not in self.mimic}
        unknown = set(q) - set(self._jinfo)
        if unknown:
            raise ConfigError(f"unknown joint(s) {', '.join(sorted(unknown))}")

        def value(n):
            if n in self.mimic:
                prim, mult, off = self.mimic[n]
                return mult * value(prim) + off
            return vals[n]
        return {n: value(n) for n in self._jinfo}

    def _qvec(self, q: Mapping[str, float]) -> np.ndarray:
        qv = pin.neutral(self.model)
        for n, v in self._full(q).items():
            iq, _, nq, *_ = self._jinfo[n]
            if nq == 2:
                qv[iq], qv[iq + 1] = math.cos(v), math.sin(v)
            else:
                qv[iq] = v
        return qv

    # ---------------------------------------------------------------- forward kinematics
    def frame_pose(self, q: Mapping[str, float], frame: str) -> np.ndarray:
        """4x4 pose of URDF link/frame ``frame`` in the root frame at joint values ``q`` (missing: 0)."""
        if not self.model.existFrame(frame):
            raise ConfigError(f"frame {frame!r} is not in the URDF")
        fid = self.model.getFrameId(frame)
        pin.forwardKinematics(self.model, self.data, self._qvec(q))
        return pin.updateFramePlacement(self.model, self.data, fid).homogeneous.copy()

    def fk(self, q: Mapping[str, float]) -> np.ndarray:
        """4x4 pose of the tool point (orientation of the tool frame) in the root frame."""
        pin.forwardKinematics(self.model, self.data, self._qvec(q))
        return pin.updateFramePlacement(self.model, self.data, self._tool).homogeneous.copy()

    # ---------------------------------------------------------------- inverse kinematics
    def _box(self, names: Sequence[str], bounds: Mapping[str, tuple[float, float]] | None):
        lo = np.array([self._jinfo[n][3] for n in names])
        hi = np.array([self._jinfo[n][4] for n in names])
        for n, (a, b) in (bounds or {}).items():
            if n not in self._jinfo:
                raise ConfigError(f"bounds name unknown joint {n!r}")
            if n in names:
                k = names.index(n)
                lo[k], hi[k] = max(lo[k], a), min(hi[k], b)
                if lo[k] > hi[k]:
                    raise ConfigError(f"bounds for {n!r} ({a}, {b}) leave nothing within its limits")
        return lo, hi

    def _solve(self, target, approach, theta, names, lo, hi, fixed, max_iter=200):
        """Damped-least-squares CLIK from ``theta``; returns (theta, pos_err, ang_err, at_limit names)."""
        m, d, fid = self.model, self.data, self._tool
        q = dict(fixed)
        cols = [self._cols[n] for n in names]
        theta = np.clip(theta, lo, hi)
        lam2 = 1e-4
        best, since = None, 0
        for _ in range(max_iter):
            q.update(zip(names, theta, strict=True))
            qv = self._qvec(q)
            pin.forwardKinematics(m, d, qv)
            pose = pin.updateFramePlacement(m, d, fid)
            a = pose.rotation @ self.tool_axis
            ep = target - pose.translation
            er = np.cross(a, approach)
            ang = math.atan2(np.linalg.norm(er), float(np.dot(a, approach)))
            pe = float(np.linalg.norm(ep))
            if best is None or pe + 0.1 * ang < best[1] + 0.1 * best[2] - 1e-6:
                best, since = (theta.copy(), pe, ang), 0
            else:
                since += 1
            if (pe < _POS_EPS and ang < _ANG_EPS) or since > 25:  # converged, or stuck (at reach/limits)
                break
            if ang > 1e-9 and np.linalg.norm(er) > 1e-12:
                er = er / np.linalg.norm(er) * ang
            jac_full = pin.computeFrameJacobian(m, d, qv, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            jac6 = np.zeros((6, len(names)))
            for k, cl in enumerate(cols):
                for v, f in cl:
                    jac6[:, k] += f * jac_full[:, v]
            proj = np.eye(3) - np.outer(a, a)  # rotation about the approach axis is free
            jac = np.vstack([jac6[:3], proj @ jac6[3:]])
            e = np.concatenate([ep, er])
            # joints sitting on a bound and pushed outwards are frozen for this step
            g = jac.T @ e
            frozen = ((theta <= lo + 1e-9) & (g < 0)) | ((theta >= hi - 1e-9) & (g > 0))
            jac[:, frozen] = 0.0
            dq = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), e)
            step = np.max(np.abs(dq))
            if step > 0.3:
                dq *= 0.3 / step
            theta = np.clip(theta + dq, lo, hi)
        th, pe, ang = best
        at_lim = [n for n, t, a_, b_ in zip(names, th, lo, hi, strict=True) if t <= a_ + 1e-6 or t >= b_ - 1e-6]
        return th, pe, ang, at_lim

    def ik(self, position: Sequence[float], q_seed: Mapping[str, float],
           approach: Sequence[float] = (0.0, 0.0, -1.0),
           bounds: Mapping[str, tuple[float, float]] | None = None, restarts: int = 6) -> dict[str, float]:
        """Joint values (``self.joints``) putting the tool point at ``position`` (root frame) with the
        tool axis along ``approach``, free rotation about it, within the joint limits and ``bounds``.

        Starts from ``q_seed`` (joints not in ``self.joints`` keep its values), then from a few
        deterministic restarts.  Raises :class:`TargetUnreachable` when no solution within 5 mm and
        10 degrees is found, naming the closest miss and the joints that stopped at a limit or bound."""
        target = np.asarray(position, float).reshape(3)
        if not np.all(np.isfinite(target)):
            raise TargetUnreachable(f"target {target} is not finite")
        app = np.asarray(approach, float)
        app = app / np.linalg.norm(app)
        names = list(self.joints)
        lo, hi = self._box(names, bounds)
        fixed = {n: float(v) for n, v in q_seed.items() if n not in names}
        seed = np.array([float(q_seed.get(n, 0.0)) for n in names])
        rng = np.random.default_rng(12345)
        best = None
        for k in range(restarts + 1):
            if k == 0:
                start = seed
            else:  # restart: the arm joints drawn within their (finite) box, around the seed otherwise
                flo = np.where(np.isfinite(lo), lo, seed - math.pi)
                fhi = np.where(np.isfinite(hi), hi, seed + math.pi)
                start = flo + rng.random(len(names)) * (fhi - flo)
                for i, n in enumerate(names):  # keep the base where it was seeded
                    if n in PLANAR_JOINTS:
                        start[i] = np.clip(seed[i], lo[i], hi[i])
            th, pe, ang, at_lim = self._solve(target, app, start, names, lo, hi, fixed)
            if best is None or pe + 0.1 * ang < best[1] + 0.1 * best[2]:
                best = (th, pe, ang, at_lim)
            if pe < POS_TOL and ang < ANG_TOL and pe < 10 * _POS_EPS and ang < 10 * _ANG_EPS:
                break
            if best[1] > 0.25:  # far out of reach: restarts cannot help
                break
        th, pe, ang, at_lim = best
        if not (pe < POS_TOL and ang < ANG_TOL):
            why = "out of reach"
            if at_lim:
                why += f" (stopped with {', '.join(at_lim)} at a joint limit or bound)"
            raise TargetUnreachable(
                f"target ({target[0]:.3f}, {target[1]:.3f}, {target[2]:.3f}) m in {self.root_frame}: {why}; "
                f"closest tool point {pe * 1000:.0f} mm away, gripper {math.degrees(ang):.0f} deg off the approach")
        return {n: float(v) for n, v in zip(names, th, strict=True)}

    def cartesian_path(self, q_start: Mapping[str, float], waypoints: Sequence[Sequence[float]],
                       step: float = 0.02, approach: Sequence[float] = (0.0, 0.0, -1.0),
                       bounds: Mapping[str, tuple[float, float]] | None = None) -> list[dict[str, float]]:
        """IK along straight lines from the tool point at ``q_start`` through ``waypoints`` (root frame),
        sampled at most ``step`` m apart, each warm-started from the one before.  Returns one joint dict
        per sample after the start, the last one at the last waypoint.  Raises
        :class:`TargetUnreachable` when a sample has no solution or any joint jumps more than
        ``MAX_JUMP`` (0.5 rad / m) between two samples."""
        if step <= 0:
            raise ConfigError(f"cartesian_path step must be > 0, got {step}")
        prev = np.asarray(self.fk(q_start)[:3, 3])
        q = dict(q_start)
        out: list[dict[str, float]] = []
        for wp in waypoints:
            wp = np.asarray(wp, float).reshape(3)
            n = max(1, int(math.ceil(np.linalg.norm(wp - prev) / step - 1e-9)))
            for i in range(1, n + 1):
                a, b = prev + (wp - prev) * ((i - 1) / n), prev + (wp - prev) * (i / n)
                sol = self._path_sample(q, a, b, approach, bounds, first=not out)
                q.update(sol)
                out.append(sol)
            prev = wp
        return out

    def _path_sample(self, q, a, b, approach, bounds, first, depth=0):
        """IK at ``b`` warm-started from ``q`` (at ``a``); a jump above MAX_JUMP is retried through the
        midpoint (down to 1/16 of the step), so that only a real discontinuity fails."""
        try:
            sol = self.ik(b, q, approach=approach, bounds=bounds, restarts=6 if first else 0)
        except TargetUnreachable as exc:
            raise TargetUnreachable(f"Cartesian path breaks at sample ({b[0]:.3f}, {b[1]:.3f}, "
                                    f"{b[2]:.3f}) m: {exc}") from None
        last = np.array([float(q.get(j, 0.0)) for j in self.joints])
        jump = np.abs(np.array([sol[j] for j in self.joints]) - last)
        if jump.max() <= MAX_JUMP or first:
            return sol
        if depth < 4:
            mid = (a + b) / 2
            qm = dict(q)
            qm.update(self._path_sample(q, a, mid, approach, bounds, False, depth + 1))
            sol = self._path_sample(qm, mid, b, approach, bounds, False, depth + 1)
            jump = np.abs(np.array([sol[j] for j in self.joints]) - np.array([qm[j] for j in self.joints]))
            if jump.max() <= MAX_JUMP:
                return sol
        j = self.joints[int(jump.argmax())]
        raise TargetUnreachable(f"Cartesian path breaks at ({b[0]:.3f}, {b[1]:.3f}, {b[2]:.3f}) m: "
                                f"{j} jumps {jump.max():.2f} between samples")

    # ---------------------------------------------------------------- head
    def head_joints_for(self, camera_frame: str) -> list[str]:
        """The revolute joints (not planar base, not mimic) between the root and ``camera_frame``."""
        m = self.model
        jid = m.frames[m.getFrameId(camera_frame)].parentJoint
        out = []
        while jid > 0:
            n = m.names[jid]
            if self._jinfo[n][5] == "revolute" and n not in self.mimic and n not in PLANAR_JOINTS:
                out.append(n)
            jid = m.parents[jid]
        return out[::-1]

    def look_at(self, q: Mapping[str, float], target: Sequence[float], camera_frame: str,
                joints: Sequence[str] | None = None) -> dict[str, float]:
        """Head joint values (default: the revolute joints above ``camera_frame``, e.g. pan and tilt) so
        that the optical z axis of ``camera_frame`` passes through ``target`` (root frame); the other
        joints stay at ``q``.  Raises :class:`TargetUnreachable` when the head's limits do not allow it
        (more than 0.5 degree off)."""
        if not self.model.existFrame(camera_frame):
            raise ConfigError(f"camera frame {camera_frame!r} is not in the URDF")
        m, d = self.model, self.data
        fid = m.getFrameId(camera_frame)
        names = list(joints) if joints is not None else self.head_joints_for(camera_frame)
        cols = [self._cols[n] for n in names]
        lo = np.array([self._jinfo[n][3] for n in names])
        hi = np.array([self._jinfo[n][4] for n in names])
        tgt = np.asarray(target, float)
        qd = dict(q)
        th = np.clip(np.array([float(q.get(n, 0.0)) for n in names]), lo, hi)
        ang = math.pi
        for _ in range(100):
            qd.update(zip(names, th, strict=True))
            qv = self._qvec(qd)
            pin.forwardKinematics(m, d, qv)
            pose = pin.updateFramePlacement(m, d, fid)
            z = pose.rotation[:, 2]
            u = tgt - pose.translation
            dist = np.linalg.norm(u)
            if dist < 1e-6:
                raise TargetUnreachable("look_at target is at the camera")
            u /= dist
            e = np.cross(z, u)
            ang = math.atan2(np.linalg.norm(e), float(np.dot(z, u)))
            if ang < 1e-5:
                break
            e = e / max(np.linalg.norm(e), 1e-12) * ang
            jac_full = pin.computeFrameJacobian(m, d, qv, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            jac = np.zeros((3, len(names)))
            for k, cl in enumerate(cols):
                for v, f in cl:
                    jac[:, k] += f * jac_full[3:, v]
            dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-6 * np.eye(3), e)
            th = np.clip(th + dq, lo, hi)
        if ang > math.radians(0.5):
            raise TargetUnreachable(f"the head cannot point {camera_frame} at ({tgt[0]:.3f}, {tgt[1]:.3f}, "
                                    f"{tgt[2]:.3f}) m: {math.degrees(ang):.1f} deg off within the joint limits")
        return {n: float(v) for n, v in zip(names, th, strict=True)}
