"""The ROS drivers' kinematics (bedtask_drivers.ros.kinematics, on Pinocchio) and the bridge's forward kinematics
(bedtask_drivers.ros.bridge.fk, plain NumPy): round trips, limits, refusals, straight paths, look-at, agreement of
the two implementations, and the feasibility of the bed workspace from the default stands."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from bedtask.errors import TargetUnreachable  # noqa: E402
from bedtask_drivers.ros.bodies import ROBOT_KINEMATICS, bed_to_stand, stand_to_bed  # noqa: E402
from bedtask_drivers.ros.bridge.fk import RobotModel  # noqa: E402
from bedtask_drivers.ros.kinematics import Kinematics  # noqa: E402

ROBOTS = ("hsr", "fetch")
HALF_W, HALF_L, TOP = 0.335, 0.455, 0.45
#: the simulated robots' head cameras (drivers/sim/robots.py): height, distance from the edge, look-at y
#: as the simulation applies it on the bottom side (look_at_y times the side's sign -1)
SIM_CAMERA = {"hsr": (1.20, 0.60, 0.0), "fetch": (1.30, 0.70, 0.03)}
#: the near half the simulated robots grasp in: this far past the centre line
SIM_REACH = {"hsr": 0.05, "fetch": 0.08}
FOOT_TARGET = np.array([HALF_L + 0.03, -HALF_W - 0.03, 0.46])
LIFT = 0.07


@pytest.fixture(scope="module")
def kin():
    return {r: ROBOT_KINEMATICS[r].kinematics() for r in ROBOTS}


@pytest.fixture(scope="module")
def bridge():
    return {r: RobotModel(ROBOT_KINEMATICS[r].urdf_xml(), ROBOT_KINEMATICS[r].planar_base) for r in ROBOTS}


def to_grasp_root(rk, p_bed):
    """A bed-frame point (bottom side) in the IK root frame of a robot at its grasp stand."""
    u, v, z = bed_to_stand(p_bed, -1.0)
    return np.array([u + rk.grasp_standoff, v, z])


def random_q(k: Kinematics, rng, joints=None):
    q = {}
    for n, (lo, hi) in k.joint_limits.items():
        if joints is not None and n not in joints:
            continue
        lo, hi = max(lo, -math.pi), min(hi, math.pi)
        if n.startswith("odom_"):
            lo, hi = -0.5, 0.5
        q[n] = float(rng.uniform(lo, hi))
    return q


# ----------------------------------------------------------------------------------------- descriptions
@pytest.mark.parametrize("robot", ROBOTS)
def test_urdf_header_names_source_and_licence(robot):
    text = ROBOT_KINEMATICS[robot].urdf_xml()
    head = text[:2500]
    assert "Source:" in head and "commit" in head and "Licence" in head
    assert "<mesh" not in text and "<visual" not in text and "<collision" not in text


def test_urdf_facts_are_the_packages():
    h = ROBOT_KINEMATICS["hsr"].kinematics()
    f = ROBOT_KINEMATICS["fetch"].kinematics()
    assert h.joint_limits["arm_lift_joint"] == (0.0, 0.69)
    assert h.joint_limits["arm_flex_joint"] == (-2.62, 0.0)
    assert h.joint_limits["head_tilt_joint"] == (-1.57, 0.52)
    assert h.mimic["torso_lift_joint"] == ("arm_lift_joint", 0.5, 0.0)
    assert h.mimic["hand_l_distal_joint"] == ("hand_motor_joint", -1.0, -0.087)
    assert f.joint_limits["torso_lift_joint"] == (0.0, 0.38615)
    assert f.joint_limits["shoulder_pan_joint"] == (-1.6056, 1.6056)
    assert f.joint_limits["upperarm_roll_joint"] == (-math.inf, math.inf)


@pytest.mark.parametrize("robot", ROBOTS)
def test_camera_frame_is_optical(robot, kin):
    """z forward, x right, y down: at head pan/tilt 0 the optical z is the base's x, x is -y, y is -z."""
    rk = ROBOT_KINEMATICS[robot]
    rot = kin[robot].frame_pose({}, rk.camera_frame)[:3, :3]
    np.testing.assert_allclose(rot, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-6)


def test_hsr_mimic_torso_follows_arm_lift(kin, bridge):
    for impl in (kin["hsr"].frame_pose, bridge["hsr"].frame_pose):
        z0 = impl({"arm_lift_joint": 0.0}, "torso_lift_link")[2, 3]
        z1 = impl({"arm_lift_joint": 0.4}, "torso_lift_link")[2, 3]
        assert z1 - z0 == pytest.approx(0.2, abs=1e-9)
        a0 = impl({"arm_lift_joint": 0.0}, "arm_lift_link")[2, 3]
        a1 = impl({"arm_lift_joint": 0.4}, "arm_lift_link")[2, 3]
        assert a1 - a0 == pytest.approx(0.4, abs=1e-9)


# ------------------------------------------------------------------------------------------- fk vs fk.py
@pytest.mark.parametrize("robot", ROBOTS)
def test_bridge_fk_agrees_with_pinocchio(robot, kin, bridge):
    rng = np.random.default_rng(7)
    k, m = kin[robot], bridge[robot]
    assert set(m.links) >= {ROBOT_KINEMATICS[robot].camera_frame, ROBOT_KINEMATICS[robot].tool_frame}
    for _ in range(20):
        q = random_q(k, rng)
        for link in m.links:
            np.testing.assert_allclose(m.frame_pose(q, link), k.frame_pose(q, link), atol=1e-9, err_msg=link)
        # transforms() chains to the same poses
        poses = {m.root_frame: np.eye(4)}
        if m.planar_base:
            poses[m.urdf_root] = m.base_transform(q)
        for parent, child, pose in m.transforms(q):
            poses[child] = poses[parent] @ pose
        for link in (ROBOT_KINEMATICS[robot].camera_frame, ROBOT_KINEMATICS[robot].tool_frame):
            np.testing.assert_allclose(poses[link], k.frame_pose(q, link), atol=1e-9)


def test_bridge_transforms_cover_every_joint(bridge):
    m = bridge["hsr"]
    tf = m.transforms({})
    assert len(tf) == len(m.joints)
    assert (("odom", "base_footprint") == m.transforms({}, include_base=True)[0][:2])


# ---------------------------------------------------------------------------------------------- ik
@pytest.mark.parametrize("robot", ROBOTS)
def test_fk_ik_round_trip(robot, kin):
    """Poses the arm can take are found again from a perturbed seed, within limits."""
    rk, k = ROBOT_KINEMATICS[robot], kin[robot]
    rng = np.random.default_rng(3)
    lim = k.joint_limits
    done = 0
    for _ in range(30):
        q = dict(rk.grasp_posture)
        q.update({n: v for n, v in random_q(k, rng, k.joints).items()})
        pose = k.fk(q)
        approach = pose[:3, :3] @ k.tool_axis
        seed = {n: v + rng.normal(0, 0.15) for n, v in q.items()}
        seed = {n: float(np.clip(v, *lim[n])) for n, v in seed.items()}
        try:
            sol = k.ik(pose[:3, 3], seed, approach=approach)
        except TargetUnreachable:
            continue  # a few random seeds miss; most must not
        done += 1
        pose2 = k.fk({**seed, **sol})
        assert np.linalg.norm(pose2[:3, 3] - pose[:3, 3]) < 1e-3
        assert float(np.dot(pose2[:3, :3] @ k.tool_axis, approach)) > math.cos(math.radians(1.0))
        for n, v in sol.items():
            assert lim[n][0] - 1e-9 <= v <= lim[n][1] + 1e-9, n
    assert done >= 25


def test_ik_respects_bounds_and_base_clearance(kin):
    rk, k = ROBOT_KINEMATICS["hsr"], kin["hsr"]
    p = to_grasp_root(rk, (0.2, -0.15, 0.5))
    sol = k.ik(p, rk.grasp_posture, bounds=rk.base_bounds)
    for n, (lo, hi) in rk.base_bounds.items():
        assert lo - 1e-9 <= sol[n] <= hi + 1e-9
    assert rk.grasp_standoff - sol["odom_x"] >= rk.base_radius + rk.base_clearance - 1e-9
    # a bound that pins the base too far back makes the same target unreachable, naming the bound
    tight = dict(rk.base_bounds, odom_x=(-0.3, -0.2))
    with pytest.raises(TargetUnreachable, match="odom_x"):
        k.ik(p, rk.grasp_posture, bounds=tight)


@pytest.mark.parametrize("robot", ROBOTS)
def test_far_target_unreachable(robot, kin):
    rk, k = ROBOT_KINEMATICS[robot], kin[robot]
    with pytest.raises(TargetUnreachable, match="out of reach"):
        k.ik(to_grasp_root(rk, (0.0, 1.5, 0.5)), rk.grasp_posture, bounds=rk.base_bounds)
    with pytest.raises(TargetUnreachable):
        k.ik((float("nan"), 0, 0), rk.grasp_posture)


@pytest.mark.parametrize("robot", ROBOTS)
def test_ik_is_fast(robot, kin):
    rk, k = ROBOT_KINEMATICS[robot], kin[robot]
    pts = [to_grasp_root(rk, (x, -0.2, 0.5)) for x in np.linspace(-0.4, 0.4, 9)]
    t = time.perf_counter()
    for p in pts:
        k.ik(p, rk.grasp_posture, bounds=rk.base_bounds)
    assert (time.perf_counter() - t) / len(pts) < 0.05  # measured ~1-3 ms


# -------------------------------------------------------------------------------------- cartesian path
@pytest.mark.parametrize("robot", ROBOTS)
def test_cartesian_path_is_straight(robot, kin):
    rk, k = ROBOT_KINEMATICS[robot], kin[robot]
    start = to_grasp_root(rk, (-0.1, -0.2, 0.47))
    q0 = {**rk.grasp_posture, **k.ik(start, rk.grasp_posture, bounds=rk.base_bounds)}
    tgt = to_grasp_root(rk, FOOT_TARGET)
    lz = max(start[2], tgt[2]) + LIFT
    wps = [np.array([start[0], start[1], lz]), np.array([tgt[0], tgt[1], lz]), tgt + [0, 0, 0.01]]
    t = time.perf_counter()
    path = k.cartesian_path(q0, wps, step=0.02, bounds=rk.base_bounds)
    elapsed = time.perf_counter() - t
    assert len(path) >= 30
    assert elapsed < 0.5
    pts = [k.fk({**q0, **q})[:3, 3] for q in path]
    np.testing.assert_allclose(pts[-1], wps[-1], atol=1e-3)
    poly = [start] + wps

    def dist_to_poly(p):
        best = math.inf
        for a, b in zip(poly[:-1], poly[1:], strict=True):
            t_ = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1)
            best = min(best, float(np.linalg.norm(p - (a + t_ * (b - a)))))
        return best
    assert max(dist_to_poly(p) for p in pts) < 1e-3
    gaps = [np.linalg.norm(b - a) for a, b in zip([start] + pts[:-1], pts, strict=True)]
    assert max(gaps) <= 0.02 + 1e-3
    for a, b in zip([q0] + path[:-1], path, strict=True):
        assert max(abs(b[n] - a[n]) for n in b) <= 0.5
    for q in path:
        rot = k.fk({**q0, **q})[:3, :3]
        assert (rot @ k.tool_axis)[2] < -math.cos(math.radians(1.0))


def test_cartesian_path_refuses_unreachable(kin):
    rk, k = ROBOT_KINEMATICS["fetch"], kin["fetch"]
    start = to_grasp_root(rk, (0.0, -0.2, 0.5))
    q0 = {**rk.grasp_posture, **k.ik(start, rk.grasp_posture)}
    with pytest.raises(TargetUnreachable, match="Cartesian path breaks"):
        k.cartesian_path(q0, [start + [0.0, 0.0, 1.5]])


# -------------------------------------------------------------------------------------------- look_at
@pytest.mark.parametrize("robot", ROBOTS)
def test_look_at_points_optical_axis(robot, kin):
    rk, k = ROBOT_KINEMATICS[robot], kin[robot]
    q = dict(rk.observe_posture)
    for tgt in ([1.5, 0.0, 0.45], [1.0, -0.4, 0.6], [0.8, 0.3, 0.2]):
        h = k.look_at(q, tgt, rk.camera_frame)
        assert set(h) == set(rk.head_joints)
        pose = k.frame_pose({**q, **h}, rk.camera_frame)
        u = np.asarray(tgt) - pose[:3, 3]
        u /= np.linalg.norm(u)
        assert float(np.dot(pose[:3, 2], u)) > math.cos(math.radians(0.05))
        assert pose[2, 1] < 0  # image y (down) has a downward component
    with pytest.raises(TargetUnreachable):
        k.look_at(q, [0.0, 0.0, 5.0], rk.camera_frame)  # straight up is beyond the tilt limit


# --------------------------------------------------------------------------------- the default stands
def _base_world(standoff, lateral, yaw):
    """The base's pose in the bed frame at a stand on the bottom side (facing +y when yaw is 0)."""
    base_w = np.eye(4)
    a = math.pi / 2 + yaw
    base_w[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    base_w[:3, 3] = stand_to_bed((-standoff, lateral, 0.0), -1.0)
    return base_w


@pytest.mark.parametrize("robot", ROBOTS)
def test_observation_pose_matches_simulated_camera(robot, kin):
    rk, k = ROBOT_KINEMATICS[robot], kin[robot]
    height, dist, look_y = SIM_CAMERA[robot]
    base_w = _base_world(rk.observe_standoff, rk.observe_lateral, rk.observe_yaw)
    q = dict(rk.observe_posture)
    if rk.planar_base:  # the HSR model's root is odom: the base sits at its origin for this check
        q.update(odom_x=0.0, odom_y=0.0, odom_t=0.0)
    pose = base_w @ k.frame_pose(q, rk.camera_frame)
    np.testing.assert_allclose(pose[:3, 3], [0.0, -HALF_W - dist, height], atol=0.005)
    tgt = np.array([0.0, look_y, TOP])
    u = (tgt - pose[:3, 3]) / np.linalg.norm(tgt - pose[:3, 3])
    assert float(np.dot(pose[:3, 2], u)) > math.cos(math.radians(0.3))
    assert abs(pose[2, 0]) < 1e-3  # no roll: image x stays horizontal
    for n, v in q.items():
        lo, hi = k.joint_limits[n]
        assert lo <= v <= hi, n
    if rk.planar_base:
        assert rk.observe_posture["arm_lift_joint"] <= k.joint_limits["arm_lift_joint"][1]


ARM_LINKS = {
    "hsr": ["arm_lift_link", "arm_flex_link", "arm_roll_link", "wrist_flex_link", "wrist_roll_link",
            "hand_palm_link", "hand_l_finger_tip_frame"],
    "fetch": ["shoulder_pan_link", "shoulder_lift_link", "upperarm_roll_link", "elbow_flex_link",
              "forearm_roll_link", "wrist_flex_link", "wrist_roll_link", "gripper_link"],
}


def _occluders(k, rk, q, base_w, fovy=45.0, w=640, h=480, r=0.05):
    """Points of the arm (its links' chain, thickened by ``r``) that the head camera sees in front of the bed."""
    cam_pose = base_w @ k.frame_pose(q, rk.camera_frame)
    cam_inv = np.linalg.inv(cam_pose)
    ty = math.tan(math.radians(fovy) / 2)
    tx = ty * w / h
    pts = [(base_w @ k.frame_pose(q, lk))[:3, 3] for lk in ARM_LINKS[rk.name]]
    bad = []
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        for t in np.linspace(0, 1, 6):
            p = a + (b - a) * t
            for d in [np.zeros(3)] + [r * e for e in np.vstack([np.eye(3), -np.eye(3)])]:
                pp = p + d
                pc = cam_inv[:3, :3] @ pp + cam_inv[:3, 3]
                if pc[2] <= 0.02 or abs(pc[0] / pc[2]) > tx or abs(pc[1] / pc[2]) > ty or pp[2] <= TOP:
                    continue
                ray = pp - cam_pose[:3, 3]
                hit = cam_pose[:3, 3] + ray * (TOP - cam_pose[2, 3]) / ray[2]
                if abs(hit[0]) <= HALF_L + 0.02 and abs(hit[1]) <= HALF_W + 0.02:
                    bad.append(pp)
    return bad


@pytest.mark.parametrize("robot", ROBOTS)
def test_observation_posture_keeps_arm_out_of_view(robot, kin):
    rk, k = ROBOT_KINEMATICS[robot], kin[robot]
    base_w = _base_world(rk.observe_standoff, rk.observe_lateral, rk.observe_yaw)
    assert _occluders(k, rk, dict(rk.observe_posture), base_w) == []
    if robot == "hsr":  # facing the bed instead, the raised arm stands in the image: why the base turns
        q = dict(rk.observe_posture, head_pan_joint=0.0)
        assert _occluders(k, rk, q, _base_world(rk.observe_standoff, rk.observe_lateral, 0.0))


@pytest.mark.parametrize("robot", ROBOTS)
def test_stands_keep_the_base_clear_of_the_bed(robot):
    rk = ROBOT_KINEMATICS[robot]
    need = rk.base_radius + rk.base_clearance
    assert rk.grasp_standoff >= need - 1e-9 and rk.observe_standoff >= need
    if rk.planar_base:
        assert rk.grasp_standoff - rk.base_bounds["odom_x"][1] >= need - 1e-9


def _reach_limit(rk, x):
    """The documented reach past the centre line at bed x (see RobotKinematics.reach_beyond_centre)."""
    return rk.reach_beyond_centre_middle if abs(x) <= 0.30 else rk.reach_beyond_centre


@pytest.mark.parametrize("robot", ROBOTS)
def test_workspace_reachable_from_grasp_stand(robot, kin):
    """Grasps over the near half, as far past the centre line as documented, and the lift-pull-lower to
    the foot corner, from the default grasp stand."""
    rk, k = ROBOT_KINEMATICS[robot], kin[robot]
    tgt = to_grasp_root(rk, FOOT_TARGET)
    for x in (-HALF_L, -0.2, 0.0, 0.2, HALF_L):
        for y in np.linspace(-HALF_W, _reach_limit(rk, x), 4):
            for z in (0.45, 0.60):
                p = to_grasp_root(rk, (x, y, z))
                q = k.ik(p, rk.grasp_posture, bounds=rk.base_bounds)
                if z > 0.5 and y < -0.3:
                    continue  # pulls from the near edge at z 0.60: see RobotKinematics.notes (Fetch)
                lz = max(p[2], tgt[2]) + LIFT
                k.cartesian_path({**rk.grasp_posture, **q},
                                 [np.array([p[0], p[1], lz]), np.array([tgt[0], tgt[1], lz]), tgt + [0, 0, 0.01]],
                                 bounds=rk.base_bounds)


@pytest.mark.parametrize("robot", ROBOTS)
def test_reach_documented_honestly(robot, kin):
    """Just past the documented reach the IK refuses (the documented numbers are the real limits), and
    the simulated robots' claim (5 / 8 cm past the centre line everywhere) is more than the body gives."""
    rk, k = ROBOT_KINEMATICS[robot], kin[robot]
    for x in (0.30, HALF_L):  # where each documented limit binds
        p = to_grasp_root(rk, (x, _reach_limit(rk, x) + 0.03, 0.45))
        with pytest.raises(TargetUnreachable):
            k.ik(p, rk.grasp_posture, bounds=rk.base_bounds)
    assert rk.reach_beyond_centre < SIM_REACH[robot]
