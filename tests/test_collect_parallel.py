"""`bedtask collect` on Ray (bedtask.learning.collect, bedtask.run.parallel.Engine): the same dataset -- rows,
their order, image bytes -- in this process and on any number of workers; a bounded window of rollouts,
every one started needed; resumable; a killed worker's rollout run again, and one line when it keeps dying.

Most tests use a fake robot (milliseconds a frame; sent to the Ray workers by value), the last ones the
simulated HSR and Fetch (slow)."""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

pytestmark = pytest.mark.usefixtures("cores_to_ourselves")  # both cores: not beside the ROS tests
pytest.importorskip("ray")

import bedtask.learning.collect.collection as collection_mod  # noqa: E402
import bedtask.learning.collect.workers as workers_mod  # noqa: E402
from bedtask.cli import main  # noqa: E402
from bedtask.errors import ConfigError, DriverFault, GraspMissed, TargetUnreachable  # noqa: E402
from bedtask.geometry import Workspace, look_at  # noqa: E402
from bedtask.learning.collect import CollectConfig, Episode, collect, collect_engine, useful_workers  # noqa: E402
from bedtask.learning.collect.collection import _existing, _run_rollouts  # noqa: E402
from bedtask.learning.dataset import MANIFEST, Dataset  # noqa: E402
from bedtask.run.parallel import WorkerLost  # noqa: E402
from bedtask.types import BedGeometry, CameraIntrinsics, Observation, Side  # noqa: E402

W, H = 160, 120
INTR = CameraIntrinsics.from_fovy(W, H, 45.0)
POSE = look_at(np.array([0.0, -0.95, 1.2]), np.array([0.0, 0.0, 0.45]))


class _Done:
    """An action handle that has finished."""

    name = "pull"

    def poll(self):
        return self

    @property
    def state(self):
        return self

    done = True

    def result(self):
        return None


class FakeRobot:
    """A robot for run_rollout, deterministic in the seed: seeds 3, 7, ... fault at reset (no frames), seed
    1, 6, ... loses the corner at the second pull (a short rollout), some grasps miss.  ``kill`` / ``stop``:
    its process dies (SIGKILL) / Ctrl-C at the reset of that seed; with ``once``, only if that file is
    not there yet (it is made)."""

    bed = BedGeometry()
    reach_beyond_centre = 0.05

    def __init__(self, robot: str, kill: int | None = None, stop: int | None = None, once: str | None = None):
        self.robot, self.kill, self.stop, self.once = robot, kill, stop, once

    def _trigger(self, seed: int) -> bool:
        if self.once is None:
            return True
        if os.path.exists(self.once):
            return False
        Path(self.once).touch()
        return True

    def reset(self, seed: int, side: Side) -> None:
        if seed == self.kill and self._trigger(seed):
            os.kill(os.getpid(), signal.SIGKILL)
        if seed == self.stop and self._trigger(seed):
            raise KeyboardInterrupt
        time.sleep(0.02 * ((seed * 7 + len(self.robot)) % 3))  # so that the workers finish out of order
        if seed % 4 == 3:
            raise DriverFault(f"no acceptable toss (seed {seed})")
        self.seed, self.side, self.pulls = seed, Side.parse(side), 0
        self.rng = np.random.default_rng([seed, len(self.robot)])

    def workspace(self):
        return Workspace(self.bed, self.side, reach_beyond_centre=self.reach_beyond_centre)

    def ideal_pull(self):
        return np.array([0.2, -0.3, 0.46]), np.array([0.3, -0.5, 0.46])

    def start_grasp_pull(self, corner, goal):
        self.pulls += 1
        if self.seed % 5 == 1 and self.pulls == 2:
            raise TargetUnreachable("the corner went out of reach")
        if (self.seed + self.pulls) % 3 == 0:
            raise GraspMissed("missed")
        return _Done()

    def observe(self) -> Observation:
        u, v = self.rng.uniform(20, W - 20), self.rng.uniform(20, H - 20)
        rgb = self.rng.integers(0, 120, (H, W, 3), dtype=np.uint8)
        cv2.circle(rgb, (int(u), int(v)), 5, (200, 25, 30), -1)
        depth = (1.2 + self.rng.normal(0, 0.01, (H, W))).astype(np.float32)
        cov = float(self.rng.random())
        truth = {"nearest": 0, "uv": [(u, v)], "visible": [True], "side_coverage": cov, "coverage": cov / 2}
        return Observation(rgb=rgb, depth=depth, intrinsics=INTR, camera_pose=POSE, robot=self.robot,
                           side=self.side, timestamp=0.0, info={"truth": truth})

    def close(self) -> None:
        pass


class Fakes:
    """The robot factory the collection uses in place of the simulator (picklable: it goes to the workers)."""

    def __init__(self, **kw) -> None:
        self.kw = kw

    def __call__(self, robot: str, blanket: str) -> FakeRobot:
        return FakeRobot(robot, **self.kw)


@pytest.fixture(scope="module")
def engine(cores_to_ourselves, ray_engine):
    import ray.cloudpickle

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the fakes, for the workers
    return ray_engine


@pytest.fixture
def fakes(monkeypatch):
    def use(**kw):
        monkeypatch.setattr(workers_mod, "_make_robot", Fakes(**kw))
    use()
    return use


CFG = dict(robots=("hsr", "fetch"), pulls=2)


def _snapshot(root: Path) -> tuple[str, dict[str, bytes]]:
    """The manifest's text and every image file's bytes (so an image without a row shows too)."""
    images = {str(p.relative_to(root)): p.read_bytes() for p in sorted((root / "images").rglob("*")) if p.is_file()}
    return (root / MANIFEST).read_text(), images


def _ids(root: Path) -> list[str]:
    return [s.id for s in Dataset.open(root)]


# ----------------------------------------------------------------------------- fake robot: fast


def test_one_process_and_ray_write_the_same_dataset(tmp_path, engine, fakes, monkeypatch):
    removed = []
    remove = collection_mod._remove_images
    monkeypatch.setattr(collection_mod, "_remove_images", lambda root, rows: (removed.extend(rows), remove(root, rows)))
    cfg = CollectConfig(per_robot=12, **CFG)
    here = collect(tmp_path / "here", cfg, quiet=True)
    assert not removed  # in this process a rollout runs when it is wanted: never past what its robot needs
    two = collect(tmp_path / "two", cfg, quiet=True, engine=engine)
    assert removed  # the last rollouts ran ahead, with the limit they had when submitted
    monkeypatch.setattr(engine, "workers", 1)  # the window of one worker (2 ahead per robot)
    one = collect(tmp_path / "one", cfg, quiet=True, engine=engine)
    assert here["per_robot"] == two["per_robot"] == one["per_robot"] == {"hsr": 12, "fetch": 12}
    ref = _snapshot(tmp_path / "here")
    assert _snapshot(tmp_path / "two") == ref and _snapshot(tmp_path / "one") == ref
    assert len(ref[1]) == 2 * 24  # exactly the manifest's images: none left by a rollout cut at per_robot
    ids = _ids(tmp_path / "here")
    # robot by robot in turn, each robot's seeds in order; seeds 3 gave no frames; seed 1 ended early
    assert ids[:7] == ["hsr-00000_p00", "hsr-00000_p01", "hsr-00000_p02",
                       "fetch-00000_p00", "fetch-00000_p01", "fetch-00000_p02", "hsr-00001_p00"]
    for robot in ("hsr", "fetch"):
        mine = [i for i in ids if i.startswith(robot)]
        assert [i.split("_")[0] for i in mine] == [f"{robot}-{s:05d}" for s in (0, 0, 0, 1, 1, 2, 2, 2, 4, 4, 4, 5)]
        assert mine[-1] == f"{robot}-00005_p00"  # the last rollout limited to the sample still needed


def _fake_rows(ep: Episode, pulls: int) -> list[dict]:
    """What run_rollout gives for ``ep`` in the window test: seed % 4 == 3 nothing, else a seed-dependent
    number of frames, less the skipped ones, at most ``limit``."""
    frames = 0 if ep.seed % 4 == 3 else 1 + (ep.seed * 3 + len(ep.robot)) % (pulls + 1)
    ids = [f"{ep.rollout}_p{p:02d}" for p in range(frames)]
    ids = [i for i in ids if i not in ep.skip][:ep.limit]
    return [{"sample": i, "rgb": f"images/{i}_rgb.png", "depth": f"images/{i}_depth.png"} for i in ids]


class _Window:
    """A runner that records what is submitted, how far ahead, and what is taken."""

    retries = 0

    def __init__(self, ahead: int, pulls: int) -> None:
        self.ahead, self.pulls = ahead, pulls
        self.submitted: list[Episode] = []
        self.taken: list[Episode] = []
        self.cancelled: list[Episode] = []
        self.most = 0

    def submit(self, ep: Episode) -> Episode:
        self.submitted.append(ep)
        self.most = max(self.most, sum(e.robot == ep.robot for e in self.submitted)
                        - sum(e.robot == ep.robot for e in self.taken))
        return ep

    def take(self, ep: Episode) -> list[dict]:
        self.taken.append(ep)
        return _fake_rows(ep, self.pulls)

    def cancel(self, ep: Episode) -> None:
        self.cancelled.append(ep)

    def close(self) -> None:
        pass


@pytest.mark.parametrize("per_robot", [1, 5, 23])
def test_the_window_is_bounded_and_every_rollout_started_is_needed(tmp_path, per_robot):
    cfg = CollectConfig(robots=("hsr", "fetch"), per_robot=per_robot, pulls=3)
    out = {}
    for ahead in (0, 1, 4, 100):
        win, rows = _Window(ahead, cfg.pulls), []
        counts = {r: 0 for r in cfg.robots}
        _run_rollouts(win, cfg, tmp_path, _existing(None, cfg), counts, list(cfg.robots), rows, lambda: None)
        assert counts == {"hsr": per_robot, "fetch": per_robot}
        assert sorted(map(repr, win.submitted)) == sorted(map(repr, win.taken))  # nothing run for nothing
        assert not win.cancelled
        assert win.most <= max(ahead, 1)
        out[ahead] = [r["sample"] for r in rows]
    assert out[1] == out[0] and out[4] == out[0] and out[100] == out[0]


def test_a_collection_stopped_halfway_and_resumed_on_ray_equals_an_uninterrupted_one(tmp_path, engine, fakes):
    cfg = CollectConfig(per_robot=7, **CFG)
    collect(tmp_path / "ref", cfg, quiet=True)
    fakes(stop=2)  # Ctrl-C at hsr's seed 2: after seeds 0 and 1 of both robots
    with pytest.raises(KeyboardInterrupt):
        collect(tmp_path / "r", cfg, quiet=True)
    assert _ids(tmp_path / "r") == _ids(tmp_path / "ref")[:10]  # only whole rollouts
    fakes()
    out = collect(tmp_path / "r", cfg, quiet=True, engine=engine)
    assert out["new"] == 4 and out["samples"] == 14
    assert _snapshot(tmp_path / "r") == _snapshot(tmp_path / "ref")


def test_a_collection_continued_with_more_per_robot_gives_each_robot_the_same_samples(tmp_path, engine, fakes):
    cfg = dict(CFG)
    collect(tmp_path / "ref", CollectConfig(per_robot=8, **cfg), quiet=True)
    collect(tmp_path / "r", CollectConfig(per_robot=4, **cfg), quiet=True, engine=engine)  # stops mid-rollout
    out = collect(tmp_path / "r", CollectConfig(per_robot=8, **cfg), quiet=True, engine=engine)
    assert out["new"] == 8
    ref, got = _ids(tmp_path / "ref"), _ids(tmp_path / "r")
    for robot in ("hsr", "fetch"):
        assert [i for i in got if i.startswith(robot)] == [i for i in ref if i.startswith(robot)]
    a, b = _snapshot(tmp_path / "ref"), _snapshot(tmp_path / "r")
    assert sorted(a[0].splitlines()) == sorted(b[0].splitlines()) and a[1] == b[1]


def test_a_worker_killed_mid_rollout_is_run_again(tmp_path, engine, fakes):
    cfg = CollectConfig(per_robot=7, **CFG)
    collect(tmp_path / "ref", cfg, quiet=True)
    fakes(kill=2, once=str(tmp_path / "killed"))
    collect(tmp_path / "k", cfg, quiet=True, engine=engine)
    assert (tmp_path / "killed").exists()
    assert _snapshot(tmp_path / "k") == _snapshot(tmp_path / "ref")


def test_a_worker_that_keeps_dying_stops_the_collection_in_one_line(tmp_path, engine, fakes, monkeypatch):
    cfg = CollectConfig(per_robot=7, **CFG)
    monkeypatch.setattr(engine, "max_retries", 1)
    fakes(kill=2)
    with pytest.raises(WorkerLost) as info:
        collect(tmp_path / "d", cfg, quiet=True, engine=engine)
    msg = str(info.value)
    assert "\n" not in msg and "rollout hsr-00002" in msg and "died 2 time(s)" in msg
    assert "holds 10 whole samples" in msg and "run the same command again" in msg
    assert len(_ids(tmp_path / "d")) == 10  # the whole rollouts before it; Dataset.open checks every row
    fakes()
    assert collect(tmp_path / "d", cfg, quiet=True, engine=engine)["samples"] == 14


# ----------------------------------------------------------------------------- the command line


def test_workers_default_to_the_useful_number(tmp_path, fakes, monkeypatch):
    cfg = CollectConfig(robots=("hsr", "fetch"), per_robot=4, pulls=1)
    assert useful_workers(tmp_path, cfg) == 4
    monkeypatch.setattr("bedtask.run.parallel.cores", lambda: 16)
    assert collect_engine(tmp_path, cfg).workers == 4
    assert collect_engine(tmp_path, cfg, workers=3).workers == 3
    assert collect_engine(tmp_path, cfg, workers=1) is None  # in this process
    assert collect_engine(tmp_path, cfg, address="auto").address == "auto"
    collect(tmp_path, CollectConfig(robots=("hsr", "fetch"), per_robot=3, pulls=1), quiet=True)
    assert useful_workers(tmp_path, cfg) == 2  # one sample missing each
    collect(tmp_path, cfg, quiet=True)
    assert useful_workers(tmp_path, cfg) == 0 and collect_engine(tmp_path, cfg) is None
    with pytest.raises(ConfigError, match="at least 1"):
        collect_engine(tmp_path, cfg, workers=0)


def test_without_ray_the_default_is_this_process_with_a_note(tmp_path, monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a))
    monkeypatch.setattr("bedtask.run.parallel.cores", lambda: 4)
    cfg = CollectConfig(robots=("hsr",), per_robot=10, pulls=1)
    assert collect_engine(tmp_path, cfg, stream=sys.stderr) is None
    assert "Ray is not installed" in capsys.readouterr().err
    assert collect_engine(tmp_path, cfg, workers=2) is not None  # asked for: Ray's own error when it starts


def test_collect_options_for_workers(tmp_path, capsys):
    assert main(["collect", "--out", str(tmp_path / "d"), "--workers", "0", "--quiet"]) == 2
    assert "--workers must be a whole number of at least 1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["collect", "--out", str(tmp_path / "d"), "--workers", "2", "--ray-address", "auto"])
    assert info.value.code == 2 and "not allowed with argument" in capsys.readouterr().err


# ----------------------------------------------------------------------------- the simulated robots: slow

#: one simulated rollout a robot (a toss and a pull), one per worker: the real thing in worker processes; more
#: rollouts, windows, order and resumption between rollouts are the fakes' tests above
SIM = dict(robots=("hsr", "fetch"), per_robot=2, pulls=1)


@pytest.fixture(scope="module")
def sim_reference(tmp_path_factory):
    """A tiny collection on the simulated HSR and Fetch, in this process."""
    root = tmp_path_factory.mktemp("sim") / "here"
    collect(root, CollectConfig(**SIM), quiet=True)
    return root


@pytest.mark.slow
def test_simulated_collection_is_the_same_in_this_process_and_on_two_workers(tmp_path, engine, sim_reference):
    out = collect(tmp_path / "two", CollectConfig(**SIM), quiet=True, engine=engine)
    assert out["per_robot"] == {"hsr": 2, "fetch": 2}
    assert _snapshot(tmp_path / "two") == _snapshot(sim_reference)


@pytest.mark.slow
def test_simulated_collection_resumed_on_ray_gives_the_same_samples(tmp_path, engine, sim_reference):
    root = tmp_path / "r"
    collect(root, CollectConfig(**{**SIM, "per_robot": 1}), quiet=True, engine=engine)  # inside the first rollouts
    out = collect(root, CollectConfig(**SIM), quiet=True, engine=engine)
    assert out["new"] == 2
    ref, got = _ids(sim_reference), _ids(root)
    for robot in ("hsr", "fetch"):
        assert [i for i in got if i.startswith(robot)] == [i for i in ref if i.startswith(robot)]
    a, b = _snapshot(sim_reference), _snapshot(root)
    assert sorted(a[0].splitlines()) == sorted(b[0].splitlines()) and a[1] == b[1]
