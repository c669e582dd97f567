"""The grasp-pull of the ``hsr`` and ``fetch`` drivers: its plan, its timing and the action that runs it.

A grasp-pull is planned whole before anything moves (:class:`GraspPlan`: every joint goal from inverse
kinematics, timed as the simulated robots time a pull, checked against collisions), then run as a sequence of
controller goals: open, approach, close, pull (stopped early on a taut blanket), release, retreat.
:class:`GraspPullAction` is a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from bedtask.errors import DriverError, DriverFault, GraspMissed, GraspSlipped, TargetUnreachable, UnsafeMotion
from bedtask.manipulator import ActionHandle
from bedtask.types import GraspResult, Side


@dataclass
class GraspPlan:
    """Every joint goal of one grasp-pull, planned before anything moves (:meth:`GraspPullAction._plan_grasp`).

    Joint dicts name the arm's joints (and, for a robot that moves its base while grasping, the planar base
    joints ``odom_x, odom_y, odom_t``: the base's pose in the frame ``root``)."""

    #: the frame the plan is in (4x4, map frame): the grasp stand, facing the bed (or where the base stopped)
    root: np.ndarray
    #: bed-frame points near which the fingers may touch the blanket: the pick point and the pull's target (the
    #: pull adds the point where a pull stopped early lays the cloth down)
    touch: tuple
    #: the planar base joints' bounds for inverse kinematics (``None``: a base that stays put)
    bounds: dict | None
    #: the height (m, in ``root``) the hand lowers the cloth to at the end of the pull
    down_z: float
    #: the hand's approach direction (unit vector in ``root``): straight down, or tilted towards the bed
    approach: tuple[float, float, float]
    #: the approach's tilt from straight down (deg, rounded to 0.1)
    tilt_deg: float
    #: the free-space move to the pre-grasp and the descent onto the pick point, and their least times from the
    #: start (s)
    approach_q: list[dict]
    approach_t: list[float]
    #: the held path (lift, pull over, lower onto the target) from the pick point, and its times (s)
    hold_q: list[dict]
    hold_t: list[float]


def records_grasp(start):
    """Decorator of ``start_grasp_pull``: in a dry run, open the grasp's plan before anything is planned
    (:mod:`bedtask_drivers.ros.dryrun`), and write it when the grasp is refused before its action starts."""
    @functools.wraps(start)
    def wrapper(self, grasp_point, target):
        if self._dry is None:
            return start(self, grasp_point, target)
        self._dry.begin_grasp(grasp_point, target)
        try:
            return start(self, grasp_point, target)
        except DriverError as exc:
            self._dry.end_grasp(exc)
            raise

    return wrapper


def smoothstep_inverse(y: np.ndarray) -> np.ndarray:
    """The inverse of ``3s^2 - 2s^3`` on [0, 1]: the time fraction at which a smooth segment covers ``y``."""
    y = np.clip(y, 0.0, 1.0)
    return 0.5 - np.sin(np.arcsin(1.0 - 2.0 * y) / 3.0)


class GraspPullAction:
    """The grasp-pull action (a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`)."""

    @records_grasp
    def start_grasp_pull(self, grasp_point, target) -> ActionHandle:
        ws = self.workspace()
        p = ws.check(grasp_point, "grasp point")
        t = ws.check(target, "pull target")
        side = self._side
        stand = self._grasp_stand(side)
        drive = not self.facts.planar_base  # a robot whose base stays put while grasping drives in first
        # every joint goal from inverse kinematics, refused before anything moves
        # (from the tucked arm, for a robot that drives in) and checked against the bed and the robot itself
        tucked = {k: v for k, v in self.facts.observe_posture.items() if k in self.iface.arm_joints}
        plan = self._plan_grasp(p, t, stand, None if drive else self._q_in(stand),
                                {**(tucked if drive else {}), **self._fingers_open()})
        self._check_plan(plan)
        wall0 = time.perf_counter()

        def steps():
            nonlocal plan
            yield from self._open_gripper("open", (0.0, 0.05))
            if drive:
                yield from self._tuck("tuck")
                yield from self._drive(stand, "drive in", (0.05, 0.15))
                # plan again from where the base really stopped (base motion is imperfect)
                plan = self._plan_grasp(p, t, self._T_map_base(), self._q_in(self._T_map_base()))
            clients, names, dur = self._send_motion(plan.approach_q, plan.approach_t, plan.root, "approach",
                                                    plan.touch)
            yield from self._await(clients, names, dur, "approach", (0.15, 0.35), start=self._motion_start)
            held = yield from self._close_gripper("close", (0.35, 0.4))
            if not held:
                yield from self._recover(plan, side)
                raise GraspMissed("the fingers closed on nothing: no cloth between them")
            stopped, slipped, release = yield from self._pull(plan)
            if slipped:
                yield from self._recover(plan, side)
                raise GraspSlipped("the cloth slipped out of the gripper during the pull")
            yield from self._open_gripper("release", (0.8, 0.85), scheduled=self._scheduled_open)
            yield from self._recover(plan, side, opened=True)
            return GraspResult(grasp_point=p, target=t, release_point=release,
                               pulled=float(np.linalg.norm(release[:2] - p[:2])), robot_time=self.robot_time,
                               wall_time=time.perf_counter() - wall0, slipped=False,
                               info={"stopped_by_force": stopped, "tilt_deg": plan.tilt_deg})

        return self._timed("grasp_pull", steps(), self._abort)

    def _plan_grasp(self, p: np.ndarray, t: np.ndarray, T_map_root: np.ndarray, q_now: dict | None,
                    start: dict | None = None) -> GraspPlan:
        """Every joint goal of a grasp-pull, planned in the frame ``T_map_root`` from the joints ``q_now``
        (``None``: from the grasp posture, for a base that will drive to ``T_map_root`` first; ``start``: joints
        that replace them where the free-space move to the pre-grasp begins, e.g. the tucked arm)."""
        mo, f = self.motion, self.facts
        to_root = lambda x: (np.linalg.inv(T_map_root) @ self.T_map_bed @ np.append(x, 1.0))[:3]  # noqa: E731
        seed = dict(f.grasp_posture)
        seed = {k: v for k, v in seed.items() if k in self._known_joints or k in f.base_joints}
        if q_now is None:
            q_now = dict(seed)
        bounds = dict(f.base_bounds) if f.planar_base else None
        pre = p + [0.0, 0.0, mo.approach_height]
        lift_z = max(p[2], t[2]) + mo.lift_height
        lift, over, down = (np.array([p[0], p[1], lift_z]), np.array([t[0], t[1], lift_z]),
                            np.array([t[0], t[1], t[2] + 0.01]))
        # the hand tilts towards the bed (the root frame's x: the base faces the bed when it grasps) where a
        # straight-down grasp does not reach
        tilts = np.arange(0.0, mo.max_tilt + 1e-9, mo.tilt_step) if mo.tilt_step > 0 else np.array([0.0])
        error = None
        for tilt in np.radians(tilts):
            approach = (math.sin(tilt), 0.0, -math.cos(tilt))
            try:
                q_pre = self.kin.ik(to_root(pre), {**q_now, **{k: v for k, v in seed.items()
                                                              if k not in f.base_joints}},
                                    approach=approach, bounds=bounds)
                descend = self.kin.cartesian_path(q_pre, [to_root(p)], step=mo.path_step, approach=approach,
                                                  bounds=bounds)
                hold = self.kin.cartesian_path(descend[-1], [to_root(lift), to_root(over), to_root(down)],
                                               step=mo.path_step, approach=approach, bounds=bounds)
                break
            except TargetUnreachable as exc:
                error = exc
        else:
            raise TargetUnreachable(f"{self.robot}: cannot grasp at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) and pull "
                                    f"to ({t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}): {error}") from None
        free, t_free = self._free_route({**q_now, **(start or {})}, q_pre, T_map_root, "approach", (p, t))
        return GraspPlan(
            root=T_map_root, touch=(p, t), bounds=bounds, down_z=float(to_root(down)[2]), approach=approach,
            tilt_deg=round(math.degrees(tilt), 1), approach_q=free + descend,
            approach_t=t_free + list(t_free[-1] + self._segment_times([q_pre] + descend, mo.descend_speed, 0.3)[1:]),
            hold_q=[descend[-1]] + hold, hold_t=self._hold_times([descend[-1]] + hold, lift, over, down, p))

    def _check_plan(self, plan: GraspPlan) -> None:
        """Check a grasp's approach and pull as :meth:`_send_motion` will time them, before anything moves: an
        unsafe one is an :class:`UnsafeMotion`."""
        joints = list(self.iface.arm_joints) + (list(self.facts.base_joints) if self.base is not None else [])
        for phase, qs, times in (("approach", plan.approach_q, plan.approach_t),
                                 ("pull", plan.hold_q, plan.hold_t)):
            rows = [[q.get(j, 0.0) for j in joints] for q in qs]
            path = self._timed_path(joints, rows, list(np.diff(np.asarray(times, float))))
            self._check_motion(joints, path.positions, plan.root, f"planned {phase}", fixed=qs[0],
                               touch=plan.touch)

    def _fingers_open(self) -> dict[str, float]:
        """The finger joints open (a free-space move is planned with the gripper as it will be)."""
        return {g: self.iface.finger_open for g in self.facts.gripper_joints}

    def _segment_times(self, qs: list[dict], speed: float, min_time: float) -> np.ndarray:
        """Times along a Cartesian path ``qs`` moving at ``speed`` with a smooth start and stop."""
        pos = np.array([self.kin.fk(q)[:3, 3] for q in qs])
        d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
        total = max(min_time, d[-1] / speed)
        times = total * smoothstep_inverse(d / max(d[-1], 1e-9))
        times[1:] = np.maximum(times[1:], np.maximum.accumulate(times)[:-1] + 1e-3)
        return times

    def _hold_times(self, hold: list[dict], lift, over, down, p) -> list[float]:
        """The simulated robots' pull timing over the held path: lift, pull and lower, each with a smooth start
        and stop (:meth:`bedtask_drivers.sim.grasping.Grasping._pull_path`)."""
        mo = self.motion
        pos = np.array([self.kin.fk(q)[:3, 3] for q in hold])
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
        legs = np.array([np.linalg.norm(lift - p), np.linalg.norm(over - lift), np.linalg.norm(down - over)])
        legs = legs * (cum[-1] / max(legs.sum(), 1e-9))  # the sampled path's length, split as the legs
        durations = [max(0.25, legs[0] / mo.lift_speed), max(0.3, legs[1] / mo.pull_speed), mo.lower_time]
        edges = np.concatenate([[0.0], np.cumsum(legs)])
        times = []
        for c in cum:
            k = int(min(2, max(0, np.searchsorted(edges, c, side="right") - 1)))
            frac = (c - edges[k]) / max(legs[k], 1e-9)
            times.append(sum(durations[:k]) + durations[k] * float(smoothstep_inverse(np.array(frac))))
        times = np.asarray(times)
        for i in range(1, len(times)):
            times[i] = max(times[i], times[i - 1] + 1e-3)
        return list(times)

    def _pull(self, plan: GraspPlan):
        """Lift, pull and lower while holding; stop the pull early on a taut blanket (the wrist's force), and
        lower from there.  The hand's opening is scheduled for the end of the motion where the gripper takes
        a start time (the HSR's hand trajectory), so the cloth is let go the moment the hand arrives.  Returns
        ``(stopped early, slipped, release point)``."""
        clients, names, dur = self._at_bed(plan.hold_q, plan.hold_t, plan, "pull")
        self._schedule_open(self._motion_start + dur - 0.05)
        gen = self._await(clients, names, dur, "pull", (0.4, 0.8), start=self._motion_start)
        stopped = False
        while True:
            try:
                step = next(gen)
            except StopIteration:
                break
            if not self._holding():
                gen.close()
                self._cancel_goals()
                return stopped, True, None
            if self._open_due is not None and self.t.now() >= self._open_due:
                # a gripper without a start time opens the moment the motion ends
                self._open_due = None
                self._scheduled_open = self._send(*self._open_goal())
            if not stopped and self._force() > self.motion.stop_force > 0:
                # stop at once (the taut blanket pulls harder while the hand moves on): cancel the pull, so the
                # controllers hold where they are, then lower from there, arm and base starting together
                gen.close()
                self._cancel_goals()
                stopped = True
                # the lowering starts where the arm holds: the joint state after the controllers have stopped, not
                # one heard while it still moved (a first point off the arm's position at time 0 is a jump)
                self._stopped(clients, names)
                q = self._q_in(plan.root, fresh=False)
                here = self.kin.fk(q)[:3, 3]
                try:
                    path = self.kin.cartesian_path(q, [[here[0], here[1], plan.down_z]], step=0.04,
                                                   approach=plan.approach, bounds=plan.bounds)
                except TargetUnreachable:
                    self._cancel_goals()
                    break
                times = self._segment_times([q] + path, 1e3, self.motion.lower_time)  # as the simulated robots
                # the cloth is laid down here: the fingers may touch the blanket here too (and lift off it after)
                at = (np.linalg.inv(self.T_map_bed) @ plan.root @ np.append(here, 1.0))[:3]
                plan.touch = (*plan.touch, at)
                clients, names, dur = self._at_bed([q] + path, list(times), plan, "lower")
                self._schedule_open(self._motion_start + dur - 0.05)
                gen = self._await(clients, names, dur, "lower", (0.75, 0.8), start=self._motion_start)
                continue
            yield step
        if not self._holding():
            return stopped, True, None
        return stopped, False, self._tool_in_bed()

    def _at_bed(self, qs: list[dict], times: list[float], plan: GraspPlan, phase: str):
        """:meth:`_send_motion` for a motion of the hand at the bed (holding the cloth, or just let go of it): an
        unsafe one is a :class:`DriverFault`, the robot stopped where it is (nothing is sent; the goals are
        cancelled and the gripper opened on the way out): no motion is known safe from there, so the operator
        takes over."""
        try:
            return self._send_motion(qs, times, plan.root, phase, plan.touch)
        except UnsafeMotion as exc:
            raise DriverFault(f"{exc} (the hand is at the bed: the robot is stopped there)") from None

    def _recover(self, plan: GraspPlan, side: Side, opened: bool = False):
        """Open the gripper (unless ``opened``), raise the hand, and take the arm (and the base) back to where
        the robot looks at the bed from ``side``."""
        mo, f = self.motion, self.facts
        if not opened:
            yield from self._open_gripper("open", (0.8, 0.85))
        root = plan.root
        q = self._q_in(root)
        up_pos = self.kin.fk(q)[:3, 3] + [0.0, 0.0, mo.retreat_height]
        try:
            up = self.kin.cartesian_path(q, [up_pos], step=0.05, approach=plan.approach, bounds=plan.bounds)
        except TargetUnreachable:
            up = []
        home = dict(up[-1] if up else q)
        home.update({k: v for k, v in f.observe_posture.items() if k in self.iface.arm_joints})
        if f.planar_base:
            T = np.linalg.inv(root) @ self._side_pose_map(side)
            home.update({"odom_x": float(T[0, 3]), "odom_y": float(T[1, 3]), "odom_t": math.atan2(T[1, 0], T[0, 0])})
        times = list(self._segment_times([q] + up, 0.25, 0.3)) if up else [0.0]
        try:  # (the fingers as they will be: open)
            free, t_free = self._free_route({**(up[-1] if up else q), **self._fingers_open()}, home, root, "retreat",
                                            plan.touch)
        except UnsafeMotion as exc:
            raise DriverFault(f"{exc} (the hand is at the bed: the robot is stopped there)") from None
        times += [times[-1] + t for t in t_free[1:]]
        clients, names, dur = self._at_bed([q] + up + free[1:], times, plan, "retreat")
        yield from self._await(clients, names, dur, "retreat", (0.85, 0.95), start=self._motion_start)
        if not f.planar_base:
            yield from self._drive(self._side_pose_map(side), "drive out", (0.95, 0.98))
        yield from self._look("look")
        self._side = side
        self._settled = self._now()
