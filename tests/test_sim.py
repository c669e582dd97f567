"""Physical sanity of the simulated world and conformance of the simulated HSR and Fetch."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from bedtask import (
    ActionState,
    DriverFault,
    GraspMissed,
    GraspSlipped,
    InvalidTarget,
    Side,
    TargetUnreachable,
    check_driver,
    wait,
)
from bedtask.errors import ConfigError
from bedtask_drivers.sim import FETCH, HSR, BedWorld, GraspModel, SimFetch, SimHSR, TimeModel, get_blanket

NO_FAILURES = GraspModel(miss_prob=0.0, slip_prob=0.0)


@pytest.fixture(scope="module")
def hsr():
    r = SimHSR()
    yield r
    r.close()


def near_corner_pull(robot):
    """The paper's move: the nearest free corner to the nearest uncovered bed corner on this side."""
    return robot.ideal_pull()


@pytest.mark.slow
@pytest.mark.parametrize("cls", [SimHSR, SimFetch], ids=["hsr", "fetch"])
def test_check_driver_passes(cls):
    with cls() as robot:
        passed = check_driver(robot, seed=2)  # a seed whose first toss is usable (seed 1 tosses 5 times)
    assert len(passed) > 40


def test_robots_differ_where_the_paper_says():
    assert HSR.camera_height != FETCH.camera_height
    assert HSR.grasp_time.mean == 18.0 and FETCH.grasp_time.mean == 88.0
    assert HSR.move_time.mean == 32.0 and FETCH.move_time.mean == 29.0


@pytest.mark.parametrize("model", [TimeModel(32.0, 2.0), TimeModel(29.0, 22.0), TimeModel(88.0, 19.0)])
def test_time_model_matches_table_1(model):
    x = np.array([model.sample(np.random.default_rng(i)) for i in range(4000)])
    assert np.all(x > 0)
    assert x.mean() == pytest.approx(model.mean, rel=0.05)
    assert x.std() == pytest.approx(model.std, rel=0.12)


@pytest.mark.slow
def test_robot_time_is_reported_apart_from_wall_time(hsr):
    hsr.reset(seed=2)
    corner, target = near_corner_pull(hsr)
    h = hsr.start_grasp_pull(corner, target)
    while not h.poll().state.done:
        pass
    # robot seconds are the HSR's (tens of seconds), wall seconds are this machine's
    assert 10.0 < hsr.robot_time < 40.0
    if h.state is ActionState.SUCCEEDED:
        res = h.result()
        assert res.wall_time < 10.0 < res.robot_time
    h = hsr.start_move_to_side(Side.TOP)
    wait(h)
    assert hsr.side is Side.TOP and hsr.robot_time > 30.0


@pytest.mark.slow
def test_pinned_end_stays_on_the_frame_through_pulls(hsr):
    hsr.reset(seed=4)
    rest = hsr.world.pinned_positions()
    bed = hsr.bed
    # the pinned row lies along the head edge of the mattress
    assert np.all(np.abs(rest[:, 0] + bed.length / 2) < 0.01)
    assert np.all(np.abs(rest[:, 2] - bed.height) < 0.01)
    for k in range(3):
        corner, target = near_corner_pull(hsr)
        try:
            wait(hsr.start_grasp_pull(corner, target))
        except (GraspMissed, GraspSlipped):
            pass
        moved = np.linalg.norm(hsr.world.pinned_positions() - rest, axis=1).max()
        assert moved < 0.01, f"pinned edge moved {moved:.3f} m after pull {k}"
    # and the cloth next to it is still attached (no tearing off the frame)
    v = hsr.world.vertices()
    row1 = v[hsr.world.grid_ix == 1]
    assert np.linalg.norm(row1 - rest, axis=1).max() < 2.5 * hsr.world.blanket.spacing


@pytest.mark.slow
def test_pulling_the_near_corner_raises_coverage_in_most_trials():
    robot = SimHSR()  # realistic grasp failures stay on
    seeds = (101, 103, 104, 105, 106, 107, 108, 109)  # seeds whose first toss is usable (100 tosses 3 times)
    rises, trials = 0, len(seeds)
    for seed in seeds:
        robot.reset(seed=seed)
        before = robot.world.coverage()
        corner, target = near_corner_pull(robot)
        try:
            wait(robot.start_grasp_pull(corner, target))
        except (GraspMissed, GraspSlipped):
            pass
        rises += robot.world.coverage() > before + 0.02
    robot.close()
    assert rises >= 6, f"coverage rose in only {rises}/{trials} trials"


@pytest.mark.slow
def test_the_pinched_cloth_follows_the_fingers_to_the_target():
    """The pinch holds the cloth at the fingers under load: a pull that is not stopped early (blanket taut)
    leaves the pinched cloth at the target, not the 12 cm behind it that a soft pinch gave."""
    robot = SimHSR(grasp=NO_FAILURES)
    gaps = []
    for seed in (101, 103, 104, 105):  # seeds whose first toss is usable
        robot.reset(seed=seed)
        corner, target = near_corner_pull(robot)
        result = wait(robot.start_grasp_pull(corner, target))
        if not result.info["stopped_by_force"]:
            gaps.append(float(np.linalg.norm(result.release_point[:2] - np.asarray(target)[:2])))
    robot.close()
    assert len(gaps) >= 3, "most ideal pulls should run to the end"
    assert max(gaps) < 0.005, f"the pinched cloth ended {max(gaps):.3f} m from the target"


def test_the_wrist_force_is_the_pinch_constraints_force_over_all_constraint_rows(monkeypatch):
    """The wrist force reads only MuJoCo's equality rows (they come first); it equals the sum over every
    constraint row that belongs to the pinch, at each step of a pull."""
    import mujoco

    robot = SimHSR(grasp=NO_FAILURES)
    world, forces = robot.world, []
    fast = world._pinch_force

    def checked():
        d = world.data
        rows = (d.efc_type == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)) & np.isin(d.efc_id, world.pinch_eq)
        full = float(np.linalg.norm(d.efc_force[rows].reshape(-1, 3).sum(axis=0))) if np.any(rows) else 0.0
        got = fast()
        forces.append((got, full))
        return got

    monkeypatch.setattr(world, "_pinch_force", checked)
    robot.reset(seed=101)
    wait(robot.start_grasp_pull(*near_corner_pull(robot)))
    robot.close()
    assert len(forces) > 50 and max(f for f, _ in forces) > 1.0, forces[:5]  # a pull, with the cloth held
    assert all(got == full for got, full in forces), [x for x in forces if x[0] != x[1]][:5]


@pytest.mark.slow
def test_same_seed_bit_identical_observations_and_state():
    a, b = SimHSR(), SimFetch()
    a2 = SimHSR()
    a.reset(seed=11)
    a2.reset(seed=11)
    oa, oa2 = a.observe(), a2.observe()
    assert np.array_equal(oa.depth, oa2.depth) and np.array_equal(oa.rgb, oa2.rgb)
    assert np.array_equal(a.world.vertices(), a2.world.vertices())
    # a different seed gives a different blanket
    b.reset(seed=12)
    assert not np.array_equal(a.world.vertices(), b.world.vertices())
    for r in (a, a2, b):
        r.close()


def _obs_digest_script(seed: int) -> str:
    return textwrap.dedent(f"""
        import hashlib
        from bedtask_drivers.sim import SimHSR
        from bedtask import wait
        r = SimHSR(); r.reset(seed={seed})
        c = r.world.vertices()[r.nearest_corner()]
        t = r.bed.side_corners(r.side)[1] + [0.02, -0.02, 0.01]
        try:
            wait(r.start_grasp_pull(c, t))
        except Exception as e:
            print(type(e).__name__)
        o = r.observe()
        print(hashlib.sha256(o.depth.tobytes() + o.rgb.tobytes() + r.world.vertices().tobytes()).hexdigest())
    """)


@pytest.mark.slow
def test_same_seed_same_result_across_processes():
    procs = [subprocess.Popen([sys.executable, "-c", _obs_digest_script(5)], stdout=subprocess.PIPE, text=True)
             for _ in range(2)]  # side by side: two processes of their own either way
    out = [p.communicate(timeout=300)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert out[0] == out[1] and len(out[0].strip().splitlines()[-1]) == 64


@pytest.fixture
def tossed(tossed_once):
    """A simulated HSR at the bottom side with the blanket as seed 3 tossed it, and that world state: tossed once
    for the module (a toss costs seconds), restored for each test."""
    robot, state = tossed_once
    robot.world.set_state(state)
    return robot, state


@pytest.fixture(scope="module")
def tossed_once():
    robot = SimHSR()
    robot.reset(seed=3)
    yield robot, robot.world.get_state()
    robot.close()


@pytest.mark.slow
@pytest.mark.parametrize("bad,exc", [
    ([np.nan, 0.0, 0.5], InvalidTarget),
    ([0.0, np.inf, 0.5], InvalidTarget),
    ("corner", InvalidTarget),
    ([0.1, 0.2], InvalidTarget),
    ([0.0, -3.0, 0.5], TargetUnreachable),
    ([0.0, 0.3, 0.46], TargetUnreachable),   # the far half of the bed from the bottom side
    ([0.0, -0.2, 2.0], TargetUnreachable),   # above the arm's reach
])
def test_invalid_target_raises_and_leaves_sim_usable(tossed, bad, exc):
    hsr, state = tossed
    corner, target = near_corner_pull(hsr)
    with pytest.raises(exc) as info:
        hsr.start_grasp_pull(corner, bad)
    assert str(info.value)  # a message that says what is wrong
    with pytest.raises(exc):
        hsr.start_grasp_pull(bad, target)
    # nothing moved, and a valid pull still works
    assert np.array_equal(hsr.world.get_state()["qpos"], state["qpos"])
    h = hsr.start_grasp_pull(corner, target)
    while not h.poll().state.done:
        pass
    assert h.state in (ActionState.SUCCEEDED, ActionState.FAILED)
    assert np.all(np.isfinite(hsr.world.vertices()))
    hsr.observe().validate()


@pytest.mark.slow
def test_unreachable_message_names_the_workspace(tossed):
    hsr, _ = tossed
    with pytest.raises(TargetUnreachable, match="outside the workspace from the bottom side"):
        hsr.start_grasp_pull([0.0, 0.3, 0.46], [0.4, -0.3, 0.46])


@pytest.mark.slow
def test_grasp_on_bare_sheet_misses():
    robot = SimHSR(grasp=NO_FAILURES)
    robot.world.reset_flat()
    robot.world.settle(0.4)
    # fold the free end back so the foot end of the bottom side is bare sheet
    robot.reset(seed=3)
    v = robot.world.vertices()
    bare = None
    for x in np.linspace(0.4, -0.4, 41):
        for y in np.linspace(-0.3, -0.02, 15):
            if np.min(np.linalg.norm(v[:, :2] - [x, y], axis=1)) > 0.08:
                bare = np.array([x, y, robot.bed.height])
                break
        if bare is not None:
            break
    assert bare is not None, "test needs a bare patch of sheet"
    h = robot.start_grasp_pull(bare, robot.bed.side_corners(Side.BOTTOM)[1] + [0, 0, 0.01])
    while not h.poll().state.done:
        pass
    assert h.state is ActionState.FAILED and isinstance(h.error, GraspMissed)
    assert "no cloth under the gripper" in str(h.error)
    robot.close()


@pytest.mark.slow
@pytest.mark.parametrize("grasp,exc", [
    (GraspModel(miss_prob=1.0, slip_prob=0.0), GraspMissed),
    (GraspModel(miss_prob=0.0, slip_prob=1.0), GraspSlipped),
    (GraspModel(miss_prob=0.0, slip_prob=0.0, max_hold_force=0.05), GraspSlipped),
])
def test_grasp_failure_models(grasp, exc):
    robot = SimHSR(grasp=grasp)
    robot.reset(seed=3)
    corner, target = near_corner_pull(robot)
    h = robot.start_grasp_pull(corner, target)
    while not h.poll().state.done:
        pass
    assert h.state is ActionState.FAILED and isinstance(h.error, exc)
    # the gripper is open afterwards and the cloth lies still
    assert not np.any(robot.world.data.eq_active[robot.world.pinch_eq])
    robot.close()


@pytest.mark.slow
def test_cancel_mid_pull_releases_the_cloth(hsr):
    hsr.reset(seed=6)
    corner, target = near_corner_pull(hsr)
    h = hsr.start_grasp_pull(corner, target)
    for _ in range(6):
        h.poll()
    assert h.state is ActionState.RUNNING
    assert np.any(hsr.world.data.eq_active[hsr.world.pinch_eq])
    lifted = hsr.world.data.mocap_pos[hsr.world.gripper_mocap].copy()
    h.cancel()
    assert h.state is ActionState.CANCELLED
    assert not np.any(hsr.world.data.eq_active[hsr.world.pinch_eq])
    # the cloth it held fell back down and came to rest
    v = hsr.world.vertices()
    near = np.linalg.norm(v[:, :2] - lifted[:2], axis=1) < 0.06
    assert near.any() and v[near, 2].max() < lifted[2] - 0.02
    assert hsr.world.mean_speed() < 0.1
    hsr.observe().validate()


@pytest.mark.slow
def test_observe_needs_a_side(hsr):
    hsr.reset(seed=2)
    h = hsr.start_move_to_side(Side.TOP)
    h.poll()
    assert hsr.side is None
    with pytest.raises(DriverFault, match="side"):
        hsr.observe()
    wait(h)
    assert hsr.observe().side is Side.TOP


@pytest.mark.slow
def test_toss_protocol_retosses_until_the_near_corner_is_usable(hsr):
    for seed in range(3):
        hsr.reset(seed=seed)
        truth = hsr.corner_truth()
        k = truth["nearest"]
        assert truth["visible"][k]
        assert hsr.workspace().contains(np.array(truth["xyz"][k]))
        assert hsr.toss_count >= 1


@pytest.mark.slow
def test_toss_spans_a_range_of_coverage():
    world = BedWorld("white")
    cov = []
    for seed in range(6):
        world.toss(np.random.default_rng(seed))
        cov.append(world.coverage())
    world.close()
    assert min(cov) < 0.6 and max(cov) > 0.45 and max(cov) - min(cov) > 0.1
    assert max(cov) < 0.95  # a toss never leaves the bed made


@pytest.mark.slow
def test_head_camera_sees_bed_and_depth_is_sensor_like(hsr):
    hsr.reset(seed=2)
    obs = hsr.observe()
    obs.validate()
    assert obs.intrinsics.width == 640 and obs.intrinsics.height == 480
    valid = obs.depth > 0
    assert 0.6 < valid.mean() < 0.999  # holes exist, but most pixels return
    assert obs.depth[valid].min() >= 0.5 and obs.depth[valid].max() <= 3.5
    # the bed centre is in the middle part of the image, at a plausible distance
    from bedtask.geometry import project

    uv, z = project(np.array([0, 0, hsr.bed.height]), obs.intrinsics, obs.camera_pose)
    assert 100 < uv[0] < 540 and 100 < uv[1] < 420 and 0.7 < z < 1.4
    # the robot's side: the foot is on the image's right from the bottom side
    foot_uv, _ = project(hsr.bed.side_corners(Side.BOTTOM)[1], obs.intrinsics, obs.camera_pose)
    head_uv, _ = project(hsr.bed.side_corners(Side.BOTTOM)[0], obs.intrinsics, obs.camera_pose)
    assert foot_uv[0] > head_uv[0]


@pytest.mark.slow
def test_red_marks_visible_in_rgb_only():
    white = SimHSR(blanket="white")
    plain = SimHSR(blanket=get_blanket("white", corner_marks=False))
    seen = 0
    seeds = (0, 2, 3, 4, 5, 6)  # seeds whose first toss is usable (seed 1 tosses 5 times)
    for seed in seeds:
        white.reset(seed=seed)
        obs = white.observe()
        truth = obs.info["truth"]
        k = truth["nearest"]
        u, v = (int(round(c)) for c in truth["uv"][k])
        patch = obs.rgb[max(0, v - 12): v + 13, max(0, u - 12): u + 13].astype(int)
        red = (patch[..., 0] > 140) & (patch[..., 1] < 90) & (patch[..., 2] < 90)
        seen += red.sum() >= 5
        if seed in seeds[:2]:  # (a render: two states show it as well as six)
            # the same blanket state with the marks removed gives the same depth: depth cannot see paint
            plain.reset(seed=seed)
            assert np.array_equal(plain.observe().depth, obs.depth)
    # the mark can hide in a crease at the very tip of the corner, but usually shows beside it
    assert seen >= len(seeds) // 2, f"red mark next to the true corner in only {seen}/{len(seeds)} tosses"
    white.close()
    plain.close()


def test_blanket_presets_differ():
    w, yb, teal = (get_blanket(n) for n in ("white", "yb", "teal"))
    assert w.corner_marks and not yb.corner_marks and not teal.corner_marks
    assert yb.mass < w.mass < teal.mass and yb.thickness < w.thickness < teal.thickness
    assert teal.young > w.young
    textures = [b.texture() for b in (w, yb, teal)]
    means = [t.reshape(-1, 3).mean(0) for t in textures]
    assert np.linalg.norm(means[0] - means[1]) > 40 and np.linalg.norm(means[0] - means[2]) > 40
    assert textures[1].reshape(-1, 3).std(0).max() > 20  # a pattern, not a plain colour
    with pytest.raises(ConfigError, match="did you mean 'teal'"):
        get_blanket("tael")


def test_the_mujoco_version_is_the_calibrated_one_pinned_and_checked():
    from pathlib import Path

    import mujoco

    from bedtask_drivers.sim.world import CALIBRATED_MUJOCO, check_mujoco_version

    root = Path(__file__).resolve().parents[1]
    assert f'"mujoco=={CALIBRATED_MUJOCO}"' in (root / "pyproject.toml").read_text(encoding="utf-8")
    assert f"\nmujoco=={CALIBRATED_MUJOCO}\n" in (root / "scripts" / "constraints.txt").read_text(encoding="utf-8")
    assert mujoco.__version__ == CALIBRATED_MUJOCO, (
        f"MuJoCo {mujoco.__version__} installed, the simulation is calibrated for {CALIBRATED_MUJOCO}: "
        "run bash scripts/setup.sh")
    assert check_mujoco_version()
    with pytest.warns(RuntimeWarning, match=r"MuJoCo 4\.1\.0 is not the 4\.0\.1 .* will not reproduce"):
        assert not check_mujoco_version("4.1.0")
