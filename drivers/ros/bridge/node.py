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
Each fault is published (latched) on ``/bedtask_sim/fault_active`` the moment it takes effect (``KIND``, or
``KIND goal=ID`` for an arm fault: the goal that carries it), and logged.  A lost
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
import threading
import time
import types

import numpy as np

from bedtask.types import Pose, Side

from ..robots import INTERFACES
from ..rosenv import require_ros
from ..transport import planar
from .controllers import STEP, Controllers
from .hand import Hand, SimHand
from .publishing import Publishing
from .strict import BedContact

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


class SimBridge(Controllers, SimHand, Publishing):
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
        import rospy
        import tf2_ros

        from ...sim.robots import FETCH, HSR, SimRobot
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

        self._advertise(node_name, bed_pose)
        self._init_robot_state()
        self._servers()
        self._last_camera = -1e9
        self._last_top = -1e9
        self._last_state = -1e9
        self._publish_state(force=True)
        self._running = True

    def _advertise(self, node_name: str, bed_pose) -> None:
        """Start the node as the clock (it runs on the wall clock itself, and tells every other node to use
        /clock), its publishers, and the parameters a driver reads (the description, the bed's pose, the top
        camera, the reset service, the wrist's wrench)."""
        import rosgraph

        rospy = self.rospy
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

    def _init_robot_state(self) -> None:
        """The robot at the bottom side in its observe posture, the hand open and empty, nothing moving."""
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

    def _fault_active(self, kind: str, detail: str = "", goal_id: str = "") -> None:
        """An injected fault takes effect now: log it and publish it (latched), as ``KIND``, or ``KIND goal=ID``
        for a fault that a goal carries (the goal ``ID`` took it: a recorder may see that goal after the fault)."""
        self.rospy.logwarn(f"bedtask_sim: fault {kind} takes effect{detail}")
        self.pub_fault_active.publish(self.m.String(data=f"{kind} goal={goal_id}" if goal_id else kind))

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


def parse_fault(spec: str) -> tuple[str, str]:
    """``KIND`` or ``KIND@TRIGGER`` -> ``(fault now, fault pending until the trigger)``; a ValueError names the
    choices."""
    kind, _, trigger = str(spec).partition("@")
    if kind not in FAULTS or (trigger and trigger not in TRIGGERS):
        raise ValueError(f"unknown fault {spec!r} ({', '.join(FAULTS)}, each optionally @{'/@'.join(TRIGGERS)})")
    return ("none", kind) if trigger else (kind, "none")
