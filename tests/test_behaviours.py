"""Every behaviour of bedtask.behaviours on the stub driver: status sequences, blackboard contents,
pre-emption (the running driver action is cancelled), retry counts of the paper's side sub-tree."""

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from bedtask.behaviours import (
    BlackboardNode,
    CheckCoverage,
    GraspPull,
    MeasureCoverage,
    MoveToSide,
    Perceive,
    RecordAttempt,
    SelectPickPoint,
)
from bedtask.errors import ConfigError
from bedtask.pickpoints import PickPointResult, PickPointStrategy, make_strategy
from bedtask.types import PickPoint, Side
from bedtask_drivers.stub import StubDriver

BB = py_trees.blackboard.Blackboard


@pytest.fixture(autouse=True)
def clean_blackboard():
    BB.clear()
    yield
    BB.clear()


def _driver(**kw) -> StubDriver:
    d = StubDriver(**kw)
    d.reset(seed=0, side=Side.BOTTOM)
    return d


def _setup(node, driver, strategy=None):
    strategy = strategy or make_strategy("oracle", bed=driver.bed)
    for n in node.iterate():
        n.setup(driver=driver, strategy=strategy)
    return node


def _statuses(node, n):
    out = []
    for _ in range(n):
        node.tick_once()
        out.append(node.status)
    return out


def _observe_into_blackboard(driver):
    p = _setup(Perceive(), driver)
    p.tick_once()
    assert p.status == Status.SUCCESS
    return BB.get("/bed/observation")


# ---------------------------------------------------------------- setup


def test_setup_needs_a_driver():
    with pytest.raises(ConfigError, match="setup\\(\\) needs driver="):
        Perceive().setup()
    with pytest.raises(ConfigError, match="needs strategy="):
        SelectPickPoint().setup(driver=_driver())


def test_blackboard_keys_are_registered_with_their_access():
    g = GraspPull()
    assert g.blackboard.is_registered("/bed/observation", py_trees.common.Access.READ)
    assert g.blackboard.is_registered("/bed/pick", py_trees.common.Access.READ)
    assert g.blackboard.is_registered("/bed/grasp", py_trees.common.Access.WRITE)
    assert g.blackboard.is_registered("/bed/failure", py_trees.common.Access.WRITE)
    assert not g.blackboard.is_registered("/bed/observation", py_trees.common.Access.WRITE)
    moved = Perceive(keys={"observation": "/bed/other_obs"})
    assert moved.blackboard.is_registered("/bed/other_obs", py_trees.common.Access.WRITE)
    with pytest.raises(ConfigError, match="has no blackboard port 'obs'"):
        Perceive(keys={"obs": "/x"})


# ---------------------------------------------------------------- MoveToSide


def test_move_to_side_runs_then_arrives():
    d = _driver(move_polls=3)
    m = _setup(MoveToSide(side="top"), d)
    assert _statuses(m, 4) == [Status.RUNNING] * 3 + [Status.SUCCESS]
    assert d.side is Side.TOP and BB.get("/bed/side") == "top"
    assert ("move", Side.TOP) in d.calls
    assert m.feedback_message == "at the top side"


def test_move_to_side_feedback_while_running():
    d = _driver(move_polls=3)
    m = _setup(MoveToSide(side="top"), d)
    m.tick_once()
    assert m.status == Status.RUNNING and m.feedback_message == "move_to_side: drive 33%"


def test_move_to_side_preempted_cancels_the_move():
    d = _driver(move_polls=5)
    m = _setup(MoveToSide(side="top"), d)
    m.tick_once()
    m.stop(Status.INVALID)
    assert d.cancelled == 1 and ("cancel", "move_to_side") in d.calls and d.side is None
    assert m.status == Status.INVALID


def test_move_to_side_finished_is_not_cancelled():
    d = _driver(move_polls=1)
    m = _setup(MoveToSide(side="top"), d)
    _statuses(m, 2)
    m.stop(Status.INVALID)
    assert d.cancelled == 0


def test_move_to_side_bad_side():
    with pytest.raises(ValueError, match="unknown bed side 'left'"):
        MoveToSide(side="left")


# ---------------------------------------------------------------- Perceive


def test_perceive_writes_the_observation():
    d = _driver()
    obs = _observe_into_blackboard(d)
    assert obs.side is Side.BOTTOM and obs.rgb.shape == (480, 640, 3) and d.count("observe") == 1


def test_perceive_camera_fault():
    d = _driver(fail_observe=True)
    p = _setup(Perceive(), d)
    p.tick_once()
    assert p.status == Status.FAILURE
    assert BB.get("/bed/failure")["reason"] == "driver_fault"
    assert BB.get("/bed/failure")["node"] == "Perceive"


# ---------------------------------------------------------------- SelectPickPoint


def test_select_pick_point_with_the_oracle():
    d = _driver()
    obs = _observe_into_blackboard(d)
    s = _setup(SelectPickPoint(), d)
    s.tick_once()
    assert s.status == Status.SUCCESS
    pick = BB.get("/bed/pick")
    assert pick.ok and (pick.point.u, pick.point.v) == pytest.approx(obs.info["corner_uv"])


def test_select_pick_point_without_observation():
    d = _driver()
    s = _setup(SelectPickPoint(), d)
    s.tick_once()
    assert s.status == Status.FAILURE and BB.get("/bed/failure")["reason"] == "no_observation"


def test_select_pick_point_none_is_failure_with_the_strategys_reason():
    d = _driver(observations=[{"corner": "hidden"}])  # the blanket's corner is hidden from the head camera
    _observe_into_blackboard(d)
    s = _setup(SelectPickPoint(), d)
    s.tick_once()
    assert s.status == Status.FAILURE
    assert BB.get("/bed/failure") == {"node": "SelectPickPoint", "reason": "no_pick_point", "detail": "corner hidden"}
    assert BB.get("/bed/pick").status == "none"


class _Slow(PickPointStrategy):
    """Pending for ``n`` polls, then a point (like a person clicking)."""

    name = "slow"

    def __init__(self, n=3):
        super().__init__()
        self.n, self.polls, self.cancelled, self.started = n, 0, 0, 0

    def propose(self, obs, side):
        return PickPoint(100.0, 100.0)

    def start(self, obs, side):
        self.started += 1
        self.polls = 0

    def poll(self):
        self.polls += 1
        if self.polls <= self.n:
            return PickPointResult.pending("waiting for a click")
        return PickPointResult.found(100.0, 100.0)

    def cancel(self):
        self.cancelled += 1


class _Broken(PickPointStrategy):
    def propose(self, obs, side):
        return None

    def start(self, obs, side):
        raise RuntimeError("no display")


def test_select_pick_point_pending_strategy_stays_running():
    d = _driver()
    _observe_into_blackboard(d)
    slow = _Slow(3)
    s = _setup(SelectPickPoint(), d, strategy=slow)
    assert _statuses(s, 4) == [Status.RUNNING] * 3 + [Status.SUCCESS]
    assert s.feedback_message.startswith("slow: pick point") and slow.started == 1 and slow.cancelled == 0


def test_select_pick_point_preempted_cancels_the_strategy():
    d = _driver()
    _observe_into_blackboard(d)
    slow = _Slow(10)
    s = _setup(SelectPickPoint(), d, strategy=slow)
    s.tick_once()
    assert s.status == Status.RUNNING and s.feedback_message == "slow: waiting for a click"
    s.stop(Status.INVALID)
    assert slow.cancelled == 1


def test_select_pick_point_strategy_that_raises_is_contained():
    d = _driver()
    _observe_into_blackboard(d)
    s = _setup(SelectPickPoint(), d, strategy=_Broken())
    s.tick_once()
    assert s.status == Status.FAILURE
    assert BB.get("/bed/failure")["detail"] == "strategy error: RuntimeError: no display"


def test_select_pick_point_with_its_own_strategy():
    d = _driver()
    _observe_into_blackboard(d)
    s = SelectPickPoint(strategy="random", params={"seed": 2})
    s.setup(driver=d)  # no run strategy needed
    s.tick_once()
    assert s.status == Status.SUCCESS and s.strategy.name == "random"
    assert s.strategy.robot_reach == d.reach_beyond_centre == 0.05
    d.reach_beyond_centre = 0.08  # a robot that reaches further (the Fetch): its own strategy knows it
    s = SelectPickPoint(strategy="random")
    s.setup(driver=d)
    assert s.strategy.robot_reach == 0.08 and s.strategy.workspace(Side.TOP).bounds()[0, 1] == -0.08
    with pytest.raises(ConfigError, match="did you mean 'random'"):
        SelectPickPoint(strategy="randm")
    with pytest.raises(ConfigError, match="'params' needs 'strategy'"):
        SelectPickPoint(params={"seed": 1})


# ---------------------------------------------------------------- GraspPull


def _ready_to_grasp(d, strategy=None):
    _observe_into_blackboard(d)
    s = _setup(SelectPickPoint(), d, strategy)
    s.tick_once()
    assert s.status == Status.SUCCESS


def test_grasp_pull_status_sequence_and_record():
    d = _driver(grasp_polls=3)
    _ready_to_grasp(d)
    g = _setup(GraspPull(), d)
    assert _statuses(g, 4) == [Status.RUNNING] * 3 + [Status.SUCCESS]
    rec = BB.get("/bed/grasp")
    assert rec["outcome"] == "success" and rec["started"] is True and rec["corner"] == "foot"
    # the foot corner on the bottom side, 3 cm beyond it, 1 cm above the top
    assert rec["target"] == pytest.approx([0.455 + 0.03, -0.335 - 0.03, 0.46])
    (_, pick, target), = [c for c in d.calls if c[0] == "grasp_pull"]
    assert np.allclose(pick, rec["grasp_point"]) and np.allclose(target, rec["target"])
    assert rec["uncovered"]["foot"] > 0.9 and rec["uncovered"]["head"] < 0.1  # the stub's blanket covers the head
    # the grasp point is the deprojected pick point (mean depth of the +-10 px window, one surface)
    obs, pick_r = BB.get("/bed/observation"), BB.get("/bed/pick")
    assert np.allclose(rec["grasp_point"], d.deproject(obs, pick_r.point.u, pick_r.point.v))


def test_grasp_pull_feedback_while_running():
    d = _driver(grasp_polls=4)
    _ready_to_grasp(d)
    g = _setup(GraspPull(), d)
    g.tick_once()
    assert g.feedback_message == "grasp_pull: grasp 25%"
    g.tick_once()
    assert g.feedback_message == "grasp_pull: pull 50%"


@pytest.mark.parametrize("outcome,reason,polls", [
    ("miss", "grasp_missed", 2), ("slip", "grasp_slipped", 3), ("fault", "driver_fault", 2),
    ("unreachable", "unreachable", 1),
])
def test_grasp_pull_failures_keep_their_reason(outcome, reason, polls):
    d = _driver(grasp_polls=3, outcomes=[outcome])
    _ready_to_grasp(d)
    g = _setup(GraspPull(), d)
    seq = _statuses(g, polls)
    assert seq == [Status.RUNNING] * (polls - 1) + [Status.FAILURE]
    assert BB.get("/bed/failure")["reason"] == reason
    assert BB.get("/bed/grasp")["outcome"] == "failure" and BB.get("/bed/grasp")["reason"] == reason


def test_grasp_pull_refused_at_once_is_unreachable_without_a_grasp():
    d = _driver()
    _ready_to_grasp(d)
    d.reset(seed=0, side=Side.TOP)  # now the pick point (seen from the bottom) lies on the far half
    g = _setup(GraspPull(), d)
    g.tick_once()
    assert g.status == Status.FAILURE and BB.get("/bed/failure")["reason"] == "unreachable"
    assert d.grasps_started == 0 and BB.get("/bed/grasp")["started"] is False


def test_grasp_pull_invalid_pick_point():
    d = _driver()
    obs = _observe_into_blackboard(d)
    obs.depth[:] = 0  # no valid depth anywhere: deprojection refuses
    BB.set("/bed/pick", PickPointResult.found(320, 240))
    g = _setup(GraspPull(), d)
    g.tick_once()
    assert g.status == Status.FAILURE and BB.get("/bed/failure")["reason"] == "invalid_target"
    BB.set("/bed/pick", None)
    g.tick_once()
    assert g.status == Status.FAILURE and "no pick point" in BB.get("/bed/failure")["detail"]


def test_grasp_pull_preempted_cancels_the_grasp_and_opens_the_gripper():
    d = _driver(grasp_polls=5)
    _ready_to_grasp(d)
    g = _setup(GraspPull(), d)
    _statuses(g, 2)
    assert d.gripper_closed
    g.stop(Status.INVALID)
    assert d.cancelled == 1 and ("cancel", "grasp_pull") in d.calls and d.calls[-1] == ("release",)
    assert not d.gripper_closed and BB.get("/bed/grasp")["reason"] == "cancelled"


def test_grasp_pull_target_choice():
    d = _driver()
    _observe_into_blackboard(d)
    obs = BB.get("/bed/observation")
    g = _setup(GraspPull(), d)
    head, foot = d.bed.side_corners(Side.BOTTOM)
    # the stub at coverage 0.6: head covered, foot uncovered -> foot
    t, corner, fr = g.choose_target(obs, Side.BOTTOM, np.array([-0.4, -0.3, 0.45]))
    assert corner == "foot" and fr["foot"] > 0.9
    # everything looks like sheet: both uncovered -> the one nearest the grasp point
    obs.rgb[:] = (30, 40, 110)
    t, corner, _ = g.choose_target(obs, Side.BOTTOM, np.array([-0.4, -0.3, 0.45]))
    assert corner == "head" and t == pytest.approx(head + [-0.03, -0.03, 0.01])
    # nothing uncovered -> the default corner
    obs.rgb[:] = (235, 235, 225)
    assert g.choose_target(obs, Side.BOTTOM, np.array([-0.4, -0.3, 0.45]))[1] == "foot"
    g2 = _setup(GraspPull(default_corner="head", beyond=0.0, above=0.02), d)
    t, corner, _ = g2.choose_target(obs, Side.BOTTOM, np.zeros(3))
    assert corner == "head" and t == pytest.approx(head + [0, 0, 0.02])
    # from the top side the corners are on y = +W/2
    t, _, _ = g.choose_target(obs, Side.TOP, np.zeros(3))
    assert t[1] == pytest.approx(d.bed.width / 2 + 0.03)


# ---------------------------------------------------------------- CheckCoverage and MeasureCoverage


def test_check_coverage_truth_checker():
    d = _driver(coverage=[0.6, 0.95])
    c = _setup(CheckCoverage(checker="truth", threshold=0.9), d)
    c.tick_once()
    assert c.status == Status.FAILURE and BB.get("/bed/failure")["reason"] == "not_covered"
    assert BB.get("/bed/check") == {"checker": "truth", "passed": False, "value": 0.6, "threshold": 0.9,
                                   "says": "60.0% < 90%"}
    d.successes = 1
    c.tick_once()
    assert c.status == Status.SUCCESS and BB.get("/bed/check")["passed"] is True
    assert c.feedback_message == "bottom side 95.0% >= 90%"


def test_check_coverage_unknown_checker_and_no_side():
    with pytest.raises(ConfigError, match="unknown coverage checker 'imge'; did you mean 'image'"):
        CheckCoverage(checker="imge")
    d = StubDriver()  # never reset: at no side
    c = _setup(CheckCoverage(checker="truth"), d)
    c.tick_once()
    assert c.status == Status.FAILURE and BB.get("/bed/failure")["reason"] == "driver_fault"


def test_measure_coverage_writes_the_top_down_coverage():
    d = _driver(coverage=[0.6])
    m = _setup(MeasureCoverage(keys={"coverage": "/bed/coverage_start"}), d)
    m.tick_once()
    assert m.status == Status.SUCCESS and BB.get("/bed/coverage_start") == pytest.approx(0.6, abs=0.02)
    assert d.count("observe_top") == 1


def test_a_robot_without_a_top_camera_runs_on_with_coverage_unmeasured():
    from bedtask.errors import NoTopCamera

    class Blind(StubDriver):
        def observe_top(self):
            raise NoTopCamera("no top-down camera configured")

    d = Blind()
    d.reset(seed=0)
    m = _setup(MeasureCoverage(keys={"coverage": "/bed/coverage_start"}), d)
    BB.set("/bed/coverage_start", 0.5)
    m.tick_once()
    assert m.status == Status.SUCCESS and BB.get("/bed/coverage_start") is None
    assert "coverage not measured: no top-down camera configured" in m.feedback_message


# ---------------------------------------------------------------- RecordAttempt and the side sub-tree


def _side_tree(attempts=4, checker="truth", threshold=0.9):
    attempt = py_trees.composites.Sequence("Grasp and pull", memory=True, children=[
        Perceive(), SelectPickPoint(), GraspPull(), CheckCoverage(checker=checker, threshold=threshold)])
    retry = py_trees.decorators.Retry("Up to 4", RecordAttempt("Attempt", attempt), num_failures=attempts)
    return py_trees.decorators.FailureIsSuccess("Give up", retry)


def _tick_until_done(root, limit=500):
    statuses = []
    for _ in range(limit):
        root.tick_once()
        statuses.append(root.status)
        if root.status != Status.RUNNING:
            return statuses
    raise AssertionError("did not finish")


def test_a_side_that_never_passes_gets_exactly_four_attempts():
    d = _driver(outcomes=["miss"])
    root = _setup(_side_tree(), d)
    statuses = _tick_until_done(root)
    assert statuses[-1] == Status.SUCCESS  # given up, but the rollout goes on
    attempts = BB.get("/bed/attempts")
    assert [a["attempt"] for a in attempts] == [1, 2, 3, 4] and d.grasps_started == 4
    assert all(a["failure_reason"] == "grasp_missed" and a["outcome"] == "failure" for a in attempts)
    assert all(a["status"] == "failure" and a["side"] == "bottom" for a in attempts)


def test_a_side_whose_check_never_passes_gets_exactly_four_grasps():
    d = _driver(coverage=[0.6])
    root = _setup(_side_tree(), d)
    _tick_until_done(root)
    attempts = BB.get("/bed/attempts")
    assert len(attempts) == 4 and d.grasps_started == 4
    assert all(a["outcome"] == "success" and a["failure_reason"] is None and not a["covered"] for a in attempts)
    assert all(a["check"]["value"] == 0.6 for a in attempts)


def test_a_side_that_passes_at_once_gets_one_attempt():
    d = _driver(coverage=[0.6, 0.95])
    root = _setup(_side_tree(), d)
    _tick_until_done(root)
    attempts = BB.get("/bed/attempts")
    assert len(attempts) == 1 and d.grasps_started == 1
    a = attempts[0]
    assert a["status"] == "success" and a["covered"] and a["outcome"] == "success"
    assert a["coverage_before"] == pytest.approx(0.6, abs=0.02) and a["coverage_after"] == pytest.approx(0.95,
                                                                                                        abs=0.02)


def test_attempt_record_contents():
    d = _driver(coverage=[0.6, 0.7], outcomes=["success", "slip"], grasp_polls=2)
    root = _setup(_side_tree(attempts=2), d)
    _tick_until_done(root)
    first, second = BB.get("/bed/attempts")
    for key in ("side", "attempt", "status", "outcome", "failure_reason", "failure_detail", "pick_px", "pick_xyz",
                "target_xyz", "target_corner", "coverage_before", "coverage_after", "robot_time", "wall_time",
                "strategy", "check", "grasp_started"):
        assert key in first, key
    assert first["strategy"] == "oracle" and first["target_corner"] == "foot" and len(first["pick_xyz"]) == 3
    assert first["robot_time"] == pytest.approx(18.0) and first["wall_time"] >= 0
    assert second["failure_reason"] == "grasp_slipped" and second["failed_node"] == "GraspPull"
    assert second["robot_time"] == pytest.approx(9.0) and second["robot_time_end"] == pytest.approx(27.0)
    assert second["check"] is None  # cleared at the start of the attempt, never reached


def test_no_pick_point_attempts_record_the_strategys_reason():
    d = _driver(observations=[{"corner": "hidden"}])
    root = _setup(_side_tree(attempts=2), d)
    _tick_until_done(root)
    attempts = BB.get("/bed/attempts")
    assert [a["failure_reason"] for a in attempts] == ["no_pick_point"] * 2
    assert attempts[0]["failure_detail"] == "corner hidden" and attempts[0]["pick_px"] is None
    assert d.grasps_started == 0


def test_preempting_the_tree_mid_grasp_cancels_it_and_records_the_attempt():
    d = _driver(grasp_polls=10)
    root = _setup(_side_tree(), d)
    for _ in range(3):
        root.tick_once()
    assert d.gripper_closed
    root.stop(Status.INVALID)
    assert d.cancelled == 1 and not d.gripper_closed
    (a,) = BB.get("/bed/attempts")
    assert a["status"] == "cancelled" and a["failure_reason"] == "cancelled"


def test_a_new_attempt_does_not_see_the_last_attempts_keys():
    d = _driver(coverage=[0.6], outcomes=["success", "miss"])
    root = _setup(_side_tree(attempts=2), d)
    _tick_until_done(root)
    second = BB.get("/bed/attempts")[1]
    assert second["check"] is None and second["failure_reason"] == "grasp_missed"


def test_the_attempt_records_the_strategy_that_chose_the_point():
    d = _driver(coverage=[0.6, 0.95])
    attempt = py_trees.composites.Sequence("Grasp and pull", memory=True, children=[
        Perceive(), SelectPickPoint(strategy="random"), GraspPull(), CheckCoverage(checker="truth")])
    root = _setup(RecordAttempt("Attempt", attempt), d)  # the run's strategy is the oracle
    _tick_until_done(root)
    (a,) = BB.get("/bed/attempts")
    assert a["strategy"] == "random" and a["strategy_info"] == {"candidates": a["strategy_info"]["candidates"]}


class _Sink:
    """An ImageSink that keeps the images by name."""

    def __init__(self):
        self.saved = {}

    def save(self, name, rgb):
        self.saved[name] = rgb


def test_an_attempts_image_is_labelled_with_the_attempts_outcome(monkeypatch):
    """A grasp-pull that succeeded on a side the check then found not covered is a failed attempt: its head
    image says so, and why (it was labelled with the grasp's outcome, "success")."""
    import cv2

    texts, put = [], cv2.putText
    monkeypatch.setattr(cv2, "putText", lambda img, text, *a, **k: (texts.append(text), put(img, text, *a, **k))[1])
    d = _driver(coverage=[0.6, 0.7, 0.95])
    root, sink = _side_tree(), _Sink()
    for n in root.iterate():
        n.setup(driver=d, strategy=make_strategy("oracle", bed=d.bed), images=sink)
    _tick_until_done(root)
    first, second = BB.get("/bed/attempts")
    assert first["outcome"] == "success" and first["status"] == "failure" and second["status"] == "success"
    heads = [t for t in texts if t.startswith("bottom #")]  # (the top-down images say their coverage)
    assert heads == ["bottom #1: failure (not_covered), near side 70.0% < 90%",
                     "bottom #2: success, near side 95.0% >= 90%"], heads
    assert set(sink.saved) == {"bottom_a1_head", "bottom_a1_top", "bottom_a2_head", "bottom_a2_top"}


def test_record_attempt_shares_the_behaviours_set_up():
    """RecordAttempt's ports, blackboard client and setup are BedBehaviour's (BlackboardNode), not a copy."""
    ra = RecordAttempt("Attempt", Perceive(), keys={"attempts": "/bed/other_attempts"})
    assert isinstance(ra, BlackboardNode) and isinstance(Perceive(), BlackboardNode)
    assert ra.keys["attempts"] == "/bed/other_attempts" and ra.keys["check"] == "/bed/check"
    with pytest.raises(ConfigError, match=r"Attempt: setup\(\) needs driver=<a Manipulator>, got NoneType"):
        ra.setup()
    with pytest.raises(ConfigError, match="RecordAttempt has no blackboard port 'atempts'"):
        RecordAttempt("Attempt", Perceive(), keys={"atempts": "/bed/x"})
