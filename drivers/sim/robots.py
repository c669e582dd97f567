"""Simulated Toyota HSR and Fetch: the MuJoCo bed world presented as a :class:`~bedtask.manipulator.Manipulator`.

The two robots differ where the paper says they do: head-camera height and
tilt (each looks at the bed from its own pose), the arm's reach, and how long
things take (Table 1: HSR moves to a side in 32 ± 2 s and executes a grasp in
18 ± 2 s; the Fetch in 29 ± 22 s and 88 ± 19 s).  Robot time is simulated and
reported apart from wall time.  Base motion is imperfect: each arrival at a
side perturbs the camera pose by a few centimetres and a degree or so, as the
paper notes for its real robots.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field

import numpy as np

from bedtask.errors import DriverError, DriverFault
from bedtask.geometry import project
from bedtask.manipulator import (
    BLANKET_PRESETS,
    SEEDED_RESET,
    SIMULATED_TRUTH,
    TRIAL_PULLS,
    ActionHandle,
    Manipulator,
    TrialOutcome,
)
from bedtask.types import BedGeometry, GraspResult, Observation, Pose, Side

from .blankets import BlanketPreset
from .overrides import coerce, robot_spec
from .sensor import DepthSensorModel
from .trials import DICE, Trial, WorldRecipe, run_trials
from .world import BedWorld, GraspModel, PhysicsConfig, head_camera_pose


@dataclass(frozen=True)
class TimeModel:
    """A positive duration with the mean and standard deviation of the paper's Table 1 (log-normal)."""

    mean: float
    std: float

    def sample(self, rng: np.random.Generator) -> float:
        """One duration in seconds."""
        s2 = math.log(1.0 + (self.std / self.mean) ** 2)
        return float(rng.lognormal(math.log(self.mean) - s2 / 2, math.sqrt(s2)))


@dataclass(frozen=True)
class RobotSpec:
    """What distinguishes one simulated robot from another."""

    name: str
    #: head camera height above the floor (m) and horizontal distance from the bed's long edge (m)
    camera_height: float
    camera_standoff: float
    #: where the camera looks: this far from the bed centre line towards the robot (m), on the bed top
    look_at_y: float
    move_time: TimeModel
    grasp_time: TimeModel
    #: the arm reaches the near half of the bed, this far past the centre line (m)
    reach_beyond_centre: float = 0.05
    #: imperfect base motion: standard deviations of the camera's position (m) and yaw (rad)
    base_noise_pos: float = 0.015
    base_noise_yaw: float = math.radians(1.0)
    sensor: DepthSensorModel = field(default_factory=DepthSensorModel)


HSR = RobotSpec("hsr", camera_height=1.20, camera_standoff=0.60, look_at_y=0.0,
                move_time=TimeModel(32.0, 2.0), grasp_time=TimeModel(18.0, 2.0))
FETCH = RobotSpec("fetch", camera_height=1.30, camera_standoff=0.70, look_at_y=-0.03,
                  move_time=TimeModel(29.0, 22.0), grasp_time=TimeModel(88.0, 19.0),
                  reach_beyond_centre=0.08)


class SimRobot(Manipulator):
    """A simulated mobile manipulator at the MuJoCo bed.

    Parameters
    ----------
    spec:
        the robot (:data:`HSR`, :data:`FETCH` or your own :class:`RobotSpec`).
    blanket:
        blanket preset name (``white``, ``yb``, ``teal``) or a :class:`BlanketPreset`.
    physics, grasp, sensor:
        override the simulation, grasp-failure and depth-sensor models: the dataclasses, or mappings of
        their field changes (:mod:`bedtask_drivers.sim.overrides`; an unknown field is one line).
    robot, material:
        mappings of field changes to ``spec`` and to the ``blanket`` preset.
    max_tosses:
        a toss whose nearest free corner is hidden or out of reach is re-tossed, at most this often.
    polls_per_move:
        how many ``poll()`` calls a move to a side takes (robot time passes regardless).
    """

    capabilities = frozenset({SIMULATED_TRUTH, BLANKET_PRESETS, SEEDED_RESET, TRIAL_PULLS})
    parallel_rollouts = True  # each instance is a world of its own
    default_workers = "cores"

    def __init__(self, spec: RobotSpec, blanket: str | BlanketPreset = "white", bed: BedGeometry | None = None,
                 physics: PhysicsConfig | dict | None = None, grasp: GraspModel | dict | None = None,
                 sensor: DepthSensorModel | dict | None = None, max_tosses: int = 30, polls_per_move: int = 8,
                 seed: int | None = None, robot: dict | None = None, material: dict | None = None) -> None:
        # the settings may be mappings of field changes (bedtask_drivers.sim.overrides)
        given = coerce({"blanket": blanket, "physics": physics, "grasp": grasp, "sensor": sensor,
                        "material": material})
        blanket, physics, grasp, sensor = given["blanket"], given["physics"], given["grasp"], given["sensor"]
        spec = robot_spec(spec, robot)
        super().__init__(bed)
        self.spec = spec
        self.name = spec.name
        self.reach_beyond_centre = spec.reach_beyond_centre
        self.sensor = sensor or spec.sensor
        self.intrinsics = self.sensor.intrinsics()
        self.world = BedWorld(blanket, self.bed, physics, grasp, self.sensor.width, self.sensor.height)
        self.max_tosses = max_tosses
        self.polls_per_move = polls_per_move
        self._side: Side | None = None
        self._robot_time = 0.0
        self._camera_pose: Pose | None = None
        self._rng = np.random.default_rng(seed)
        self._obs_count = 0
        self._seed = seed
        self.toss_count = 0
        self.last_trace = None
        self._trial_engine = None

    #: a cloth point counts as visible when the rendered surface at its pixel lies at most the cloth's half
    #: thickness seen along the ray (r / cos of the ray's angle from vertical) plus this margin (m) in
    #: front of it: its own surface, but not another layer lying on it (at least two thicknesses more)
    VISIBLE_MARGIN = 0.006

    # -- episode ----------------------------------------------------------
    def reset(self, seed: int | None = None, side: Side = Side.BOTTOM) -> None:
        """Toss the blanket from ``seed`` with the robot at ``side``; re-toss while the nearest free
        corner is hidden from the head camera or out of the arm's reach (the authors' protocol)."""
        side = Side.parse(side)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._obs_count = 0
        self._robot_time = 0.0
        self._arrive(side)
        for n in range(1, self.max_tosses + 1):
            self.world.toss(self._rng)
            self.toss_count = n
            if self.nearest_corner_ok(side):
                break
        else:
            raise DriverFault(f"no acceptable toss in {self.max_tosses} tries (seed {seed}): the nearest free "
                              "corner stayed hidden or out of reach")

    def _arrive(self, side: Side) -> None:
        s = self.spec
        noise = self._rng.normal(0.0, 1.0, 3)
        offset = np.array([noise[0], noise[1], 0.0]) * s.base_noise_pos
        self._camera_pose = head_camera_pose(self.bed, side, s.camera_height, s.camera_standoff, s.look_at_y,
                                             offset=offset, yaw=noise[2] * s.base_noise_yaw)
        self._side = side

    @property
    def side(self) -> Side | None:
        return self._side

    @property
    def robot_time(self) -> float:
        return self._robot_time

    @property
    def camera_pose(self) -> Pose:
        """The head camera's pose in the bed frame (optical convention)."""
        if self._camera_pose is None:
            raise DriverFault("the robot has not been reset yet")
        return self._camera_pose

    # -- truth (simulation only) -----------------------------------------
    def nearest_corner(self, side: Side | None = None) -> int:
        """Vertex id of the free blanket corner nearest to the robot at ``side``."""
        side = Side.parse(side or self.side)
        eye = self.camera_pose.position if side is self.side else np.array([0.0, side.sign, 1.0])
        c = self.world.corner_positions()
        d = np.linalg.norm(c[:, :2] - eye[:2], axis=1)
        return self.world.free_corners[int(np.argmin(d))]

    def corner_truth(self, ideal_depth: np.ndarray | None = None) -> dict:
        """Where the free corners are, in the bed frame and in the head image, and whether each is visible;
        and per free corner the visible cloth nearest to it along the cloth (``edge_*``, see
        :meth:`_nearest_visible_cloth`).

        ``ideal_depth`` is the noise-free head depth of the current state (rendered if not given).
        """
        if ideal_depth is None:
            self.world.set_head_camera(self.camera_pose, self.sensor.fovy_deg)
            _, ideal_depth = self.world.render("head", rgb=False)
        verts = self.world.vertices()
        uv, seen = self._visible(verts, ideal_depth)
        corners = list(self.world.free_corners)
        near = self.world.free_corners.index(self.nearest_corner()) if self.side else 0
        truth = {"xyz": verts[corners].tolist(), "uv": uv[corners].tolist(),
                 "visible": [bool(x) for x in seen[corners]], "nearest": near}
        truth.update(self._nearest_visible_cloth(verts, uv, seen))
        return truth

    def _visible(self, points: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(uv, seen)`` of cloth points in the head image: a point is seen when it projects at least 5 px
        inside the image and the rendered surface there lies no more than the cloth's half thickness seen
        along the ray (r / cos of the ray's angle from vertical) plus :data:`VISIBLE_MARGIN` in front of it."""
        intr, pose = self.intrinsics, self.camera_pose
        uv, z = project(points, intr, pose)
        inside = ((z > 0) & (uv[:, 0] >= 5) & (uv[:, 0] < intr.width - 5)
                  & (uv[:, 1] >= 5) & (uv[:, 1] < intr.height - 5))
        ray = points - pose.position
        ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)
        tol = self.world.physics.cloth_radius / np.maximum(np.abs(ray[:, 2]), 0.3) + self.VISIBLE_MARGIN
        seen = np.zeros(len(points), bool)
        idx = np.flatnonzero(inside)
        vi, ui = np.round(uv[idx, 1]).astype(int), np.round(uv[idx, 0]).astype(int)
        seen[idx] = depth[vi, ui] >= z[idx] - tol[idx]
        return uv, seen

    def _nearest_visible_cloth(self, verts: np.ndarray, uv: np.ndarray, seen: np.ndarray) -> dict:
        """Per free corner, the visible cloth vertex nearest to it *along the cloth* (rest-shape distance):
        where a supervisor grasps when the corner itself is folded under (``edge_uv``, ``edge_xyz``,
        ``edge_dist`` in m; ``None`` if no vertex is visible)."""
        ny = self.world.blanket.count[1]
        gi, gj = np.divmod(np.arange(len(verts)), ny)
        out = {"edge_uv": [], "edge_xyz": [], "edge_dist": []}
        for c in self.world.free_corners:
            ci, cj = divmod(c, ny)
            d = np.where(seen, self.world.blanket.spacing * np.hypot(gi - ci, gj - cj), np.inf)
            k = int(np.argmin(d))
            ok = bool(np.isfinite(d[k]))
            out["edge_uv"].append(uv[k].tolist() if ok else None)
            out["edge_xyz"].append(verts[k].tolist() if ok else None)
            out["edge_dist"].append(round(float(d[k]), 4) if ok else None)
        return out

    def ideal_pull(self, beyond: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
        """``(grasp point, target)`` of an ideal supervisor's move from the current side: the true
        nearest free corner, pulled to ``beyond`` m past the foot corner of this side, 1 cm above the top."""
        side = self.side
        if side is None:
            raise DriverFault("the robot is at no side of the bed")
        corner = self.world.vertices()[self.nearest_corner()]
        foot = self.bed.side_corners(side)[1]
        return corner, foot + np.array([beyond, beyond * side.sign, 0.01])

    def nearest_corner_ok(self, side: Side) -> bool:
        """Whether the nearest free corner is visible from the head camera and within reach."""
        truth = self.corner_truth()
        k = truth["nearest"]
        return truth["visible"][k] and self.workspace(side).contains(np.asarray(truth["xyz"][k]))

    # -- actions ----------------------------------------------------------
    def start_move_to_side(self, side: Side) -> ActionHandle:
        side = Side.parse(side)
        duration = self.spec.move_time.sample(self._rng) if side is not self._side else 0.5
        start_time = self._robot_time

        def steps():
            self._side = None
            n = self.polls_per_move
            for i in range(1, n + 1):
                self._robot_time = start_time + duration * i / n
                if i < n:
                    yield "drive", i / n, self._robot_time - start_time
            self._arrive(side)
            return None

        def on_cancel():
            # the base stops where it is: the robot is at no side until it moves again
            self._side = None

        return ActionHandle(f"move_to_side({side.value})", steps(), on_cancel)

    def start_grasp_pull(self, grasp_point, target) -> ActionHandle:
        ws = self.workspace()
        p = ws.check(grasp_point, "grasp point")
        t = ws.check(target, "pull target")
        duration, pull_rng = self._pull_dice(self._rng)
        start_time, wall0 = self._robot_time, time.perf_counter()

        def steps():
            # approach: the arm moves over the point (robot time only; the gripper does not touch the cloth)
            approach = 0.25 * duration
            self._robot_time = start_time + approach
            yield "approach", 0.1, self._robot_time - start_time
            gen = self.world.grasp_pull_steps(p, t, pull_rng)
            try:
                while True:
                    phase, prog = next(gen)
                    self._robot_time = start_time + approach + (duration - approach) * prog
                    yield phase, 0.1 + 0.9 * prog, self._robot_time - start_time
            except StopIteration as stop:
                trace = stop.value
            except Exception:
                # a miss costs the approach and a retract; a slip what was done so far
                self._robot_time = max(self._robot_time, start_time + 1.6 * approach)
                raise
            self._robot_time = start_time + duration
            self.last_trace = trace
            return GraspResult(grasp_point=p, target=t, release_point=trace.release_point,
                               pulled=float(np.linalg.norm(trace.release_point[:2] - p[:2])),
                               robot_time=duration, wall_time=time.perf_counter() - wall0, slipped=False,
                               info={"pinched": trace.pinched, "max_force": trace.max_force,
                                     "stopped_by_force": trace.stopped_by_force, "sim_time": trace.sim_time})

        return ActionHandle("grasp_pull", steps(), on_cancel=self.release)

    def _pull_dice(self, rng: np.random.Generator) -> tuple[float, np.random.Generator]:
        """What a grasp-pull draws from ``rng``: its robot duration and the generator of its pull's dice."""
        duration = self.spec.grasp_time.sample(rng)
        return duration, np.random.default_rng(rng.integers(2**63))

    def release(self) -> None:
        self.world.abort_grasp()

    # -- trials (bedtask.manipulator.TrialPulls) ----------------------------------------------------------
    def trial_grasp_pulls(self, pulls, workers: int = 0, dice: str = "off") -> list[TrialOutcome]:
        """Each ``(grasp point, target)`` of ``pulls`` tried from the current state on a copy of the world
        (:mod:`bedtask_drivers.sim.trials`); the real world, the random streams, robot time and the counters
        are only read.  See :class:`bedtask.manipulator.TrialPulls` for ``workers`` and ``dice``."""
        if dice not in DICE:
            raise ValueError(f"dice must be one of {', '.join(DICE)}, got {dice!r}")
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
            raise ValueError(f"workers must be an integer >= 0, got {workers!r}")
        ws = self.workspace()
        before = {k: float(v) for k, v in self.world.coverages().items()}
        checked: list[tuple[np.ndarray, np.ndarray] | TrialOutcome] = []
        for grasp, target in pulls:
            try:
                checked.append((ws.check(grasp, "grasp point"), ws.check(target, "pull target")))
            except DriverError as exc:  # refused before anything moves, as start_grasp_pull refuses it
                checked.append(TrialOutcome(exc.reason, before, str(exc)))
        # the dice the real grasp-pull will draw next, from a copy of the robot's stream (not advanced)
        rng = self._pull_dice(copy.deepcopy(self._rng))[1] if dice == "real" else np.random.default_rng(0)
        trial = Trial(WorldRecipe.of(self.world, dice), self.world.get_state(), rng)
        todo = [c for c in checked if not isinstance(c, TrialOutcome)]
        done = iter(run_trials(trial, todo, self._engine(workers)) if todo else [])
        return [c if isinstance(c, TrialOutcome) else next(done) for c in checked]

    def _engine(self, workers: int):
        """The Ray engine of ``workers`` trial workers (``None`` for 0: in process), kept for the next trials."""
        if workers == 0:
            return None
        from bedtask.run.parallel import Engine

        if self._trial_engine is None or self._trial_engine.workers != workers:
            self.close_trials()
            self._trial_engine = Engine(workers=workers)
        return self._trial_engine

    def close_trials(self) -> None:
        """Stop the trials' Ray engine, if one was started (a Ray this process did not start is left alone)."""
        if self._trial_engine is not None:
            self._trial_engine.close()
            self._trial_engine = None

    # -- sensing ----------------------------------------------------------
    def _sensor_rng(self) -> np.random.Generator:
        self._obs_count += 1
        base = 0 if self._seed is None else int(self._seed)
        return np.random.default_rng([base, 7919, self._obs_count])

    def observe(self) -> Observation:
        if self._side is None:
            raise DriverFault("the head camera is pointed at the bed only when the robot stands at a side")
        self.world.set_head_camera(self.camera_pose, self.sensor.fovy_deg)
        rgb, ideal = self.world.render("head")
        rng = self._sensor_rng()
        depth = self.sensor.apply(ideal, rng)
        rgb = self.sensor.apply_rgb(rgb, rng)
        # simulator truth, for oracles and for measuring labellers; strategies must not read it
        truth = self.corner_truth(ideal)
        cov = self.world.coverages()
        truth["side_coverage"] = cov[self._side.value]
        truth["coverage"] = cov["total"]
        return Observation(rgb=rgb, depth=depth, intrinsics=self.intrinsics, camera_pose=self.camera_pose,
                           robot=self.name, side=self._side, timestamp=self._robot_time,
                           info={"sim_time": self.world.time, "blanket": self.world.blanket.name, "truth": truth})

    def observe_top(self) -> Observation:
        rgb, depth = self.world.render("top")
        intr, pose = self.world.top_camera()
        rgb = self.sensor.apply_rgb(rgb, self._sensor_rng())
        return Observation(rgb=rgb, depth=depth, intrinsics=intr, camera_pose=pose, robot=self.name, side=None,
                           timestamp=self._robot_time, info={"camera": "top", "sim_time": self.world.time})

    def close(self) -> None:
        self.close_trials()
        self.world.close()


class SimHSR(SimRobot):
    """The simulated Toyota HSR (registered as driver ``sim-hsr``)."""

    reach_beyond_centre = HSR.reach_beyond_centre  # known before one is built (the dataset's labeller)

    def __init__(self, **kwargs) -> None:
        super().__init__(HSR, **kwargs)


class SimFetch(SimRobot):
    """The simulated Fetch (registered as driver ``sim-fetch``)."""

    reach_beyond_centre = FETCH.reach_beyond_centre

    def __init__(self, **kwargs) -> None:
        super().__init__(FETCH, **kwargs)
