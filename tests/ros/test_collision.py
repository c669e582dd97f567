# ruff: noqa: N806  (T_a_b: the pose of frame b in frame a, as in drivers/ros)
"""Issue 33, build items 2 and 3: every motion of the ``hsr`` and ``fetch`` drivers checked against the bed and the
robot itself before it is sent (:mod:`bedtask_drivers.ros.collision`), and the HSR's whole-body motion run
whole or not at
all.  The collision tests plan with the real driver code, without ROS (:func:`offline`); the whole-body test runs
the HSR driver through a real roscore against the stand-in robot (:mod:`tests.ros.standin`)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

pytest.importorskip("pinocchio")

from bedtask.errors import UnsafeMotion  # noqa: E402
from bedtask.types import BedGeometry, Side  # noqa: E402
from bedtask_drivers.ros.bodies import ROBOT_KINEMATICS  # noqa: E402
from bedtask_drivers.ros.collision import CollisionChecker  # noqa: E402
from bedtask_drivers.ros.driver import HSR, Fetch, Motion  # noqa: E402
from bedtask_drivers.ros.motion import check_path, limits_from_urdf, parameterise  # noqa: E402
from bedtask_drivers.ros.planning import VIAS, FreeSpacePlanner  # noqa: E402


def offline(cls):
    """A driver of class ``cls`` with its planning, timing and collision check, but no ROS connection (the bed at
    the map's origin): for :meth:`_plan_grasp`, :meth:`_check_plan` and :meth:`_check_motion` with explicit frames."""
    d = cls.__new__(cls)
    d.bed, d.robot, d.iface, d.motion = BedGeometry(), cls.robot, cls.interface, Motion()
    d.facts = ROBOT_KINEMATICS[d.robot]
    xml = d.facts.urdf_xml()
    d.kin = d.facts.kinematics(xml)
    d.limits = limits_from_urdf(xml)
    d._known_joints = set(d.kin.joint_limits) - set(d.facts.base_joints)
    d.collision = CollisionChecker(d.kin, xml, d.robot, d.bed, home=[d.facts.observe_posture])
    d.planner = FreeSpacePlanner(d.collision, d.kin.joint_limits, VIAS[d.robot])
    d.T_map_bed = np.eye(4)
    d.base = object() if d.facts.planar_base else None
    d.standoff = d.facts.observe_standoff
    return d


def hsr_at_side(d):
    """The HSR's joints at the bottom side's observation stand, its base in the grasp stand's frame."""
    stand = d._grasp_stand(Side.BOTTOM)
    T = np.linalg.inv(stand) @ d._side_pose_map(Side.BOTTOM)
    q = dict(d.facts.observe_posture)
    q.update(odom_x=T[0, 3], odom_y=T[1, 3], odom_t=math.atan2(T[1, 0], T[0, 0]))
    return stand, q


def test_the_shipped_primitives_are_used_and_home_contacts_disabled():
    for cls in (HSR, Fetch):
        d = offline(cls)
        c = d.collision
        assert "shipped primitives" in c.source and "no collision geometry" in c.source, c.source
        assert c.geom.ngeoms > 10
        whys = {w for _, _, w in c.disabled}
        assert "same or adjacent link" in whys, c.disabled
        # nothing touches anything at the tucked posture: the check passes there
        joints = list(d.iface.arm_joints)
        posture = [d.facts.observe_posture[j] for j in joints]
        d._check_motion(joints, [posture, posture], d._side_pose_map(Side.BOTTOM), "still",
                        fixed=dict(d.facts.observe_posture))


def test_the_urdf_collision_geometry_is_used_where_it_loads():
    f = ROBOT_KINEMATICS["hsr"]
    xml = f.urdf_xml().replace('<link name="arm_flex_link" />', '<link name="arm_flex_link"><collision><geometry>'
                                '<box size="0.1 0.1 0.3"/></geometry></collision></link>')
    c = CollisionChecker(f.kinematics(xml), xml, "hsr", BedGeometry())
    assert c.source == "the URDF's collision geometry" and c.geom.ngeoms == 1 + 2  # its box and the two beds


def test_a_fetch_tuck_from_the_all_zero_arm_is_refused():
    """The stand-in's finding: from the all-zero arm at a side, the tuck swings the open fingers below the bed top
    (8.5 cm there).  The check refuses that motion, naming the link, the bed and the phase."""
    d = offline(Fetch)
    joints = list(d.iface.arm_joints)
    zero = [0.0] * len(joints)
    path = d._timed_path(joints, [zero, [d.facts.observe_posture[j] for j in joints]], [1.0])
    with pytest.raises(UnsafeMotion, match=r"fetch tuck: .* would hit the bed (at|between) point") as err:
        d._check_motion(joints, path.positions, d._side_pose_map(Side.BOTTOM), "tuck",
                        fixed={"l_gripper_finger_joint": 0.05, "r_gripper_finger_joint": 0.05})
    assert err.value.reason == "unsafe_motion"


def test_the_hsr_paper_grasps_pass_and_take_little_time():
    """Grasps over the reachable near half, pulled to the foot corner: every planned approach and pull passes (no
    false positive on the blanket layer at the pick point and the target)."""
    import time

    d = offline(HSR)
    stand, q0 = hsr_at_side(d)
    target = d.bed.side_corners(Side.BOTTOM)[1] + [0.03, -0.03, 0.01]
    ws, spent, n = d.workspace(Side.BOTTOM), [], 0
    for x in np.linspace(-0.4, 0.4, 4):
        for y in (-0.3, -0.15):
            p = ws.check([x, y, d.bed.height + 0.005], "grasp point")
            plan = d._plan_grasp(p, target, stand, q0)
            t0 = time.perf_counter()
            d._check_plan(plan)
            spent.append(time.perf_counter() - t0)
            n += 1
    assert n == 8 and max(spent) < 1.0, spent


@pytest.mark.parametrize("where", ["into the top", "into the side"])
def test_a_grasp_into_the_bed_is_refused_before_anything_moves(where):
    """A grasp whose hand would go below the blanket layer (6 cm into the top), or into the bed's side below the
    top: ``start_grasp_pull`` refuses it with ``unsafe_motion`` and sends nothing."""
    d = offline(HSR)
    stand, q0 = hsr_at_side(d)
    sent = []
    d._side = Side.BOTTOM
    d._q_in = lambda root, fresh=True: dict(q0)
    d._send = lambda *a: sent.append(a)
    d.workspace = lambda side=None: type("W", (), {"check": staticmethod(lambda p, what: np.asarray(p, float))})()
    h = d.bed.height
    p = [0.0, -0.2, h - 0.06] if where == "into the top" else [0.0, -d.bed.width / 2 + 0.01, h - 0.1]
    target = d.bed.side_corners(Side.BOTTOM)[1] + [0.03, -0.03, 0.01]
    # (into the top: the open fingers may clear the layer where the approach ends, the closed ones not)
    with pytest.raises(UnsafeMotion, match=r"hsr planned (approach|pull): .*bed") as err:
        d.start_grasp_pull(np.array(p), target)
    assert err.value.reason == "unsafe_motion" and "\n" not in str(err.value)
    assert sent == []


def test_an_obviously_self_colliding_posture_is_caught():
    """The HSR's arm folded down to its own base (arm_flex at its lower limit, the lift down): the fingers hit the
    base (the upper arm against the base is a pair the robot's SRDF disables: it never touches with the real
    meshes)."""
    d = offline(HSR)
    joints = ["arm_lift_joint", "arm_flex_joint"]
    far = planar_far_from_bed()
    with pytest.raises(UnsafeMotion, match=r"hsr self: base_link would touch hand_._(spring_proximal|distal)_link"):
        d._check_motion(joints, [[0.3, 0.0], [0.0, -2.6]], far, "self", fixed={"wrist_flex_joint": -1.57})


def test_the_robots_srdf_pairs_are_not_checked():
    """The MoveIt SRDF's disable_collisions pairs (the robot's real allowed-collision list) are off."""
    for cls, pair in ((HSR, {"arm_flex_link", "base_link"}), (Fetch, {"head_tilt_link", "torso_lift_link"})):
        srdf = {frozenset((a, b)) for a, b, why in offline(cls).collision.disabled if why == "the robot's SRDF"}
        assert frozenset(pair) in srdf, (cls.robot, sorted(srdf))


def fetch_grasps(d, xs=(-0.4, -0.2, 0.0, 0.2, 0.4), ys=(-0.3, -0.2, -0.1, 0.0)):
    """The Fetch's grasp plans over the near half, from the tucked arm (``None`` where none is found)."""
    stand = d._grasp_stand(Side.BOTTOM)
    target = d.bed.side_corners(Side.BOTTOM)[1] + [0.03, -0.03, 0.01]
    tucked = {k: v for k, v in d.facts.observe_posture.items() if k in d.iface.arm_joints}
    ws = d.workspace(Side.BOTTOM)
    for x in xs:
        for y in ys:
            try:
                yield d._plan_grasp(ws.check([x, y, d.bed.height + 0.005], "p"), target, stand, None, tucked)
            except UnsafeMotion:
                yield None


def test_fetch_reaches_from_the_tucked_arm_to_the_pre_grasp_collision_free():
    """The stand-in's finding: the straight joint path from the tucked arm to the pre-grasp sweeps the gripper
    into the bed or the torso in about half the grasps.  The free-space move is planned (via postures, else
    RRTConnect) and the whole approach, timed as it will be sent, passes the check: the grasps across the bed at
    the near half's two edges."""
    d = offline(Fetch)
    ways, ok = [], 0
    for plan in fetch_grasps(d, ys=(-0.3, 0.0)):
        ways.append(d.planner.last if plan is not None else "none found")
        if plan is None:
            continue
        d._check_plan(plan)  # every route found passes the check as it will be sent
        ok += 1
        assert plan.approach_q[0]["shoulder_pan_joint"] == d.facts.observe_posture["shoulder_pan_joint"]
    # (a via posture or RRTConnect only where the straight path was found unsafe)
    assert len(ways) == 10 and ok >= 9, ways
    assert "straight" in ways and any(w.startswith("via") for w in ways) and "RRTConnect" in ways, ways


PLAN_ONE = """
import sys; sys.path.insert(0, {repo!r})
from tests.ros.test_collision import Fetch, fetch_grasps, offline
d = offline(Fetch)
for plan in fetch_grasps(d, xs=[0.0, 0.2], ys=[-0.2]):
    print(d.planner.last, [round(q["shoulder_lift_joint"], 9) for q in plan.approach_q])
"""


def test_sampled_plans_are_reproducible():
    """OMPL's fixed seed: the same grasps planned in a fresh process give the same sampled paths."""
    import subprocess

    runs = [subprocess.run([sys.executable, "-c", PLAN_ONE.format(repo=str(REPO))], capture_output=True, text=True,
                           timeout=120, check=True).stdout for _ in range(2)]
    assert runs[0].count("RRTConnect") == 2 and runs[0] == runs[1], runs


def test_no_free_path_is_unsafe_motion():
    """A goal posture inside the bed: no route exists; the straight path's contact is named."""
    d = offline(Fetch)
    joints = list(d.iface.arm_joints)
    plan = next(fetch_grasps(d, xs=[0.0], ys=[-0.1]))
    goal = dict(plan.approach_q[-1])  # at the grasp point, the fingers in the blanket layer
    T = np.linalg.inv(plan.root) @ d.T_map_bed
    T[2, 3] += 0.1  # the bed 10 cm higher: the fingers at the goal 10 cm into it
    start = plan.approach_q[0]
    d.planner.time_limit = 0.3
    with pytest.raises(UnsafeMotion, match=r"fetch approach: .* would (touch|hit) .*; the motion is not sent"):
        d.planner.route(joints, [start[j] for j in joints], [goal[j] for j in joints], T, "fetch approach",
                        fixed=start)


def planar_far_from_bed():
    T = np.eye(4)
    T[:2, 3] = (5.0, 5.0)
    return T


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.usefixtures("cores_to_ourselves")
def test_a_rejected_base_part_cancels_the_arm_before_it_moves(roscore, ros_python, tmp_path):
    """A whole-body HSR motion (arm and base stamped to start together) whose base goal the stand-in rejects: the
    arm's goal, already accepted, is cancelled at once, before its start; the motion ends in a DriverFault naming
    the base, and nothing else is sent."""
    from test_ros_drivers import driver_script, result

    from tests.ros.standin import check as standin_check
    from tests.ros.test_standin import standin

    body = """
from bedtask.errors import DriverFault
root = d._grasp_stand(Side.BOTTOM)
q = d._q_in(root)
q2 = dict(q); q2["arm_lift_joint"] = q["arm_lift_joint"] + 0.05; q2["odom_x"] = q["odom_x"] + 0.02
clients, names, dur = d._send_motion([q, q2], [0.0, 1.0], root, "pull")
out["start"] = d._motion_start
try:
    wait(d._timed("move", d._await(clients, names, dur, "pull", start=d._motion_start)))
    out["error"] = None
except DriverError as exc:
    out["error"] = f"{type(exc).__name__}: {exc}"
"""
    with standin(roscore, tmp_path, "hsr", {"kind": "base_reject", "trigger": "now"}) as record:
        out = result(ros_python(driver_script("hsr", body), env=roscore, timeout=200))
        events = standin_check.load(record)
    assert out["error"] and out["error"].startswith("DriverFault") and "omni_base" in out["error"], out
    goals = [e for e in events if e["type"] == "goal"]
    base = [g for g in goals if g["role"] == "base"]
    arm = [g for g in goals if g["role"] == "arm"]
    assert len(base) == 1 and not base[0]["accepted"], base
    assert len(arm) == 1 and arm[0]["accepted"], arm
    cancels = [e for e in events if e["type"] == "cancel" and e["action"] == arm[0]["action"]]
    assert cancels and cancels[0]["t"] < arm[0]["stamp"], (cancels, arm[0]["stamp"])  # before the arm moved
    assert len(goals) == 2, [g["role"] for g in goals]  # nothing else sent


def test_every_timed_segment_stays_on_its_straight_joint_path():
    """The collision check and the planner assume the joints move along the straight segment between two
    waypoints (as a joint_trajectory_controller interpolates); ruckig's phase synchronisation falls back to time
    synchronisation on some segments and left them by up to 0.14 rad (30 random Fetch arm segments)."""
    limits = limits_from_urdf(ROBOT_KINEMATICS["fetch"].urdf_xml())
    joints = list(Fetch.interface.arm_joints)
    lo = np.array([max(limits[j].lower, -3.0) for j in joints])
    hi = np.array([min(limits[j].upper, 3.0) for j in joints])
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(30):
        a, b = lo + rng.random(len(joints)) * (hi - lo), lo + rng.random(len(joints)) * (hi - lo)
        path = parameterise(joints, [a, b], limits, 0.5)
        d = b - a
        s = np.clip((path.positions - a) @ d / (d @ d), 0.0, 1.0)
        worst = max(worst, float(np.max(np.linalg.norm(path.positions - (a + s[:, None] * d), axis=1))))
        assert check_path(path, limits, 0.5) == []
    assert worst < 1e-6, worst
