"""The simulated bed behind a robot's ROS 1 interfaces: one node that is the HSR (or the Fetch) to a driver.

:class:`SimBridge` serves, from the MuJoCo world of :mod:`bedtask_drivers.sim`, what
the real robot serves: its joint-trajectory controllers (arm, head, the HSR's
omni base and hand), its gripper action, ``move_base``, the head RGB-D camera
with ``camera_info``, ``joint_states`` and tf — under the real names
(:mod:`bedtask_drivers.ros.robots`).  Joint goals move the simulated gripper by
*forward* kinematics of the robot's URDF (:mod:`bedtask_drivers.ros.bridge.fk`); the
driver's inverse kinematics is not used here, so a test through the bridge is
not circular.  Closing the hand pinches the cloth under the fingers as the
direct simulated robots do; the same seed tosses the same blanket.

It is at least as strict as the real controllers where a simulator could hide a mistake
(:mod:`bedtask_drivers.ros.bridge.strict` says which check is the real controller's and which the bridge's own): a
trajectory goal on joints that are not the controller's is refused with ``INVALID_JOINTS``; one whose times
do not increase, whose points lie past the URDF's position limits, or whose declared or implied speeds exceed
the URDF's velocity limits, with ``INVALID_GOAL``; one whose start has passed when it arrives (by more than one
physics step) with ``OLD_HEADER_TIMESTAMP``, where a joint_trajectory_controller would skip the points already
due and jump (a stamp of 0 is "start now").  A ``GripperCommand``'s ``max_effort`` is the squeeze in newtons,
and the pinched cloth slips once the pull exceeds what it holds.

Contact with the bed is a fault: while anything moves, the bridge checks its own coarse model of the robot
(spheres at link frames, the base as a cylinder) against the mattress, allowing the blanket's thickness
(:class:`~bedtask_drivers.ros.bridge.strict.BedContact`); not during a ``move_base`` from one side's stand to the other,
which the bridge runs straight through the bed where a real planner goes around it.  On contact it stops the
robot where it is, aborts every running trajectory and ``move_base`` goal with ``PATH_TOLERANCE_VIOLATED`` and
the error string ``contact: <link> with the bed ...``, logs it, publishes it (latched) on
``/bedtask_sim/contact``, and refuses arm, base and ``move_base`` goals with the same code until the next reset
(head and gripper goals still run, so that a driver can open the hand).

It also serves what a simulator can and a real robot cannot: a top-down
camera (``/bedtask_sim/top_camera``), a reset service that tosses the blanket
from a seed (``/bedtask_sim/reset``), the operator's short pulls for ``bedtask collect --driver``
(``/bedtask_sim/operator_pull``, a ``bedtask_msgs/ResetWorld`` service whose request fields are unused: one
short random pull of the nearest free corner, drawn as simulated collection's supervisor draws it,
:func:`bedtask.learning.collect.short_pull_goal`, from the reset's seed; a test's "operator" calls it, then
publishes ``/bedtask/operator_ready``), the red mark's true pixel (``/bedtask_sim/mark``, latched
``std_msgs/String`` JSON with each head frame while someone listens: the seed, the operator pulls since the
reset, and the nearest free corner's pixel and visibility in that frame), and faults injected on demand
(``/bedtask_sim/fault`` or ``--fault``: ``arm_silent``, ``arm_abort``, ``camera_stop``,
``tf_stale``, ``none``) for testing a driver's failure paths.  A fault named ``KIND@grasp`` waits for the hand's
next closing: the arm's faults then take effect on the next arm goal (the pull), the camera and tf stop when the
next head goal ends (the robot looks at the bed again, the first moment a driver needs them).
Each fault is published (latched) on ``/bedtask_sim/fault_active`` the moment it takes effect, and logged.  A lost
master is not the bridge's to inject: a test kills its roscore (the bridge logs ``the hand closed`` at each
grasp for it to time the kill).

Time: the bridge publishes ``/clock`` and sets ``/use_sim_time``.  While
nothing moves its clock follows the wall clock; while the robot moves it runs
as fast as the physics computes, but no faster than ``hold_speed`` times real
time while the hand holds cloth, so that a driver polling at its tick rate
can stop a pull on the wrist's force as a real robot's does.

``BEDTASK_SIM_TRACE=FILE`` appends the held gripper's position and the pinch force, one line per physics
step, for looking into a pull.
"""

from __future__ import annotations

import math
import os
import threading
import time
import types
from dataclasses import dataclass, field

import numpy as np

from bedtask.errors import GraspMissed
from bedtask.types import Pose, Side

from ..robots import INTERFACES
from ..rosenv import require_ros
from ..transport import matrix_quat, planar
from .strict import PATH_TOLERANCE_VIOLATED, BedContact, check_trajectory

#: the simulated robot's clock steps this much per loop iteration while something moves (s): the physics step
STEP = 0.02
FAULTS = ("none", "arm_silent", "arm_abort", "camera_stop", "tf_stale")
#: a fault's trigger (``KIND@TRIGGER``): ``grasp``, the hand's next closing
TRIGGERS = ("grasp",)
TOP_NS = "/bedtask_sim/top_camera"
RESET_SERVICE = "/bedtask_sim/reset"
OPERATOR_PULL_SERVICE = "/bedtask_sim/operator_pull"
MARK_TOPIC = "/bedtask_sim/mark"
#: the operator's short pulls are drawn from this stream of the reset's seed (simulated collection's supervisor's)
OPERATOR_STREAM = 1000003
FAULT_TOPIC = "/bedtask_sim/fault"
FAULT_ACTIVE_TOPIC = "/bedtask_sim/fault_active"
CONTACT_TOPIC = "/bedtask_sim/contact"
WRENCH_TOPIC = "/bedtask_sim/wrist_wrench"
#: a short move's speed (m/s): the Fetch driving in to grasp and out again
BASE_SPEED = 0.3
_TRACE = os.environ.get("BEDTASK_SIM_TRACE")
#: a trajectory goal may start at most this far in the past when it is accepted (s): one physics step, by which
#: this node's clock can be ahead of the /clock a driver last heard.  A later start is rejected: a
#: joint_trajectory_controller would drop the points already past and jump to the first one still ahead
LATE_START_TOLERANCE = STEP
#: the injected arm_abort lets an arm goal run this long (s) before it aborts
ARM_ABORT_AFTER = 0.3
#: the fingers' pads on cloth: a squeeze of F newtons holds a pull of at most 2 * PINCH_FRICTION * F
PINCH_FRICTION = 0.5


@dataclass
class Trajectory:
    """An accepted joint-trajectory goal being executed."""

    server: object
    joints: list[str]
    times: np.ndarray
    points: np.ndarray
    start: float
    begin: np.ndarray
    kind: str = "joints"
    silent: bool = False
    began: bool = False
    #: the injected arm_abort: the clock at which the goal aborts, mid-motion, as a tripped path tolerance does
    abort_at: float | None = None

    @property
    def end(self) -> float:
        return self.start + float(self.times[-1])

    def at(self, t: float) -> np.ndarray:
        """Joint positions at clock ``t``: linear between the points, from the positions at acceptance."""
        tau = t - self.start
        ts = np.concatenate([[0.0], self.times])
        ps = np.vstack([self.begin, self.points])
        if tau <= 0:
            return self.begin.copy()
        if tau >= ts[-1]:
            return ps[-1].copy()
        k = int(np.searchsorted(ts, tau, side="right") - 1)
        s = (tau - ts[k]) / max(ts[k + 1] - ts[k], 1e-9)
        return ps[k] + (ps[k + 1] - ps[k]) * s


@dataclass
class BaseMove:
    """A move_base goal being executed: from one planar pose to another in ``duration``."""

    server: object
    begin: np.ndarray
    goal: np.ndarray
    start: float
    duration: float
    silent: bool = False
    #: a move from one side's stand to the other's: a real move_base plans it around the bed, the bridge
    #: interpolates it straight through (as the direct simulated robots "move to a side"), so it is not checked
    #: for contact
    around_the_bed: bool = False

    @property
    def end(self) -> float:
        return self.start + self.duration

    def at(self, t: float) -> np.ndarray:
        s = float(np.clip((t - self.start) / max(self.duration, 1e-9), 0, 1))
        d = self.goal - self.begin
        d[2] = math.atan2(math.sin(d[2]), math.cos(d[2]))
        return self.begin + d * s


@dataclass
class Hand:
    """What the simulated hand holds."""

    held: list[int] = field(default_factory=list)
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    closed: bool = False
    held_time: float = 0.0
    slip_at: float | None = None
    settling: object = None
    #: the most pull (N) the squeeze of the gripper's command holds; None: the fingers' full grip
    hold_limit: float | None = None


class SimBridge:
    """Serve the simulated ``robot`` (``hsr`` or ``fetch``) on the current ROS master.

    ``bed_pose``: the bed frame's ``(x, y, yaw)`` in the map frame; ``odom_offset``: the odom frame's pose in
    the map frame (a real robot's odometry drifts from the map; the driver must use tf, not assume them equal);
    ``hold_speed``: the most the clock may run faster than real time while the hand holds cloth.
    """

    def __init__(self, robot: str = "hsr", blanket: str = "white", bed_pose=(1.5, 0.8, 0.3),
                 odom_offset=(0.12, -0.07, 0.05), hold_speed: float = 1.0, camera_rate: float = 5.0,
                 fault: str = "none", node_name: str = "bedtask_sim") -> None:
        require_ros("bedtask ros-sim")
        import actionlib
        import rosgraph
        import rospy
        import tf2_ros

        from bedtask_drivers.sim.robots import FETCH, HSR, SimRobot

        from ..bodies import ROBOT_KINEMATICS
        from .fk import RobotModel

        if robot not in INTERFACES:
            raise ValueError(f"unknown robot {robot!r} (hsr, fetch)")
        fault, pending = parse_fault(fault)
        self.robot = robot
        self.iface = INTERFACES[robot]
        self.facts = ROBOT_KINEMATICS[robot]
        self.sim = SimRobot(HSR if robot == "hsr" else FETCH, blanket=blanket)
        self.world = self.sim.world
        self.bed = self.sim.bed
        self.T_map_bed = planar(*bed_pose)
        self.T_map_odom = planar(*odom_offset)
        self.hold_speed = float(hold_speed)
        self.camera_period = 1.0 / camera_rate
        self.fault, self.fault_pending = fault, pending
        self.contact: str | None = None
        self.urdf = self.facts.urdf_xml()
        self.model = RobotModel(self.urdf, planar_base=False)
        self.limits = self.model.limits
        # a finger through the blanket's own layer is not the bed: its thickness, twice the cloth's radius
        self.bed_contact = BedContact(robot, self.bed.length, self.bed.width, self.bed.height,
                                      tolerance=2 * self.world.physics.cloth_radius)
        self.rospy, self.actionlib, self.tf2_ros = rospy, actionlib, tf2_ros
        self._lock = threading.Lock()
        self._requests: list = []
        self._pull_requests: list = []
        self.operator_pulls = 0
        self._operator_rng = np.random.default_rng([0, OPERATOR_STREAM])

        # this node is the clock: it runs on the wall clock itself, and tells every other node to use /clock
        master = rosgraph.Master("/" + node_name)
        master.setParam("/use_sim_time", False)
        rospy.init_node(node_name, anonymous=False, disable_signals=True)
        self.clock = time.time()
        self._msgs()
        self._publishers()
        master.setParam("/use_sim_time", True)
        rospy.set_param("/robot_description", self.urdf)
        rospy.set_param("/bedtask/bed_pose", [float(v) for v in bed_pose])
        rospy.set_param("/bedtask/top_camera", TOP_NS)
        rospy.set_param("/bedtask/reset_service", RESET_SERVICE)
        rospy.set_param("/bedtask/wrist_wrench", self.wrench_topic)

        # robot state: the base in odom (x, y, yaw) and every joint
        self.base = np.zeros(3)
        self.q: dict[str, float] = {j: 0.0 for j in self.model.movable_joints}
        self.q.update(dict(self.facts.observe_posture))
        for j in self.iface.finger_joints:
            self.q[j] = self.iface.finger_open
        self.hand = Hand()
        self.motions: list = []
        self.seed, self.motion_count, self.other_moves = 0, 0, 0
        self._place_at(Side.BOTTOM)
        self._servers()
        self._last_camera = -1e9
        self._last_top = -1e9
        self._last_state = -1e9
        self._publish_state(force=True)
        self._running = True

    # -- ROS endpoints ------------------------------------------------------------------
    def _msgs(self) -> None:
        import bedtask_msgs.srv as bedtask_srv
        import control_msgs.msg as control
        import geometry_msgs.msg as geometry
        import move_base_msgs.msg as move_base
        import rosgraph_msgs.msg as rosgraph_msgs
        import sensor_msgs.msg as sensor
        import std_msgs.msg as std
        import tf2_msgs.msg as tf2_msgs
        import tmc_control_msgs.msg as tmc

        self.m = types.SimpleNamespace(
            FollowJointTrajectoryAction=control.FollowJointTrajectoryAction,
            FollowJointTrajectoryResult=control.FollowJointTrajectoryResult,
            GripperCommandAction=control.GripperCommandAction, GripperCommandResult=control.GripperCommandResult,
            TransformStamped=geometry.TransformStamped, WrenchStamped=geometry.WrenchStamped,
            MoveBaseAction=move_base.MoveBaseAction, MoveBaseResult=move_base.MoveBaseResult,
            Clock=rosgraph_msgs.Clock, CameraInfo=sensor.CameraInfo, Image=sensor.Image, JointState=sensor.JointState,
            String=std.String, TFMessage=tf2_msgs.TFMessage,
            GripperApplyEffortAction=tmc.GripperApplyEffortAction,
            GripperApplyEffortResult=tmc.GripperApplyEffortResult,
            ResetWorld=bedtask_srv.ResetWorld, ResetWorldResponse=bedtask_srv.ResetWorldResponse)

    def _publishers(self) -> None:
        rospy, m, i = self.rospy, self.m, self.iface
        self.pub_clock = rospy.Publisher("/clock", m.Clock, queue_size=10)
        self.pub_joints = rospy.Publisher(i.joint_states, m.JointState, queue_size=10)
        self.pub_tf = rospy.Publisher("/tf", m.TFMessage, queue_size=100)
        self.pub_tf_static = rospy.Publisher("/tf_static", m.TFMessage, queue_size=10, latch=True)
        self.pub_rgb = rospy.Publisher(i.camera_rgb, m.Image, queue_size=2)
        self.pub_depth = rospy.Publisher(i.camera_depth, m.Image, queue_size=2)
        self.pub_info = rospy.Publisher(i.camera_info, m.CameraInfo, queue_size=2, latch=True)
        self.pub_top_rgb = rospy.Publisher(f"{TOP_NS}/rgb/image_raw", m.Image, queue_size=2)
        self.pub_top_depth = rospy.Publisher(f"{TOP_NS}/depth/image_raw", m.Image, queue_size=2)
        self.pub_top_info = rospy.Publisher(f"{TOP_NS}/rgb/camera_info", m.CameraInfo, queue_size=2, latch=True)
        # the HSR's wrist force-torque sensor; a Fetch has none, and the simulator offers one as a lab's add-on
        self.wrench_topic = i.wrist_wrench or WRENCH_TOPIC
        self.pub_wrench = rospy.Publisher(self.wrench_topic, m.WrenchStamped, queue_size=10)
        self.pub_contact = rospy.Publisher(CONTACT_TOPIC, m.String, queue_size=10, latch=True)
        self.pub_fault_active = rospy.Publisher(FAULT_ACTIVE_TOPIC, m.String, queue_size=10, latch=True)
        rospy.Subscriber(FAULT_TOPIC, m.String, self._on_fault, queue_size=10)
        rospy.Service(RESET_SERVICE, m.ResetWorld, self._on_reset)
        self.pub_mark = rospy.Publisher(MARK_TOPIC, m.String, queue_size=2, latch=True)
        rospy.Service(OPERATOR_PULL_SERVICE, m.ResetWorld, self._on_operator_pull)

    def _servers(self) -> None:
        sa, m, i = self.actionlib.SimpleActionServer, self.m, self.iface
        self.servers = {
            "arm": sa(i.arm_action, m.FollowJointTrajectoryAction, auto_start=False),
            "head": sa(i.head_action, m.FollowJointTrajectoryAction, auto_start=False),
            "move_base": sa(i.move_base_action, m.MoveBaseAction, auto_start=False),
        }
        if i.base_trajectory_action:
            self.servers["base"] = sa(i.base_trajectory_action, m.FollowJointTrajectoryAction, auto_start=False)
        if i.gripper_kind == "apply_effort":
            self.servers["grasp"] = sa(i.gripper_action, m.GripperApplyEffortAction, auto_start=False)
            self.servers["hand"] = sa(i.gripper_trajectory_action, m.FollowJointTrajectoryAction, auto_start=False)
        else:
            self.servers["gripper"] = sa(i.gripper_action, m.GripperCommandAction, auto_start=False)
        for s in self.servers.values():
            s.start()

    def _on_fault(self, msg) -> None:
        try:
            fault, pending = parse_fault(msg.data)
        except ValueError as exc:
            self.rospy.logwarn(f"bedtask_sim: {exc}")
            return
        with self._lock:
            self.fault, self.fault_pending = fault, pending
        if fault not in ("none", "arm_abort", "arm_silent"):
            self._fault_active(fault)

    def _fault_active(self, kind: str, detail: str = "") -> None:
        """An injected fault takes effect now: log it and publish it (latched)."""
        self.rospy.logwarn(f"bedtask_sim: fault {kind} takes effect{detail}")
        self.pub_fault_active.publish(self.m.String(data=kind))

    def _on_reset(self, req):
        """The reset service (runs in a ROS thread): hand the request to the loop and wait for it."""
        done = threading.Event()
        box: dict = {}
        with self._lock:
            self._requests.append((req, box, done))
        done.wait(120.0)
        resp = self.m.ResetWorldResponse()
        resp.success = bool(box.get("ok", False))
        resp.message = box.get("message", "the simulator did not reset in time")
        return resp

    def _on_operator_pull(self, _req):
        """The operator-pull service (a ROS thread): hand it to the loop and wait."""
        done = threading.Event()
        box: dict = {}
        with self._lock:
            self._pull_requests.append((box, done))
        done.wait(120.0)
        resp = self.m.ResetWorldResponse()
        resp.success = bool(box.get("ok", False))
        resp.message = box.get("message", "the simulator did not pull in time")
        return resp

    def _serve_pulls(self) -> None:
        """The operator's short pulls asked for: each the simulated supervisor's (the true nearest free corner, a
        random part of the way to past the foot corner of the robot's side), run to the end, the cloth settled."""
        from bedtask.errors import DriverError
        from bedtask.learning.collect import CollectConfig, short_pull_goal

        with self._lock:
            requests, self._pull_requests = self._pull_requests, []
        for box, done in requests:
            try:
                if self.motions or self.hand.held or self.hand.settling is not None:
                    raise RuntimeError("the robot is moving or holding the cloth: pull when it stands still")
                self._sim_camera()
                corner, target = self.sim.ideal_pull()
                goal = short_pull_goal(corner, target, self._operator_rng, CollectConfig(), self.sim.workspace())
                pull_rng = np.random.default_rng(self._operator_rng.integers(2**63))
                self.operator_pulls += 1
                try:
                    for _ in self.world.grasp_pull_steps(corner, goal, pull_rng):
                        pass
                    outcome = "pulled"
                except DriverError as exc:  # a miss or a slip: the cloth lies where it fell
                    outcome = f"{exc.reason}: {exc}"
                self.motion_count += 1  # the scene changed: the sensor noise is drawn afresh
                self._last_camera = self._last_top = -1e9
                box["ok"], box["message"] = True, (f"operator pull {self.operator_pulls} from "
                                                   f"{np.round(corner, 3).tolist()} to {np.round(goal, 3).tolist()}: "
                                                   f"{outcome}")
                self.rospy.loginfo(f"bedtask_sim: {box['message']}")
            except Exception as exc:  # noqa: BLE001 - reported to the caller
                box["ok"], box["message"] = False, f"{type(exc).__name__}: {exc}"
            done.set()

    def _sim_camera(self) -> Pose:
        """The head camera's pose, given to the simulated robot too, so that its truth (the nearest free corner,
        its pixel) is the camera's the driver sees through."""
        pose = self.camera_pose()
        self.sim._camera_pose = pose
        return pose

    def _publish_mark(self, ideal_depth: np.ndarray, stamp) -> None:
        """The red-marked corner's truth in the head frame just published (the nearest free corner to the camera:
        the one the labeller is to find)."""
        import json

        if self.pub_mark.get_num_connections() == 0 or self.sim.side is None:
            return
        truth = self.sim.corner_truth(ideal_depth)
        k = truth["nearest"]
        self.pub_mark.publish(self.m.String(data=json.dumps({
            "stamp": stamp.to_sec(), "seed": self.seed, "operator_pulls": self.operator_pulls,
            "uv": truth["uv"][k], "visible": truth["visible"][k], "xyz": truth["xyz"][k]})))

    # -- geometry ----------------------------------------------------------------------------
    def _side_base(self, side: Side) -> np.ndarray:
        """The base pose in odom at ``side`` (where a driver's move to that side sends it)."""
        f, s = self.facts, side.sign
        stand = planar(s * f.observe_lateral, s * (self.bed.width / 2 + f.observe_standoff),
                       -s * math.pi / 2 + f.observe_yaw)
        T = np.linalg.inv(self.T_map_odom) @ self.T_map_bed @ stand
        return np.array([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])

    def _at_stand(self, pose: np.ndarray) -> bool:
        """Whether the base pose (odom) is within 10 cm of either side's stand."""
        return any(float(np.linalg.norm(pose[:2] - self._side_base(s)[:2])) < 0.1 for s in (Side.BOTTOM, Side.TOP))

    def _place_at(self, side: Side) -> None:
        self.base = self._side_base(side)

    def T_map_base(self) -> np.ndarray:
        return self.T_map_odom @ planar(*self.base)

    def _bed_from_base(self, T_base_x: np.ndarray) -> np.ndarray:
        return np.linalg.inv(self.T_map_bed) @ self.T_map_base() @ T_base_x

    def tool_in_bed(self) -> np.ndarray:
        T = self.model.frame_pose(self.q, self.facts.tool_frame)
        offset = np.append(np.asarray(self.facts.tool_offset, float), 1.0)
        return (self._bed_from_base(np.eye(4)) @ (T @ offset))[:3]

    def camera_pose(self) -> Pose:
        T = self._bed_from_base(self.model.frame_pose(self.q, self.facts.image_frame))
        return Pose(T[:3, 3].copy(), T[:3, :3].copy())

    # -- the loop ------------------------------------------------------------------------
    def spin(self) -> None:
        """Run until ``stop()`` or ROS shuts down."""
        wall = time.monotonic()
        while self._running and not self.rospy.is_shutdown():
            self._serve_requests()
            self._serve_pulls()
            self._accept_goals()
            moving = self._active()
            if moving:
                self.clock += STEP
                self._advance()
                if self.hand.held:
                    # closed loop on the hand: at most hold_speed x real time
                    lag = STEP / self.hold_speed - (time.monotonic() - wall)
                    if lag > 0:
                        time.sleep(lag)
            else:
                time.sleep(0.005)
                now = time.monotonic()
                self.clock += now - wall
                self._settle_step()
            wall = time.monotonic()
            self.pub_clock.publish(self.m.Clock(clock=self.rospy.Time.from_sec(self.clock)))
            self._publish_state(force=False)
            if not moving:
                self._publish_cameras()
        if self.bed_contact.deepest:
            print(f"[ros-sim] closest to the bed since the last reset (m into it; tolerance "
                  f"{self.bed_contact.tolerance:g}): {self.bed_contact.closest()}", flush=True)

    def stop(self) -> None:
        self._running = False

    def _active(self) -> bool:
        # the physics runs while anything moves, while the hand holds cloth and while released cloth settles
        return (any(mo.start <= self.clock + STEP and self.clock < mo.end for mo in self.motions)
                or bool(self.hand.held) or self.hand.settling is not None)

    def _accept_goals(self) -> None:
        for key, server in self.servers.items():
            if server.is_preempt_requested() and server.is_active():
                self._preempt(key, server)
            if server.is_new_goal_available():
                if server.is_active():
                    self._preempt(key, server)
                goal = server.accept_new_goal()
                self._start(key, server, goal)

    def _preempt(self, key: str, server) -> None:
        self.motions = [mo for mo in self.motions if mo.server is not server]
        if server.is_active():
            server.set_preempted()

    def _own_joints(self, key: str) -> tuple[str, ...]:
        i = self.iface
        return {"arm": i.arm_joints, "head": i.head_joints, "base": i.base_joints, "hand": i.finger_joints}[key]

    def _refuse(self, server, code: int, text: str) -> None:
        self.rospy.logwarn(f"bedtask_sim: refused a goal ({code}): {text}")
        server.set_aborted(self.m.FollowJointTrajectoryResult(error_code=code, error_string=text), text)

    def _start(self, key: str, server, goal) -> None:
        fault = self.fault
        if self.contact is not None and key in ("arm", "base", "move_base"):
            text = f"contact: {self.contact} (the robot stays stopped until the next reset)"
            if key == "move_base":
                server.set_aborted(self.m.MoveBaseResult(), text)
            else:
                self._refuse(server, PATH_TOLERANCE_VIOLATED, text)
            return
        if key in ("arm", "head", "base", "hand"):
            traj = goal.trajectory
            names = list(traj.joint_names)
            own = self._own_joints(key)
            stamp = traj.header.stamp.to_sec()
            # stamp 0 is "start now", as joint_trajectory_controller defines it
            start = stamp if stamp > 0 else self.clock
            times = np.array([p.time_from_start.to_sec() for p in traj.points])
            begin = np.array([self._joint(n) for n in names])
            refused = check_trajectory(names, own, times, [list(p.positions) for p in traj.points],
                                       [list(p.velocities) for p in traj.points], dict(zip(names, begin, strict=True)),
                                       start, self.clock, self.limits, LATE_START_TOLERANCE)
            if refused is not None:
                self._refuse(server, *refused)
                return
            if not traj.points:  # empty: "stop here", as joint_trajectory_controller takes it
                server.set_succeeded(self.m.FollowJointTrajectoryResult(error_code=0))
                return
            if key == "arm" and fault == "arm_silent":
                self._fault_active("arm_silent", ": the arm goal is accepted and never moves nor ends")
            points = np.array([list(p.positions) for p in traj.points], float)
            self.rospy.logdebug(f"bedtask_sim: {key} goal: start {start - self.clock:+.3f} s from now, "
                                f"{len(points)} points over {times[-1]:.2f} s, first point "
                                f"{np.max(np.abs(points[0] - begin)):.3f} from the current positions")
            self.motions.append(Trajectory(server, names, times, points, start, begin,
                                           kind=key, silent=(key == "arm" and fault == "arm_silent"),
                                           abort_at=start + ARM_ABORT_AFTER if key == "arm" and fault == "arm_abort"
                                           else None))
        elif key == "move_base":
            p, o = goal.target_pose.pose.position, goal.target_pose.pose.orientation
            T_map_goal = np.eye(4)
            from ..transport import quat_matrix

            T_map_goal[:3, :3] = quat_matrix((o.x, o.y, o.z, o.w))
            T_map_goal[:3, 3] = (p.x, p.y, p.z)
            T = np.linalg.inv(self.T_map_odom) @ T_map_goal
            target = np.array([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])
            spec = self.sim.spec
            far = float(np.linalg.norm(target[:2] - self.base[:2])) > 0.3
            # a move from one side's stand to a side's stand is the direct robots' move to a side: its time and
            # its imperfection are drawn from their stream, in their order; any other move (the Fetch driving
            # in to grasp and out again) from a stream of its own, at the base's speed
            side_move = self._at_stand(self.base) and self._at_stand(target)
            if side_move:
                rng = self.sim._rng
                duration = spec.move_time.sample(rng) if far else 0.5
            else:
                self.other_moves += 1
                rng = np.random.default_rng([max(self.seed, 0), 11, self.other_moves])
                duration = max(0.5, float(np.linalg.norm(target[:2] - self.base[:2])) / BASE_SPEED)
            noise = rng.normal(0.0, 1.0, 3)
            target = target + [noise[0] * spec.base_noise_pos, noise[1] * spec.base_noise_pos,
                               noise[2] * spec.base_noise_yaw]
            self.motions.append(BaseMove(server, self.base.copy(), target, self.clock, duration,
                                         around_the_bed=side_move and far))
        elif key in ("grasp", "gripper"):
            closing = key == "grasp" or goal.command.position < 0.5 * self.iface.finger_open
            # GripperCommand's max_effort is the squeeze in newtons (0: the gripper's full effort, as the Fetch's
            # controller takes it); the HSR's GripperApplyEffort keeps the simulated fingers' own hold
            squeeze = abs(float(goal.command.max_effort)) if key == "gripper" else 0.0
            self._gripper(server, key, closing, 2 * PINCH_FRICTION * squeeze if squeeze > 0 else None)

    def _joint(self, name: str) -> float:
        if name in self.iface.base_joints:
            return float(self.base[list(self.iface.base_joints).index(name)])
        return float(self.q.get(name, 0.0))

    def _advance(self) -> None:
        """One step of every active motion, the physics if the hand holds cloth, and finished goals."""
        for mo in list(self.motions):
            if getattr(mo, "abort_at", None) is not None and self.clock >= mo.abort_at:
                self.motions.remove(mo)
                self._fault_active("arm_abort", ": the arm goal aborts mid-motion")
                self._refuse(mo.server, PATH_TOLERANCE_VIOLATED, "path tolerance violated (the injected arm_abort)")
                continue
            if mo.start > self.clock or getattr(mo, "silent", False):  # a silent controller moves nothing
                continue
            if isinstance(mo, BaseMove):
                self.base = mo.at(self.clock)
            else:
                if mo.kind == "hand" and not mo.began:
                    self._hand_trajectory_begins(mo)
                values = mo.at(self.clock)
                for n, v in zip(mo.joints, values, strict=True):
                    if n in self.iface.base_joints:
                        self.base[list(self.iface.base_joints).index(n)] = v
                    else:
                        self.q[n] = float(v)
        if self.contact is None and self.motions and not any(getattr(mo, "around_the_bed", False)
                                                             for mo in self.motions):
            found = self.bed_contact.contacts(self.model, self.q, self._bed_from_base(np.eye(4)))
            if found:
                self._on_contact(found[0])
        self._hand_step()
        for mo in list(self.motions):
            if self.clock >= mo.end and not mo.silent:
                self.motions.remove(mo)
                self.motion_count += 1
                if not any(getattr(m, "kind", "") == "base" or isinstance(m, BaseMove) for m in self.motions):
                    self.base[2] = math.atan2(math.sin(self.base[2]), math.cos(self.base[2]))  # odom_t in [-pi, pi]
                self._publish_state(force=True)  # the state at the end goes out before the result
                if getattr(mo, "kind", "") == "head" and self.fault_pending.endswith("@look"):
                    self.fault, self.fault_pending = self.fault_pending.partition("@")[0], "none"
                    self._fault_active(self.fault, ": the head's goal after the grasp ends")
                if mo.server.is_active():
                    if isinstance(mo, BaseMove):
                        mo.server.set_succeeded(self.m.MoveBaseResult())
                    else:
                        mo.server.set_succeeded(self.m.FollowJointTrajectoryResult(error_code=0))

    def _on_contact(self, what: str) -> None:
        """The robot touches the bed: stop it where it is, abort every running motion, latch and report it."""
        self.contact = what
        text = f"contact: {what}"
        self.rospy.logerr(f"bedtask_sim: {text}")
        self.pub_contact.publish(self.m.String(data=text))
        stopped = {id(mo.server) for mo in self.motions}
        self.motions.clear()
        self._publish_state(force=True)
        for key, server in self.servers.items():
            if id(server) in stopped and server.is_active():
                if key == "move_base":
                    server.set_aborted(self.m.MoveBaseResult(), text)
                else:
                    server.set_aborted(self.m.FollowJointTrajectoryResult(error_code=PATH_TOLERANCE_VIOLATED,
                                                                          error_string=text), text)

    # -- the hand and the cloth ------------------------------------------------------------
    def _hand_trajectory_begins(self, mo: Trajectory) -> None:
        """The HSR's hand moved by its trajectory controller: opening lets go of the cloth the moment it starts,
        closing pinches as the grasp action does."""
        mo.began = True
        finger = self.iface.finger_joints[0]
        if finger not in mo.joints:
            return
        final = float(mo.points[-1][mo.joints.index(finger)])
        if final > self.iface.finger_holding + 0.1:
            self._let_go()
        elif not self.hand.closed:
            self._close_hand()

    def _gripper(self, server, key: str, closing: bool, hold_limit: float | None = None) -> None:
        """A gripper action's goal: close (pinching what lies between the fingers, holding a pull of at most
        ``hold_limit`` N) or open, then its result."""
        h = self.hand
        fingers = list(self.iface.finger_joints)
        if closing:
            self._close_hand()
            h.hold_limit = hold_limit
        else:
            self._let_go()
            for j in fingers:
                self.q[j] = self.iface.finger_open
        stalled = bool(h.held)
        if key == "grasp":
            res = self.m.GripperApplyEffortResult(effort=0.0, stalled=stalled)
        else:
            pos = sum(self.q[j] for j in fingers)
            res = self.m.GripperCommandResult(position=pos, effort=0.0, stalled=stalled,
                                              reached_goal=not stalled)
        self._publish_state(force=True)
        server.set_succeeded(res)

    def _close_hand(self) -> None:
        """Close the fingers at the tool point: the cloth under them is pinched (or the grasp misses)."""
        h, w = self.hand, self.world
        # the dice of one grasp, drawn as the simulated robots draw them (grasp time, then the pull's seed)
        self.sim.spec.grasp_time.sample(self.sim._rng)
        pull_rng = np.random.default_rng(self.sim._rng.integers(2**63))
        u_miss, u_slip, u_slip_at = pull_rng.random(3)
        tool = self.tool_in_bed()
        try:
            verts, _ = w._close_fingers(tool, u_miss)
        except GraspMissed:
            verts = []
        g = w.grasp
        self.rospy.loginfo(f"bedtask_sim: the hand closed ({'on cloth' if verts else 'on nothing'})")
        if self.fault_pending in ("arm_abort", "arm_silent"):
            self.fault, self.fault_pending = self.fault_pending, "none"
        elif self.fault_pending != "none":
            self.fault_pending += "@look"  # when the next head goal ends
        h.closed, h.held, h.held_time = True, verts, 0.0
        h.slip_at = u_slip_at if (g.enabled and u_slip < g.slip_prob) else None
        if verts:
            h.offset = w.data.mocap_pos[w.gripper_mocap] - tool
        for j in self.iface.finger_joints:
            self.q[j] = self.iface.finger_holding if verts else self.iface.finger_closed

    def _let_go(self) -> None:
        h, w = self.hand, self.world
        was_held = bool(h.held)
        w._release_all()
        h.held, h.closed, h.slip_at = [], False, None
        if was_held:
            w.data.mocap_pos[w.gripper_mocap] = w.data.mocap_pos[w.gripper_mocap] + [0, 0, 0.15]
            h.settling = w._settle_steps()

    def _hand_step(self) -> None:
        """Carry the pinched cloth with the hand for one physics step; it slips past the fingers' hold."""
        h, w = self.hand, self.world
        if not h.held:
            self._settle_step()
            return
        w.data.mocap_pos[w.gripper_mocap] = self.tool_in_bed() + h.offset
        w._step()
        if _TRACE:
            with open(_TRACE, "a") as f:
                f.write(f"{self.clock:.3f} {' '.join(f'{v:.4f}' for v in w.data.mocap_pos[w.gripper_mocap])} "
                        f"{w._pinch_force():.2f}\n")
        h.held_time += STEP
        force = w._pinch_force()
        msg = self.m.WrenchStamped()
        msg.header.stamp = self.rospy.Time.from_sec(self.clock)
        msg.header.frame_id = self.facts.tool_frame
        msg.wrench.force.z = force
        self.pub_wrench.publish(msg)
        g = w.grasp
        arm = next((mo for mo in self.motions if getattr(mo, "kind", "") == "arm"), None)
        slip_at = None if h.slip_at is None or arm is None else h.slip_at * float(arm.times[-1])
        hold = g.max_hold_force if h.hold_limit is None else min(g.max_hold_force, h.hold_limit)
        if g.enabled and (force > hold or (slip_at is not None and h.held_time >= slip_at)):
            why = f"{force:.1f} N > {hold:g} N" if force > hold else "the slip die"
            self.rospy.loginfo(f"bedtask_sim: the cloth slipped out of the hand after {h.held_time:.2f} s ({why})")
            self._let_go()
            h.closed = True
            for j in self.iface.finger_joints:
                self.q[j] = self.iface.finger_closed
            self._publish_state(force=True)

    def _settle_step(self) -> None:
        h, w = self.hand, self.world
        if h.settling is None:
            return
        try:
            next(h.settling)
        except StopIteration:
            h.settling = None
            w.data.mocap_pos[w.gripper_mocap] = w.park
            from bedtask_drivers.sim.mujoco_gl import mujoco

            mujoco.mj_kinematics(w.model, w.data)

    # -- resets ----------------------------------------------------------------------------------
    def _serve_requests(self) -> None:
        with self._lock:
            requests, self._requests = self._requests, []
        for req, box, done in requests:
            try:
                side = Side.parse(req.side or "bottom")
                for key, server in self.servers.items():
                    if server.is_active():
                        self._preempt(key, server)
                self.motions.clear()
                if self.bed_contact.deepest:
                    self.rospy.loginfo(f"bedtask_sim: closest to the bed since the last reset (m into it; "
                                       f"tolerance {self.bed_contact.tolerance:g}): {self.bed_contact.closest()}")
                self.bed_contact.deepest.clear()
                self.contact = None
                self._let_go()
                self.hand = Hand()
                self.world.abort_grasp(settle=False)
                self.sim.reset(seed=None if req.seed < 0 else int(req.seed), side=side)
                self.seed, self.motion_count, self.other_moves = int(req.seed), 0, 0
                self.operator_pulls = 0
                self._operator_rng = np.random.default_rng([max(self.seed, 0), OPERATOR_STREAM])
                self._place_at(side)
                self.q.update(dict(self.facts.observe_posture))
                for j in self.iface.finger_joints:
                    self.q[j] = self.iface.finger_open
                box["ok"], box["message"] = True, f"tossed (seed {req.seed}, {self.sim.toss_count} toss(es))"
                self._last_camera = self._last_top = -1e9
                self._publish_state(force=True)
            except Exception as exc:  # noqa: BLE001 - reported to the caller
                box["ok"], box["message"] = False, f"{type(exc).__name__}: {exc}"
            done.set()

    # -- publishing ---------------------------------------------------------------------------
    def _stamp(self):
        return self.rospy.Time.from_sec(self.clock)

    def _publish_state(self, force: bool) -> None:
        # every physics step while the hand holds cloth (a driver watches it), else at 20 Hz
        period = STEP if self.hand.held else 0.05
        if not force and self.clock - self._last_state < period - 1e-9:
            return
        self._last_state = self.clock
        m, stamp = self.m, self._stamp()
        js = m.JointState()
        js.header.stamp = stamp
        js.name = list(self.q)
        js.position = [float(self.q[n]) for n in js.name]
        self.pub_joints.publish(js)
        if self.fault == "tf_stale":
            return
        tfs = [self._tf(self.iface.map_frame, "odom", self.T_map_odom, stamp),
               self._tf("odom", self.iface.base_frame, planar(*self.base), stamp)]
        for parent, child, T in self.model.transforms(self.q):
            tfs.append(self._tf(parent, child, T, stamp))
        self.pub_tf.publish(m.TFMessage(transforms=tfs))

    def _tf(self, parent: str, child: str, T: np.ndarray, stamp):
        t = self.m.TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id = parent
        t.child_frame_id = child
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (float(v) for v in T[:3, 3])
        r = t.transform.rotation
        r.x, r.y, r.z, r.w = matrix_quat(T[:3, :3])
        return t

    def _publish_cameras(self) -> None:
        if self.fault == "camera_stop":
            return
        if self.clock - self._last_camera >= self.camera_period:
            self._last_camera = self.clock
            self._publish_head()
        if self.clock - self._last_top >= 2 * self.camera_period:
            self._last_top = self.clock
            self._publish_top()

    def _publish_head(self) -> None:
        sim, stamp = self.sim, self._stamp()
        self.world.set_head_camera(self._sim_camera(), sim.sensor.fovy_deg)
        rgb, ideal = self.world.render("head")
        self._publish_mark(ideal, stamp)
        rng = self._noise_rng(7919)
        depth = sim.sensor.apply(ideal, rng)
        rgb = sim.sensor.apply_rgb(rgb, rng)
        frame = self.facts.image_frame
        self.pub_info.publish(self._info(sim.intrinsics, frame, stamp))
        self.pub_rgb.publish(_image(rgb, frame, stamp))
        # the HSR's Xtion gives millimetres (16UC1); the Fetch's driver publishes metres (32FC1)
        self.pub_depth.publish(_image(depth, frame, stamp, mm=self.robot == "hsr"))

    def _publish_top(self) -> None:
        stamp = self._stamp()
        rgb, depth = self.world.render("top")
        intr, pose = self.world.top_camera()
        rgb = self.sim.sensor.apply_rgb(rgb, self._noise_rng(7))
        T_bed_cam = np.eye(4)
        T_bed_cam[:3, :3], T_bed_cam[:3, 3] = pose.rotation, pose.position
        frame = "bedtask_top_camera_optical_frame"
        self.pub_tf_static.publish(self.m.TFMessage(transforms=[
            self._tf(self.iface.map_frame, frame, self.T_map_bed @ T_bed_cam, stamp)]))
        self.pub_top_info.publish(self._info(intr, frame, stamp))
        self.pub_top_rgb.publish(_image(rgb, frame, stamp))
        self.pub_top_depth.publish(_image(depth.astype(np.float32), frame, stamp, mm=False))

    def _noise_rng(self, stream: int) -> np.random.Generator:
        """The sensor noise of every frame until the robot next moves: drawn from the reset's seed and the number
        of motions since, so that the same seed and the same commands give the same images (whichever frame of
        the stream a driver happens to read)."""
        return np.random.default_rng([max(self.seed, 0), stream, self.motion_count])

    def _info(self, intr, frame: str, stamp):
        info = self.m.CameraInfo()
        info.header.stamp = stamp
        info.header.frame_id = frame
        info.width, info.height = int(intr.width), int(intr.height)
        info.distortion_model = "plumb_bob"
        info.D = [0.0] * 5
        info.K = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
        info.R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        info.P = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        return info


def parse_fault(spec: str) -> tuple[str, str]:
    """``KIND`` or ``KIND@TRIGGER`` -> ``(fault now, fault pending until the trigger)``; a ValueError names the
    choices."""
    kind, _, trigger = str(spec).partition("@")
    if kind not in FAULTS or (trigger and trigger not in TRIGGERS):
        raise ValueError(f"unknown fault {spec!r} ({', '.join(FAULTS)}, each optionally @{'/@'.join(TRIGGERS)})")
    return ("none", kind) if trigger else (kind, "none")


def _image(array: np.ndarray, frame: str, stamp, mm: bool = False):
    """A ``sensor_msgs/Image`` of an RGB uint8 image, or of depth in metres as 16UC1 mm or 32FC1 m."""
    from sensor_msgs.msg import Image

    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame
    msg.height, msg.width = array.shape[:2]
    msg.is_bigendian = 0
    if array.ndim == 3:
        msg.encoding, data = "rgb8", np.ascontiguousarray(array, np.uint8)
    elif mm:
        msg.encoding = "16UC1"
        data = np.clip(np.round(array * 1000.0), 0, 65535).astype("<u2")
    else:
        msg.encoding, data = "32FC1", np.ascontiguousarray(array, "<f4")
    msg.step = int(data.strides[0])
    msg.data = data.tobytes()
    return msg
