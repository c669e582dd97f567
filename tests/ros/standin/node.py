# ruff: noqa: N802, N803, N806  (T_a_b: the pose of frame b in frame a, as in drivers/ros)
"""The stand-in robot: one ROS 1 node that is an HSR or a Fetch as far as its public interfaces go.

Run: ``python tests/ros/standin/node.py --config cfg.json`` with ROS_MASTER_URI set.  It prints ``standin
serving`` once everything is advertised.  The config (JSON) keys: ``robot`` (hsr | fetch), ``record`` (the JSONL
file every goal, cancel, result, fault and fingertip clearance is appended to), ``bed_pose`` ([x, y, yaw] of the bed
in map), ``bed`` ({width, length, height}), ``start`` ([x, y, yaw] of the base in map), ``map_odom`` ([x, y, yaw]),
``fault`` ({kind: arm_abort | arm_silent | base_reject | camera_stop | tf_stop, trigger: now |
grasp}), ``taut_after`` (m of
horizontal pull after which the HSR's wrist reads 10 N; 0: never), ``rate`` (joint_states Hz), ``joints`` ({joint:
position} at the start, where the robot was left; the others start at 0, clamped into their limits).

What it implements, from the interface definitions and the real controllers' documented behaviour
(ros_controllers' joint_trajectory_controller, hsrb_controllers, fetch_ros), not from ``drivers/ros/bridge``:

- each FollowJointTrajectory controller (arm, head, HSR omni base on ``odom_x/odom_y/odom_t``, HSR hand) as
  joint_trajectory_controller: a goal naming a joint the controller does not own, or missing one of its joints, is
  rejected with INVALID_JOINTS (-2); positions past the URDF's limits or times not increasing with INVALID_GOAL
  (-1); ``header.stamp`` 0 starts now, a later stamp waits, an earlier one drops the points already due, and a
  goal whose points are all due is rejected with OLD_HEADER_TIMESTAMP (-3); a new goal preempts the running one; a
  cancel holds where the joints are.  Execution interpolates from the state at the start through the points, in
  real time, publishing joint_states as it goes.
- HSR ``tmc_control_msgs/GripperApplyEffort`` (close; stalls on the cloth where the fingertips are near the bed
  top), Fetch ``control_msgs/GripperCommand`` (position = the fingers' gap, each finger half of it).
- ``move_base_msgs/MoveBase``: drives the base in a straight line at 0.3 m/s, 0.6 rad/s.
- joint_states, tf ``map -> odom -> base -> camera frame`` (forward kinematics of the URDF, mimic joints
  included), ``/robot_description``, ``/bedtask/bed_pose``, the HSR's wrist wrench, and a head RGB-D camera
  ray-cast onto a synthetic scene: the floor, a bed top with a blue sheet and a white blanket over its head part,
  which a completed pull spreads over the near half.
- the operator: ``std_msgs/Empty`` on ``/bedtask/operator_ready`` once a second.
- faults: ``/standin/fault`` (std_msgs/String) or the config; see ``Fault``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(REPO))

from bedtask_drivers.ros.rosenv import require_ros  # noqa: E402  (Debian's ROS and the generated messages on the path)

require_ros("the stand-in robot")

import actionlib  # noqa: E402
import control_msgs.msg as control  # noqa: E402
import geometry_msgs.msg as geometry  # noqa: E402
import move_base_msgs.msg as move_base  # noqa: E402
import rospy  # noqa: E402
import sensor_msgs.msg as sensor  # noqa: E402
import std_msgs.msg as std  # noqa: E402
import tf2_ros  # noqa: E402
import tmc_control_msgs.msg as tmc  # noqa: E402

from tests.ros.standin.model import CAMERA_FRAME, FINGERTIPS, Robot, planar  # noqa: E402

INVALID_GOAL, INVALID_JOINTS, OLD_HEADER_TIMESTAMP, PATH_TOLERANCE_VIOLATED = -1, -2, -3, -4

ROBOTS = {
    "hsr": {
        "arm": ("/hsrb/arm_trajectory_controller/follow_joint_trajectory",
                ["arm_lift_joint", "arm_flex_joint", "arm_roll_joint", "wrist_flex_joint", "wrist_roll_joint"]),
        "head": ("/hsrb/head_trajectory_controller/follow_joint_trajectory", ["head_pan_joint", "head_tilt_joint"]),
        "base": ("/hsrb/omni_base_controller/follow_joint_trajectory", ["odom_x", "odom_y", "odom_t"]),
        "hand": ("/hsrb/gripper_controller/follow_joint_trajectory", ["hand_motor_joint"]),
        "grasp": "/hsrb/gripper_controller/grasp",
        "move_base": "/move_base/move",
        "joint_states": "/hsrb/joint_states",
        "base_frame": "base_footprint",
        "rgb": "/hsrb/head_rgbd_sensor/rgb/image_rect_color",
        "depth": "/hsrb/head_rgbd_sensor/depth_registered/image_rect_raw",
        "info": "/hsrb/head_rgbd_sensor/rgb/camera_info",
        "depth_encoding": "16UC1",
        "wrench": "/hsrb/wrist_wrench/compensated",
        "fingers": ["hand_motor_joint"], "open": 1.2, "holding": 0.0, "closed": -0.3,
        "fx": 537.0,
    },
    "fetch": {
        "arm": ("/arm_with_torso_controller/follow_joint_trajectory",
                ["torso_lift_joint", "shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint",
                 "elbow_flex_joint", "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint"]),
        "head": ("/head_controller/follow_joint_trajectory", ["head_pan_joint", "head_tilt_joint"]),
        "gripper_command": "/gripper_controller/gripper_action",
        "move_base": "/move_base",
        "joint_states": "/joint_states",
        "base_frame": "base_link",
        "rgb": "/head_camera/rgb/image_raw",
        "depth": "/head_camera/depth_registered/image_raw",
        "info": "/head_camera/rgb/camera_info",
        "depth_encoding": "32FC1",
        "fingers": ["l_gripper_finger_joint", "r_gripper_finger_joint"], "open": 0.05, "holding": 0.004,
        "closed": 0.0,
        "fx": 554.0,
    },
}
SHEET_RGB = (40, 70, 170)      # the uncovered sheet: blue (inside bedtask.coverage.SHEET_HSV)
BLANKET_RGB = (232, 230, 224)  # the blanket: white
FLOOR_RGB = (120, 110, 100)


class Recorder:
    """Appends one JSON line per event to the record file (flushed at once: a killed node keeps its record)."""

    def __init__(self, path: str) -> None:
        self._fh = open(path, "a")  # noqa: SIM115
        self._lock = threading.Lock()

    def write(self, **event) -> None:
        with self._lock:
            self._fh.write(json.dumps(event) + "\n")
            self._fh.flush()


class Fault:
    """The injected fault: ``arm_abort`` (the next arm goal is accepted, moves 0.3 s, then aborts with
    PATH_TOLERANCE_VIOLATED, -4, as a tripped path tolerance or an e-stop does), ``arm_silent`` (the next arm goal
    is accepted and never moves nor finishes), ``base_reject`` (the HSR's next omni-base goal is rejected with
    INVALID_GOAL, -1, as a base controller refusing a trajectory does), ``camera_stop`` (no more images), ``tf_stop``
    (no more tf).
    Trigger ``now``: at once; ``grasp``: armed when the gripper first closes, the arm faults taking effect on the
    next arm goal (the pull), the camera and tf when the next head goal ends (the robot looks at the bed again)."""

    def __init__(self, kind: str = "none", trigger: str = "now") -> None:
        self.kind, self.trigger = kind, trigger
        self.armed = kind != "none" and trigger == "now"
        self.camera_on = True
        self.tf_on = True
        if self.armed:
            self._arm_sensors()

    def _arm_sensors(self) -> None:
        if self.kind == "camera_stop" and self.trigger == "now":
            self.camera_on = False
        if self.kind == "tf_stop" and self.trigger == "now":
            self.tf_on = False


class Controller:
    """A joint_trajectory_controller on ``joints`` behind FollowJointTrajectory ``ns``."""

    def __init__(self, node: StandIn, role: str, ns: str, joints: list[str]) -> None:
        self.node, self.role, self.ns, self.joints = node, role, ns, list(joints)
        self.active = None  # dict: gh, times (abs), points (n x k), abort_at, silent
        self.server = actionlib.ActionServer(ns, control.FollowJointTrajectoryAction, self.on_goal, self.on_cancel,
                                             auto_start=False)
        self.server.start()

    def _result(self, code: int, text: str = ""):
        return control.FollowJointTrajectoryResult(error_code=code, error_string=text)

    def on_goal(self, gh) -> None:
        node = self.node
        receipt = rospy.get_time()
        goal = gh.get_goal()
        traj = goal.trajectory
        stamp = traj.header.stamp.to_sec()
        names = list(traj.joint_names)
        with node.lock:
            q0 = [node.position(j) for j in names]
        rec = {"type": "goal", "role": self.role, "action": self.ns, "receipt": receipt, "stamp": stamp,
               "joints": names, "q0": q0,
               "points": [{"t": p.time_from_start.to_sec(), "p": list(p.positions), "v": list(p.velocities)}
                          for p in traj.points]}
        code, text = 0, ""
        unknown = [n for n in names if n not in self.joints]
        if unknown or set(names) != set(self.joints) or len(names) != len(set(names)):
            code, text = INVALID_JOINTS, f"joints {names} are not this controller's {self.joints}"
        elif not traj.points or any(len(p.positions) != len(names) for p in traj.points):
            code, text = INVALID_GOAL, "points without a position for each joint"
        else:
            ts = [p.time_from_start.to_sec() for p in traj.points]
            if any(b <= a for a, b in zip(ts, ts[1:], strict=False)) or ts[0] < 0:
                code, text = INVALID_GOAL, "time_from_start not increasing"
            for p in traj.points:
                for n, x in zip(names, p.positions, strict=True):
                    lim = node.robot.limits.get(n)
                    if lim is not None and lim.lower is not None and not lim.lower - 1e-6 <= x <= lim.upper + 1e-6:
                        code, text = INVALID_GOAL, f"{n} {x:.4f} outside [{lim.lower}, {lim.upper}]"
        start = stamp if stamp > 0 else receipt
        fault = node.fault
        if code == 0 and self.role == "base" and fault.armed and fault.kind == "base_reject":
            fault.armed = False
            code, text = INVALID_GOAL, "base_reject fault: the base controller refuses the trajectory"
            node.rec.write(type="fault", kind="base_reject", t=receipt)
        if code == 0:
            keep = [p for p in traj.points if start + p.time_from_start.to_sec() >= receipt]
            if not keep:
                code, text = OLD_HEADER_TIMESTAMP, f"every point is past: stamp {stamp:.3f}, now {receipt:.3f}"
        rec.update(accepted=code == 0, error_code=code, error_string=text)
        node.rec.write(**rec)
        if code != 0:
            gh.set_rejected(self._result(code, text), text)
            return
        order = [names.index(j) for j in self.joints]
        times = [start + p.time_from_start.to_sec() for p in keep]
        points = [[p.positions[i] for i in order] for p in keep]
        abort_at, silent = None, False
        fault = node.fault
        if self.role == "arm" and fault.armed and fault.kind in ("arm_abort", "arm_silent"):
            fault.armed = False
            if fault.kind == "arm_abort":
                abort_at = max(receipt, start) + 0.3
            else:
                silent = True
                node.rec.write(type="fault", kind="arm_silent", t=times[-1], goal_receipt=receipt)
        with node.lock:
            if self.active is not None:
                self.active["gh"].set_canceled(self._result(0, "preempted by a new goal"))
                node.rec.write(type="result", action=self.ns, t=receipt, state="preempted")
            t_start = max(receipt, start)
            gh.set_accepted()
            self.active = {"gh": gh, "t0": t_start, "q_start": None, "times": times, "points": np.array(points),
                           "abort_at": abort_at, "silent": silent, "receipt": receipt}
        if self.role == "hand":
            node.on_hand_goal(points)

    def on_cancel(self, gh) -> None:
        node = self.node
        t = rospy.get_time()
        node.rec.write(type="cancel", action=self.ns, t=t)
        with node.lock:
            if self.active is not None and self.active["gh"].get_goal_id().id == gh.get_goal_id().id:
                self.active = None
                node.rec.write(type="result", action=self.ns, t=t, state="canceled")
            gh.set_canceled(self._result(0, "canceled"))

    def step(self, now: float) -> None:
        """Advance the running goal to ``now`` (called with the node's lock held)."""
        a = self.active
        if a is None or a["silent"]:
            return
        node = self.node
        if now < a["t0"]:
            return
        if a["q_start"] is None:  # the state when the trajectory starts, inserted as its first point
            a["q_start"] = np.array([node.position(j) for j in self.joints])
            a["t_start"] = now
        ts = np.array([a["t_start"]] + [max(t, a["t_start"] + 1e-6) for t in a["times"]])
        ps = np.vstack([a["q_start"], a["points"]])
        if a["abort_at"] is not None and now >= a["abort_at"]:
            self.active = None
            a["gh"].set_aborted(self._result(PATH_TOLERANCE_VIOLATED, "path tolerance violated"),
                                "path tolerance violated")
            node.rec.write(type="fault", kind="arm_abort", t=now)
            node.rec.write(type="result", action=self.ns, t=now, state="aborted")
            return
        q = np.array([np.interp(now, ts, ps[:, k]) for k in range(len(self.joints))])
        for j, x in zip(self.joints, q, strict=True):
            node.set_position(j, float(x))
        if now >= ts[-1]:
            self.active = None
            a["gh"].set_succeeded(self._result(0))
            node.rec.write(type="result", action=self.ns, t=now, state="succeeded")


class StandIn:
    def __init__(self, cfg: dict) -> None:
        self.cfg = cfg
        self.name = cfg["robot"]
        self.spec = ROBOTS[self.name]
        self.robot = Robot(self.name)
        self.rec = Recorder(cfg["record"])
        self.lock = threading.RLock()
        bed = cfg.get("bed", {})
        self.bed_w, self.bed_l, self.bed_h = bed.get("width", 0.67), bed.get("length", 0.91), bed.get("height", 0.45)
        self.T_map_bed = planar(*cfg.get("bed_pose", [0.0, 0.0, 0.0]))
        self.T_map_odom = planar(*cfg.get("map_odom", [0.0, 0.0, 0.0]))
        sx, sy, syaw = cfg.get("start", [0.0, -1.3, math.pi / 2])
        T = np.linalg.inv(self.T_map_odom) @ planar(sx, sy, syaw)
        self.base = [float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0])]  # odom_x, odom_y, odom_t
        self.q = {}
        for n, lim in self.robot.limits.items():
            if n in self.robot.mimics:
                continue
            self.q[n] = 0.0 if lim.lower is None else min(max(0.0, lim.lower), lim.upper)
        for f in self.spec["fingers"]:
            self.q[f] = self.spec["open"]
        for j, x in (cfg.get("joints") or {}).items():  # where the robot was left (the last rollout's end)
            if j not in self.q:
                raise SystemExit(f"standin: config joints: {j!r} is not a joint of the {self.name}")
            self.q[j] = float(x)
        f = cfg.get("fault", {}) or {}
        self.fault = Fault(f.get("kind", "none"), f.get("trigger", "now"))
        self.holding = False
        self.grip_target = None  # (target position per finger, t_end, gh, kind)
        self.hold_xy = None
        self.closes = 0
        self.covered = {-1: 0.3, 1: 0.3}  # per side (bed y sign): the blanket covers x <= this * length/2
        self.drive = None  # (gh, t0, t1, from, to)
        self.camera_frame = CAMERA_FRAME[self.name]
        self.tips = FINGERTIPS[self.name]
        self.min_clear = {True: math.inf, False: math.inf}

    # -- state (lock held) ------------------------------------------------------------------
    def position(self, j: str) -> float:
        if j in ("odom_x", "odom_y", "odom_t"):
            return self.base[("odom_x", "odom_y", "odom_t").index(j)]
        return self.q.get(j, 0.0)

    def set_position(self, j: str, x: float) -> None:
        if j in ("odom_x", "odom_y", "odom_t"):
            self.base[("odom_x", "odom_y", "odom_t").index(j)] = x
        else:
            self.q[j] = x
        if j in self.spec["fingers"] and self.holding and x > self.spec["holding"] + 0.02:
            self.holding = False  # the hand opens: the cloth is let go
            self._spread()

    def T_map_base(self) -> np.ndarray:
        return self.T_map_odom @ planar(*self.base)

    def closed(self) -> bool:
        s = self.spec
        return sum(self.q[f] for f in s["fingers"]) < len(s["fingers"]) * (s["open"] + s["closed"]) / 2

    def tips_in_bed(self) -> np.ndarray:
        T = np.linalg.inv(self.T_map_bed) @ self.T_map_base()
        return np.array([(T @ F)[:3, 3] for F in self.robot.frames(self.q, self.tips)])

    def _near_cloth(self) -> bool:
        tips = self.tips_in_bed()
        return bool(np.all(np.abs(tips[:, 0]) <= self.bed_l / 2 + 0.05)
                    and np.all(np.abs(tips[:, 1]) <= self.bed_w / 2 + 0.05) and np.all(tips[:, 2] < self.bed_h + 0.05))

    def _spread(self) -> None:
        """A pull that ends with the hand opening spreads the blanket over the near half it started in."""
        if self.hold_xy is not None:
            side = 1 if self.hold_xy[1] > 0 else -1
            self.covered[side] = 1.2
            self.rec.write(type="spread", side=side, t=rospy.get_time())
            self.hold_xy = None

    # -- grippers --------------------------------------------------------------------------
    def on_grasp(self, gh) -> None:  # HSR GripperApplyEffort
        goal = gh.get_goal()
        t = rospy.get_time()
        self.rec.write(type="goal", role="grasp", action=self.spec["grasp"], receipt=t, stamp=0.0, effort=goal.effort)
        gh.set_accepted()
        self._close(gh, "effort", t, closing=goal.effort < 0)

    def on_gripper_command(self, gh) -> None:  # Fetch GripperCommand
        goal = gh.get_goal()
        t = rospy.get_time()
        pos = goal.command.position
        self.rec.write(type="goal", role="gripper_command", action=self.spec["gripper_command"], receipt=t, stamp=0.0,
                       position=pos, max_effort=goal.command.max_effort, opening=pos > 0.01)
        gh.set_accepted()
        if pos > 0.01:
            with self.lock:
                self.grip_target = (min(pos / 2, self.spec["open"]), t + 0.5, gh, "command", self._fingers())
                self.grip_t0 = t
        else:
            self._close(gh, "command", t, closing=True)

    def _fingers(self):
        return [self.q[f] for f in self.spec["fingers"]]

    def _close(self, gh, kind: str, t: float, closing: bool) -> None:
        with self.lock:
            if not closing:
                self.grip_target = (self.spec["open"], t + 0.5, gh, kind, self._fingers())
                self.grip_t0 = t
                return
            self.closes += 1
            if self.fault.kind != "none" and self.fault.trigger == "grasp" and not self.fault.armed:
                self.fault.armed = True
            near = self._near_cloth()
            target = self.spec["holding"] if near else self.spec["closed"]
            self.grip_target = (target, t + 0.6, gh, kind, self._fingers())
            self.grip_t0 = t
            self._grip_holds = near
            if near:
                tips = self.tips_in_bed()
                self.hold_xy = tips.mean(axis=0)[:2]

    def on_hand_goal(self, points) -> None:
        pass  # the hand's trajectory moves hand_motor_joint; opening lets the cloth go (set_position)

    def _step_gripper(self, now: float) -> None:
        g = self.grip_target
        if g is None:
            return
        target, t1, gh, kind, start = g
        frac = min(1.0, (now - self.grip_t0) / max(t1 - self.grip_t0, 1e-6))
        for f, s in zip(self.spec["fingers"], start, strict=True):
            self.set_position(f, s + (target - s) * frac)  # an opening lets the cloth go
        if frac >= 1.0:
            self.grip_target = None
            holds = target == self.spec["holding"] and getattr(self, "_grip_holds", False)
            if holds:
                self.holding = True
                self._grip_holds = False
            if kind == "effort":
                gh.set_succeeded(tmc.GripperApplyEffortResult(effort=0.6 if holds else 0.0, stalled=holds))
            else:
                gap = sum(self._fingers())
                gh.set_succeeded(control.GripperCommandResult(position=gap, effort=40.0 if holds else 0.0,
                                                              stalled=holds, reached_goal=not holds))
            self.rec.write(type="result", action=kind, t=now, state="succeeded", holding=holds)

    def on_grip_cancel(self, gh) -> None:
        self.rec.write(type="cancel", action="gripper", t=rospy.get_time())
        with self.lock:
            if self.grip_target is not None and self.grip_target[2].get_goal_id().id == gh.get_goal_id().id:
                self.grip_target = None
            gh.set_canceled()

    # -- move_base ---------------------------------------------------------------------------
    def on_move_base(self, gh) -> None:
        goal = gh.get_goal()
        t = rospy.get_time()
        p, o = goal.target_pose.pose.position, goal.target_pose.pose.orientation
        yaw = math.atan2(2 * (o.w * o.z + o.x * o.y), 1 - 2 * (o.y * o.y + o.z * o.z))
        self.rec.write(type="goal", role="move_base", action=self.spec["move_base"], receipt=t,
                       stamp=goal.target_pose.header.stamp.to_sec(), target=[p.x, p.y, yaw],
                       frame=goal.target_pose.header.frame_id)
        T = np.linalg.inv(self.T_map_odom) @ planar(p.x, p.y, yaw)
        to = [float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0])]
        with self.lock:
            frm = list(self.base)
            to[2] = frm[2] + math.atan2(math.sin(to[2] - frm[2]), math.cos(to[2] - frm[2]))
            dur = max(math.hypot(to[0] - frm[0], to[1] - frm[1]) / 0.3, abs(to[2] - frm[2]) / 0.6, 0.2)
            if self.drive is not None:
                self.drive[0].set_canceled()
            gh.set_accepted()
            self.drive = (gh, t, t + dur, frm, to)

    def on_move_base_cancel(self, gh) -> None:
        self.rec.write(type="cancel", action=self.spec["move_base"], t=rospy.get_time())
        with self.lock:
            if self.drive is not None and self.drive[0].get_goal_id().id == gh.get_goal_id().id:
                self.drive = None
            gh.set_canceled()

    def _step_drive(self, now: float) -> None:
        if self.drive is None:
            return
        gh, t0, t1, frm, to = self.drive
        f = min(1.0, (now - t0) / (t1 - t0))
        self.base = [a + (b - a) * f for a, b in zip(frm, to, strict=True)]
        if f >= 1.0:
            self.drive = None
            gh.set_succeeded(move_base.MoveBaseResult())
            self.rec.write(type="result", action=self.spec["move_base"], t=now, state="succeeded")

    # -- the camera -------------------------------------------------------------------------------
    def render(self, T_map_cam: np.ndarray, w: int, h: int, fx: float):
        """RGB (uint8) and depth (m, 0 = no return) of the scene seen from ``T_map_cam`` (optical frame)."""
        u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        rays = np.stack([(u - w / 2) / fx, (v - h / 2) / fx, np.ones_like(u)], axis=-1)  # camera frame, z = 1
        T = np.linalg.inv(self.T_map_bed) @ T_map_cam
        d = rays @ T[:3, :3].T
        o = T[:3, 3]
        rgb = np.empty((h, w, 3), np.uint8)
        rgb[:] = FLOOR_RGB
        depth = np.zeros((h, w), np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            s_floor = -o[2] / d[..., 2]
            s_top = (self.bed_h - o[2]) / d[..., 2]
        floor = s_floor > 0
        depth[floor] = s_floor[floor]
        top = s_top > 0
        x, y = o[0] + s_top * d[..., 0], o[1] + s_top * d[..., 1]
        on_bed = top & (np.abs(x) <= self.bed_l / 2) & (np.abs(y) <= self.bed_w / 2)
        depth[on_bed] = s_top[on_bed]
        rgb[on_bed] = SHEET_RGB
        cover = on_bed & (((y < 0) & (x <= self.covered[-1] * self.bed_l / 2))
                          | ((y >= 0) & (x <= self.covered[1] * self.bed_l / 2)))
        rgb[cover] = BLANKET_RGB
        depth[~np.isfinite(depth) | (depth > 8.0)] = 0.0
        return rgb, depth

    # -- the node -------------------------------------------------------------------------------
    def serve(self) -> None:
        rospy.init_node("standin_" + self.name, disable_signals=False)
        s = self.spec
        rospy.set_param("/robot_description", self.robot.xml)
        bp = self.cfg.get("bed_pose", [0.0, 0.0, 0.0])
        rospy.set_param("/bedtask/bed_pose", [float(x) for x in bp])
        self.controllers = [Controller(self, "arm", *s["arm"]), Controller(self, "head", *s["head"])]
        if "base" in s:
            self.controllers.append(Controller(self, "base", *s["base"]))
        if "hand" in s:
            self.controllers.append(Controller(self, "hand", *s["hand"]))
            self.grip_server = actionlib.ActionServer(s["grasp"], tmc.GripperApplyEffortAction, self.on_grasp,
                                                      self.on_grip_cancel, auto_start=False)
        else:
            self.grip_server = actionlib.ActionServer(s["gripper_command"], control.GripperCommandAction,
                                                      self.on_gripper_command, self.on_grip_cancel, auto_start=False)
        self.grip_server.start()
        self.mb_server = actionlib.ActionServer(s["move_base"], move_base.MoveBaseAction, self.on_move_base,
                                                self.on_move_base_cancel, auto_start=False)
        self.mb_server.start()
        self.js_pub = rospy.Publisher(s["joint_states"], sensor.JointState, queue_size=10)
        self.rgb_pub = rospy.Publisher(s["rgb"], sensor.Image, queue_size=2)
        self.depth_pub = rospy.Publisher(s["depth"], sensor.Image, queue_size=2)
        self.info_pub = rospy.Publisher(s["info"], sensor.CameraInfo, queue_size=2)
        self.wrench_pub = rospy.Publisher(s["wrench"], geometry.WrenchStamped, queue_size=5) if "wrench" in s else None
        self.ready_pub = rospy.Publisher("/bedtask/operator_ready", std.Empty, queue_size=1)
        self.tf = tf2_ros.TransformBroadcaster()
        rospy.Subscriber("/standin/fault", std.String, self.on_fault)
        threading.Thread(target=self.camera_loop, daemon=True).start()
        threading.Thread(target=self.operator_loop, daemon=True).start()
        print("standin serving", flush=True)
        self.sim_loop()

    def on_fault(self, msg) -> None:
        kind = msg.data
        self.rec.write(type="inject", kind=kind, t=rospy.get_time())
        with self.lock:
            self.fault = Fault(kind, "now")
            if kind in ("camera_stop", "tf_stop"):
                self.rec.write(type="fault", kind=kind, t=rospy.get_time())

    def operator_loop(self) -> None:
        while not rospy.is_shutdown():
            self.ready_pub.publish(std.Empty())
            time.sleep(1.0)

    def _tf(self, parent: str, child: str, T: np.ndarray, stamp) -> geometry.TransformStamped:
        m = geometry.TransformStamped()
        m.header.stamp, m.header.frame_id, m.child_frame_id = stamp, parent, child
        m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = (float(x) for x in T[:3, 3])
        R = T[:3, :3]
        qw = math.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
        qx = math.copysign(math.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
        qy = math.copysign(math.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
        qz = math.copysign(math.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
        m.transform.rotation.x, m.transform.rotation.y, m.transform.rotation.z, m.transform.rotation.w = qx, qy, qz, qw
        return m

    def sim_loop(self) -> None:
        rate = float(self.cfg.get("rate", 50.0))
        period = 1.0 / rate
        s = self.spec
        names = sorted(self.q)
        taut_after = float(self.cfg.get("taut_after", 0.0))
        while not rospy.is_shutdown():
            t_loop = time.monotonic()
            now = rospy.get_time()
            stamp = rospy.Time.from_sec(now)
            with self.lock:
                for c in self.controllers:
                    c.step(now)
                    if c.role == "head" and c.active is None and getattr(c, "_was_active", False):
                        self._head_done(now)
                    c._was_active = c.active is not None
                self._step_gripper(now)
                self._step_drive(now)
                q = dict(self.q)
                T_map_base = self.T_map_base()
                base = list(self.base)
                closed = self.closed()
                tips = self.tips_in_bed()
                holding, hold_xy = self.holding, self.hold_xy
                tf_on = self.fault.tf_on
            js = sensor.JointState()
            js.header.stamp = stamp
            js.name = names
            js.position = [q[n] for n in names]
            js.velocity = [0.0] * len(names)
            js.effort = [0.0] * len(names)
            self.js_pub.publish(js)
            if tf_on:
                T_base_cam = self.robot.frames(q, [self.camera_frame])[0]
                self.tf.sendTransform([self._tf("map", "odom", self.T_map_odom, stamp),
                                       self._tf("odom", s["base_frame"], planar(*base), stamp),
                                       self._tf(s["base_frame"], self.camera_frame, T_base_cam, stamp)])
            self.cam_state = (stamp, T_map_base @ self.robot.frames(q, [self.camera_frame])[0])
            # the fingertips against the bed top, over the bed
            over = (np.abs(tips[:, 0]) <= self.bed_l / 2) & (np.abs(tips[:, 1]) <= self.bed_w / 2)
            if np.any(over):
                clear = float(np.min(tips[over, 2]) - self.bed_h)
                if clear < self.min_clear[closed] - 1e-3 and clear < 0.01:
                    self.min_clear[closed] = clear
                    self.rec.write(type="fingertip", t=now, clearance=clear, closed=closed,
                                   joints={k: q[k] for k in q}, base=base)
            if self.wrench_pub is not None:
                w = geometry.WrenchStamped()
                w.header.stamp = stamp
                if holding and taut_after > 0 and hold_xy is not None:
                    pulled = float(np.linalg.norm(tips.mean(axis=0)[:2] - hold_xy))
                    if pulled > taut_after:
                        w.wrench.force.y = 10.0
                self.wrench_pub.publish(w)
            time.sleep(max(0.0, period - (time.monotonic() - t_loop)))

    def _head_done(self, now: float) -> None:
        f = self.fault
        if f.armed and f.trigger == "grasp" and f.kind in ("camera_stop", "tf_stop") and f.camera_on and f.tf_on:
            if f.kind == "camera_stop":
                f.camera_on = False
            else:
                f.tf_on = False
            f.armed = False
            self.rec.write(type="fault", kind=f.kind, t=now)

    def camera_loop(self) -> None:
        s = self.spec
        w, h, fx = 640, 480, s["fx"]
        seen, data = None, None  # the scene last rendered (the camera's pose, the blanket) and its image bytes
        while not rospy.is_shutdown():
            t0 = time.monotonic()
            state = getattr(self, "cam_state", None)
            if state is not None and self.fault.camera_on:
                stamp, T_map_cam = state
                with self.lock:
                    scene = (T_map_cam.tobytes(), tuple(sorted(self.covered.items())))
                if scene != seen:  # rendered again only when the camera or the blanket has moved
                    rgb, depth = self.render(T_map_cam, w, h, fx)
                    if s["depth_encoding"] == "16UC1":
                        depth_bytes = np.round(depth * 1000).astype(np.uint16).tobytes()
                    else:
                        depth_bytes = depth.astype(np.float32).tobytes()
                    seen, data = scene, (rgb.tobytes(), depth_bytes)
                img = sensor.Image(height=h, width=w, encoding="rgb8", is_bigendian=0, step=w * 3, data=data[0])
                img.header.stamp, img.header.frame_id = stamp, self.camera_frame
                if s["depth_encoding"] == "16UC1":
                    dimg = sensor.Image(height=h, width=w, encoding="16UC1", is_bigendian=0, step=w * 2,
                                        data=data[1])
                else:
                    dimg = sensor.Image(height=h, width=w, encoding="32FC1", is_bigendian=0, step=w * 4,
                                        data=data[1])
                dimg.header = img.header
                info = sensor.CameraInfo(height=h, width=w, distortion_model="plumb_bob", D=[0.0] * 5,
                                         K=[fx, 0, w / 2, 0, fx, h / 2, 0, 0, 1], R=[1, 0, 0, 0, 1, 0, 0, 0, 1],
                                         P=[fx, 0, w / 2, 0, 0, fx, h / 2, 0, 0, 0, 1, 0])
                info.header = img.header
                self.rgb_pub.publish(img)
                self.depth_pub.publish(dimg)
                self.info_pub.publish(info)
            time.sleep(max(0.0, 0.1 - (time.monotonic() - t0)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True)
    args = ap.parse_args(rospy.myargv()[1:])
    StandIn(json.loads(Path(args.config).read_text())).serve()


if __name__ == "__main__":
    main()
