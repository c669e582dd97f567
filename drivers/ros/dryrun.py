"""The dry run of the ``hsr`` and ``fetch`` drivers: every motion planned and checked, none sent.

A :class:`~bedtask_drivers.ros.driver.RosManipulator` built with ``dry_run`` runs the tree as it would on the robot: it
observes with the real cameras and tf, the strategy selects pick points, and every motion is built by the same
code as in a real run (inverse kinematics, ruckig's timing within the URDF's limits, the collision check) up
to the moment it would be sent.  There :class:`DryRun` takes it: ``_send`` hands the goal to :meth:`DryRun.send`,
which writes it down and returns a :class:`PlannedGoal` in place of the action client, and ``_await`` hands
the wait to :meth:`DryRun.await_`, which ends the goals at once as planned.  Nothing is published on any
controller's goal topic (arm, head, base, ``move_base``, gripper); the action clients are still connected,
so a missing or misnamed controller is found as in a real run.

The robot does not move, so the driver plans each motion from a *virtual state* (:class:`VirtualState`: the
joints and the base's pose in the map frame): measured at each reset, then the planned end of every goal the
driver waited for (a goal cancelled or never waited for changes nothing).  The closing gripper is assumed to
hold the cloth; a pull is never stopped by the wrist's force.  The head is not moved either: every
observation is the camera's view from where the robot really stands (``ros-sim``'s reset puts it at the side;
on a robot the operator does), also for the far side, which the virtual robot drives to.

For each grasp-pull it writes, under its folder (``<run out>/plans`` through ``bedtask run --dry-run``):

* ``seed_<S>_<side>_grasp_<k>.json`` — the pick point and pull target, the outcome (``planned``, or
  ``refused`` with the reason), the virtual state before and after, the planned tool path (forward kinematics
  of the arm's trajectory, bed frame) and every goal that would have been sent, as its message
  (:func:`message_dict`: action name, joint names, positions, velocities, times, stamps; ``move_base`` goals);
* ``seed_<S>_<side>_grasp_<k>.png`` — the head camera image with the pick point, the pull target and the
  planned tool path projected into it (:func:`draw_plan`);
* ``seed_<S>_moves.json`` — the goals of the moves between grasps (the reset's posture, driving to a side).

The driver's hooks are small: ``_send``, ``_await``, ``release`` and the state reads (``_joints``,
``_T_map_base``) defer to this module in a dry run, ``_timed`` wraps each action's steps (:meth:`DryRun.action`),
``start_grasp_pull`` opens the grasp's plan (:meth:`DryRun.begin_grasp`), ``observe`` keeps the image.

A dry grasp ends with a :class:`~bedtask.types.GraspResult` whose ``info`` says ``dry_run`` and names its plan
file; the tree then goes on as usual (the bed is unchanged, so the check fails and it retries), so that
every attempt of the tree is planned.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np

from bedtask.errors import DriverError, DriverFault
from bedtask.fileio import write_atomic
from bedtask.geometry import project
from bedtask.imageio import save_rgb
from bedtask.media import draw_attempt
from bedtask.types import GraspResult, Observation

from .goals import ACTIVE, PREEMPTED, SUCCEEDED
from .transport import planar


def message_dict(msg):
    """A ROS message (genpy) as JSON-friendly data: fields by name, times and durations in seconds."""
    import genpy

    if isinstance(msg, genpy.Time | genpy.Duration):
        return msg.to_sec()
    if isinstance(msg, genpy.Message):
        return {name: message_dict(getattr(msg, name)) for name in msg.__slots__}
    if isinstance(msg, bytes):
        return list(msg)
    if isinstance(msg, list | tuple):
        return [message_dict(v) for v in msg]
    if isinstance(msg, float):
        return msg if math.isfinite(msg) else None
    return msg


def _pose2(T: np.ndarray) -> list[float]:
    return [round(float(T[0, 3]), 6), round(float(T[1, 3]), 6), round(math.atan2(T[1, 0], T[0, 0]), 6)]


@dataclass
class VirtualState:
    """Where the robot would be: its joints and its base's pose in the map frame."""

    joints: dict[str, float]
    T_map_base: np.ndarray

    def to_dict(self) -> dict:
        return {"joints": {k: round(float(v), 6) for k, v in sorted(self.joints.items())},
                "base_in_map": _pose2(self.T_map_base)}


class PlannedGoal:
    """A goal the dry run did not send, in place of its action client: ``get_state``, ``get_result`` and
    ``cancel_goal`` as actionlib's SimpleActionClient, the goal ending as planned when the driver awaits it."""

    def __init__(self, client, goal, name: str, record: dict) -> None:
        self.client, self.goal, self.name, self.record = client, goal, name, record
        self.state = ACTIVE

    def get_state(self) -> int:
        return self.state

    def get_result(self):
        # a gripper's result: stalled on the cloth (the dry run assumes the grasp holds)
        return SimpleNamespace(stalled=True, reached_goal=False, error_code=0, error_string="")

    def cancel_goal(self) -> None:
        if self.state == ACTIVE:
            self.state = PREEMPTED
            self.record["outcome"] = "cancelled"


class DryRun:
    """The goal recorder and virtual state of one driver's dry run, writing into ``folder``."""

    def __init__(self, driver, folder: str | Path) -> None:
        self.driver = driver
        self.folder = Path(folder)
        self.state: VirtualState | None = None
        self.seed: int | None = None
        self.observation: Observation | None = None
        self.attempt: dict | None = None
        self.moves: list[dict] = []
        self._grasps: dict[str, int] = {}
        #: the last goal planned for each action client (the driver awaits a client or what _send returned)
        self._latest: dict[int, PlannedGoal] = {}

    # -- the state ----------------------------------------------------------------------------------
    def begin_rollout(self, seed: int | None) -> None:
        """Measure the robot (joints and base) after a reset: the virtual state starts there."""
        d = self.driver
        self.state = None  # the driver's reads are the measured ones again
        self.state = VirtualState(d._joints(), d._T_map_base())
        self.seed = seed
        self.moves = []
        self._grasps = {}

    def observed(self, obs: Observation) -> None:
        self.observation = obs

    # -- goals ----------------------------------------------------------------------------------------
    def send(self, client, goal, name: str, now: bool = False) -> PlannedGoal:
        """Write ``goal`` down instead of sending it; ``now``: it takes effect at once (a release)."""
        rec = {"action": name, "type": getattr(goal, "_type", type(goal).__name__),
               "planned_at_ros_time": round(self.driver.t.now(), 6), "outcome": "sent, not awaited",
               "goal": message_dict(goal)}
        (self.attempt["goals"] if self.attempt is not None else self.moves).append(rec)
        planned = PlannedGoal(client, goal, name, rec)
        self._latest[id(client)] = planned
        if now:
            self._apply([planned])
            if self.attempt is None:
                self._write_moves()  # a release between actions (the end of a rollout, a fault) is kept too
        return planned

    def await_(self, clients: list, names: list[str], duration: float, phase: str):
        """The driver's wait for ``clients`` (their last planned goals, or the goals themselves): they end now,
        as planned, and the virtual state moves to their end.  Yields nothing (a generator, as ``_await``), so
        no check between the points (the wrist's force, the fingers) runs on the unmoved robot's sensors."""
        goals = [c if isinstance(c, PlannedGoal) else self._latest[id(c)] for c in clients]
        if any(hasattr(g.goal, "target_pose") for g in goals):
            duration = None  # move_base plans its own path: its time is not known before it runs
        for g in goals:
            g.record.update({"phase": phase, "duration_s": None if duration is None else round(float(duration), 6)})
        path = self._tool_path(goals)
        if path and self.attempt is not None:
            self.attempt["tool_path"].append({"phase": phase, "points": path})
        self._apply(goals)
        if duration is not None:
            self.driver._robot_time += float(duration)  # the robot time a real run would take for it
            if self.attempt is not None:
                self.attempt["planned_robot_time_s"] += float(duration)
        return [g.get_result() for g in goals]
        yield  # pragma: no cover - makes this a generator

    def _apply(self, goals: list[PlannedGoal]) -> None:
        d, st = self.driver, self.state
        for g in goals:
            if g.state == ACTIVE:
                g.state = SUCCEEDED
                g.record["outcome"] = "planned"
            if st is None:
                continue
            goal = g.goal
            if hasattr(goal, "trajectory") and goal.trajectory.points:
                q = goal.trajectory.points[-1].positions
                if d.base is not None and g.client is d.base:
                    st.T_map_base = self._T_map_odom() @ planar(*q[:3])
                else:
                    st.joints.update(zip(goal.trajectory.joint_names, map(float, q), strict=True))
            elif hasattr(goal, "target_pose"):
                p, o = goal.target_pose.pose.position, goal.target_pose.pose.orientation
                st.T_map_base = planar(p.x, p.y, 2.0 * math.atan2(o.z, o.w))
            elif hasattr(goal, "effort") or hasattr(goal, "command"):
                closing = goal.effort < 0 if hasattr(goal, "effort") else goal.command.position <= 0
                i = d.iface
                value = i.finger_holding if closing else i.finger_open
                st.joints.update({j: value for j in i.finger_joints})

    def _write_moves(self) -> None:
        if self.moves:
            self.folder.mkdir(parents=True, exist_ok=True)
            write_atomic(self.folder / f"seed_{self.seed}_moves.json",
                         json.dumps({"dry_run": True, "robot": self.driver.robot, "seed": self.seed,
                                     "goals": self.moves}, indent=1) + "\n")

    def _T_map_odom(self) -> np.ndarray:
        d = self.driver
        return d.t.transform(d.iface.map_frame, "odom", None, d.iface.timeouts.sensor)

    def _tool_path(self, goals: list[PlannedGoal]) -> list[list[float]]:
        """The tool point along the arm's trajectory among ``goals`` (with the base's, where one moves with
        it), in the bed frame."""
        d, st = self.driver, self.state
        arm = next((g for g in goals if g.client is d.arm and hasattr(g.goal, "trajectory")), None)
        if arm is None or st is None:
            return []
        base = next((g for g in goals if d.base is not None and g.client is d.base), None)
        T_bed_map = np.linalg.inv(d.T_map_bed)
        T_map_odom = self._T_map_odom() if base is not None else None
        traj = arm.goal.trajectory
        out = []
        for i, pt in enumerate(traj.points):
            q = {**st.joints, **dict(zip(traj.joint_names, pt.positions, strict=True))}
            T_map_base = (T_map_odom @ planar(*base.goal.trajectory.points[i].positions[:3])
                          if base is not None else st.T_map_base)
            p = T_bed_map @ T_map_base @ np.append(d.kin.fk(q)[:3, 3], 1.0)
            out.append([round(float(v), 5) for v in p[:3]])
        return out

    # -- actions ---------------------------------------------------------------------------------------
    def begin_grasp(self, grasp_point, target) -> None:
        d = self.driver
        side = d.side.value if d.side is not None else "none"
        self._grasps[side] = k = self._grasps.get(side, 0) + 1
        self.attempt = {
            "dry_run": True, "robot": d.robot, "seed": self.seed, "side": side, "grasp": k,
            "name": f"seed_{self.seed}_{side}_grasp_{k}",
            "pick_point": np.asarray(grasp_point, float).round(6).tolist(),
            "target": np.asarray(target, float).round(6).tolist(),
            "outcome": None, "reason": None, "detail": None, "release_point": None,
            "planned_robot_time_s": 0.0,
            "state_before": self.state.to_dict() if self.state is not None else None, "state_after": None,
            "observation": dict(self.observation.info or {}) if self.observation is not None else None,
            "tool_path": [], "goals": [],
        }

    def end_grasp(self, error: DriverError | None = None, result: GraspResult | None = None,
                  cancelled: bool = False) -> str:
        """Write the grasp's plan and picture, its outcome ``planned``, ``refused`` (``error``: the reason),
        ``fault`` (a :class:`~bedtask.errors.DriverFault`) or ``cancelled``; returns the plan file's name."""
        a, self.attempt = self.attempt, None
        if a is None:
            return ""
        a["outcome"] = ("cancelled" if cancelled else "planned" if error is None
                        else "fault" if isinstance(error, DriverFault) else "refused")
        if error is not None:
            a["reason"], a["detail"] = error.reason, str(error)
        if result is not None:
            a["release_point"] = np.asarray(result.release_point, float).round(6).tolist()
            a["tilt_deg"] = (result.info or {}).get("tilt_deg")
        a["planned_robot_time_s"] = round(a["planned_robot_time_s"], 6)
        a["state_after"] = self.state.to_dict() if self.state is not None else None
        self.folder.mkdir(parents=True, exist_ok=True)
        write_atomic(self.folder / f"{a['name']}.json", json.dumps(a, indent=1) + "\n")
        if self.observation is not None:
            save_rgb(self.folder / f"{a['name']}.png", draw_plan(self.observation, a))
        return f"{a['name']}.json"

    def action(self, name: str, steps):
        """Wrap an action's steps: a grasp-pull's plan is written when it ends (planned, refused or cancelled),
        and its result says it was a dry run; the goals of any other action go to the moves file."""
        if name != "grasp_pull" or self.attempt is None:
            try:
                return (yield from steps)
            finally:
                self._write_moves()
        try:
            result = yield from steps
        except DriverError as exc:
            self.end_grasp(exc)
            raise
        except GeneratorExit:
            self.end_grasp(cancelled=True)
            raise
        plan = self.end_grasp(result=result)
        if isinstance(result, GraspResult):
            result = dataclasses.replace(result, info={**(result.info or {}), "dry_run": True, "plan": plan})
        return result


#: the planned tool path's colour (RGB) per phase of a grasp-pull
PHASE_COLOURS = {"approach": (0, 200, 255), "pull": (0, 255, 0), "lower": (0, 255, 0), "retreat": (190, 190, 190)}


def draw_plan(obs: Observation, plan: dict) -> np.ndarray:
    """The head image with a grasp's plan over it: the pick point (red cross) and pull target (yellow arrow,
    :func:`bedtask.media.draw_attempt`), the planned tool path per phase (approach cyan, pull green, retreat
    grey; dots every point), the release point (magenta ring), and what was planned or why it was refused."""
    title = f"DRY RUN {plan['robot']} seed {plan['seed']}, {plan['side']} grasp {plan['grasp']}: {plan['outcome']}"
    if plan["outcome"] == "planned":
        title += f", {plan['planned_robot_time_s']:.1f} s of motion"
    img = draw_attempt(obs, None, plan["target"], plan["pick_point"], title)
    for seg in plan["tool_path"]:
        colour = PHASE_COLOURS.get(seg["phase"], (255, 255, 255))
        uv, z = project(np.asarray(seg["points"], float), obs.intrinsics, obs.camera_pose)
        ok = (z > 0) & np.all(np.isfinite(uv), axis=1)
        pts = np.round(uv[ok]).astype(np.int32)
        if len(pts) > 1:
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, (int(p[0]), int(p[1])), 2, colour, -1, cv2.LINE_AA)
    marks = [(plan["pick_point"], None)] + ([(plan["release_point"], (255, 0, 255))] if plan["release_point"] else [])
    for xyz, colour in marks:
        (u, v), z = project(np.asarray(xyz, float), obs.intrinsics, obs.camera_pose)
        if z > 0 and np.isfinite(u) and np.isfinite(v):
            if colour is None:
                cv2.drawMarker(img, (int(round(u)), int(round(v))), (255, 0, 0), cv2.MARKER_CROSS, 18, 2)
            else:
                cv2.circle(img, (int(round(u)), int(round(v))), 7, colour, 2, cv2.LINE_AA)
    lines = [[("view: the head camera from where the robot stands (it is not moved in a dry run)", None)]]
    if plan["outcome"] != "planned" and plan.get("detail"):
        lines.insert(0, [(f"{plan['reason']}: {plan['detail']}", (255, 120, 120))])
    lines.append([("x pick", (255, 0, 0)), ("-> pull target", (255, 220, 0))]
                 + [(f"- {k}", PHASE_COLOURS[k]) for k in ("approach", "pull", "retreat")]
                 + ([("o release", (255, 0, 255))] if plan["release_point"] else []))
    _text_lines(img, lines)
    return img


def _text_lines(img: np.ndarray, lines: list[list[tuple[str, tuple | None]]]) -> None:
    """``lines`` (each a list of (text, colour or white)) on black at the image's bottom, long texts wrapped."""
    font = cv2.FONT_HERSHEY_SIMPLEX
    h, w = img.shape[:2]
    scale = max(0.4, h / 1100)
    rows = []
    for parts in lines:
        if len(parts) == 1:
            rows += [[(t, parts[0][1])] for t in _wrap(parts[0][0], font, scale, w - 16)]
        else:
            rows.append(parts)
    th = cv2.getTextSize("Ag", font, scale, 1)[0][1] + 8
    y = h - 6 - th * len(rows)
    cv2.rectangle(img, (4, y - 2), (w - 4, h - 4), (0, 0, 0), -1)
    for i, parts in enumerate(rows):
        x = 8
        for text, colour in parts:
            cv2.putText(img, text, (x, y + th * (i + 1) - 6), font, scale, colour or (255, 255, 255), 1, cv2.LINE_AA)
            x += cv2.getTextSize(text + "  ", font, scale, 1)[0][0]


def _wrap(line: str, font, scale: float, width: int) -> list[str]:
    out = []
    while line:
        n = len(line)
        while n > 10 and cv2.getTextSize(line[:n], font, scale, 1)[0][0] > width:
            n -= 5
        out.append(line[:n])
        line = line[n:]
    return out
