"""A scripted, physics-free :class:`~bedtask.manipulator.Manipulator` for unit tests.

:class:`StubDriver` (registered as ``"stub"``) lets behaviour-tree nodes, the
task runner and strategies be tested in milliseconds and without MuJoCo:

* **Scripted grasp outcomes.**  Each accepted :meth:`StubDriver.start_grasp_pull`
  draws the next entry of ``outcomes``; the script is consumed in order and its
  last entry then repeats (``["miss", "success"]`` misses once, then always
  succeeds).  Outcomes and the poll on which each one ends the action (with
  ``n = grasp_polls``)::

      outcome       ends on poll   raises               robot time charged
      success       n + 1          -- (GraspResult)     full grasp time
      unreachable   1              TargetUnreachable    none
      miss          2              GraspMissed          1/n of it
      fault         max(1, n//2)+1 DriverFault          max(1, n//2)/n of it
      slip          max(1, n-1)+1  GraspSlipped         max(1, n-1)/n of it

  That is, a successful grasp-pull reports ``RUNNING`` on its first ``n``
  polls and ``SUCCEEDED`` on the next one; a move reports ``RUNNING`` on its
  first ``move_polls`` polls.

  An entry may also be a mapping, ``{outcome: success, gain: 0.2}`` (the
  coverage rises by ``gain``), ``{outcome: success, coverage: 0.95}`` (the
  coverage becomes 0.95) or ``{outcome: slip, polls: 6}`` (this grasp-pull's
  own ``n``); the outcome ``timeout`` runs until the action's time limit
  (``action_timeout`` robot seconds) and then fails with
  :class:`~bedtask.errors.DriverTimeout`.

* **Scripted moves and views.**  ``moves`` scripts the moves the same way
  (``ok``, ``timeout``, ``fault``, ``unreachable``, or ``{outcome: ok, polls: 5}``;
  default ``["ok"]``); ``observations`` scripts the head camera's frames
  (``synthetic``, the default; ``fault``, a dead camera; ``garbage``, a frame
  whose depth is NaN and of the wrong size; ``{corner: hidden}``, the synthetic
  frame with the blanket's corner reported hidden; or ``{rgb: a.png, depth:
  b.png}``, a saved image pair, depth a 16-bit millimetre PNG as in a collected
  dataset, whose corner the stub does not know: ``corner_uv`` is NaN).  Each
  script is consumed in order and its last entry repeats; a move to the side
  the robot already stands at draws no entry.

* **Scripted coverage.**  ``coverage[k]`` is the fraction of the bed top the
  blanket covers after ``k`` successful grasps (the last value repeats), unless
  a successful grasp's entry sets ``gain`` or ``coverage``.  The default starts
  at 0.6 and rises by 0.1 per success up to 1.0.

* **Synthetic but consistent RGB-D.**  :meth:`StubDriver.observe` ray-casts,
  per pixel and analytically, a scene of the floor (``z = 0``, grey), the bed
  as a box (top ``z = bed.height``, dark blue sheet) and the blanket as a
  1 cm slab on the bed top covering ``x`` from the head (``-L/2``) to
  ``-L/2 + coverage * L`` (white).  Depth is the optical-axis distance
  (float32 metres), so :meth:`~bedtask.manipulator.Manipulator.deproject`
  round-trips exactly.  ``obs.info`` carries ``coverage``, ``corner_uv`` (the
  pixel, possibly outside the image, of the blanket's free corner on the
  robot's side) and ``corner_xyz`` (that corner in the bed frame).

* **Recorded calls.**  :attr:`StubDriver.calls` lists every public call as a
  tuple -- ``("reset", seed, side)``, ``("move", side)``, ``("observe",)``,
  ``("observe_top",)``, ``("grasp_pull", pick, target)`` (accepted calls only,
  points as float tuples), ``("cancel", action_name)``, ``("release",)`` --
  and ``reset`` clears it.  The same scripts always give the same calls.

Robot times default to the HSR's means in the paper's Table 1: 32 s to move
to a side, 18 s per grasp execution.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bedtask.errors import (
    ConfigError,
    DriverFault,
    GraspMissed,
    GraspSlipped,
    InvalidTarget,
    TargetUnreachable,
)
from bedtask.geometry import as_point, look_at, project
from bedtask.imageio import load_depth, load_rgb
from bedtask.manipulator import SEEDED_RESET, SIMULATED_TRUTH, ActionHandle, Manipulator, Step, wall_clock
from bedtask.types import BedGeometry, CameraIntrinsics, GraspResult, Observation, Pose, Side

#: The grasp outcomes a script may contain.
OUTCOMES = ("success", "miss", "slip", "fault", "unreachable", "timeout")
#: The move outcomes a script may contain.
MOVE_OUTCOMES = ("ok", "timeout", "fault", "unreachable")
#: The head-camera frames a script may contain (besides ``{rgb:, depth:}`` and ``{corner: hidden}`` mappings).
VIEWS = ("synthetic", "fault", "garbage")
#: Robot seconds after which a scripted ``timeout`` action fails (the default ``action_timeout``).
DEFAULT_ACTION_TIMEOUT = 120.0

#: Default robot seconds per action (HSR, Table 1 of the paper).
DEFAULT_ROBOT_TIMES = {"move": 32.0, "grasp": 18.0}

#: Colours (RGB) of the synthetic scene.
SHEET_RGB = (30, 40, 110)
BED_SIDE_RGB = (20, 27, 75)
BLANKET_RGB = (235, 235, 225)
FLOOR_RGB = (128, 128, 128)

#: Thickness of the blanket slab above the bed top, metres.
BLANKET_THICKNESS = 0.01

#: Head camera: this far back from the robot's long edge, at this height, looking at the bed top's centre.
#: (The near half of the bed top lies inside the frame, so the image checker can read it.)
HEAD_CAMERA_BACK = 0.6
HEAD_CAMERA_HEIGHT = 1.2
#: Top-down camera: this far above the bed top's centre, looking straight down.
TOP_CAMERA_ABOVE = 2.0
CAMERA_FOVY_DEG = 45.0

_LABEL_FLOOR, _LABEL_SHEET, _LABEL_BED_SIDE, _LABEL_BLANKET = 0, 1, 2, 3
_COLOURS = np.array([FLOOR_RGB, SHEET_RGB, BED_SIDE_RGB, BLANKET_RGB], dtype=np.uint8)


def _default_coverage() -> list[float]:
    return [round(min(1.0, 0.6 + 0.1 * k), 6) for k in range(5)]


def _ray_box(origin: np.ndarray, dirs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Ray parameter where rays ``origin + t * dirs`` (..., 3) enter the box [lo, hi]; ``inf`` on a miss."""
    tmin = np.full(dirs.shape[:-1], -np.inf)
    tmax = np.full(dirs.shape[:-1], np.inf)
    for i in range(3):
        d = dirs[..., i]
        parallel = np.abs(d) < 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo[i] - origin[i]) / d
            t2 = (hi[i] - origin[i]) / d
        inside = bool(lo[i] <= origin[i] <= hi[i])
        ta = np.where(parallel, -np.inf if inside else np.inf, np.minimum(t1, t2))
        tb = np.where(parallel, np.inf if inside else -np.inf, np.maximum(t1, t2))
        tmin = np.maximum(tmin, ta)
        tmax = np.minimum(tmax, tb)
    hit = (tmax >= tmin) & (tmin > 0)
    return np.where(hit, tmin, np.inf)


def render_scene(bed: BedGeometry, coverage: float, intrinsics: CameraIntrinsics,
                 pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast the stub's scene: ``(rgb uint8 HxWx3, depth float32 HxW)``.

    Depth is the distance along the optical axis (0 where a ray hits nothing).
    The scene is the floor ``z = 0``, the bed box ``[-L/2, L/2] x [-W/2, W/2] x
    [0, H]`` and a blanket slab of :data:`BLANKET_THICKNESS` on its top from the
    head ``x = -L/2`` to ``x = -L/2 + coverage * L``.
    """
    h, w = intrinsics.height, intrinsics.width
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays_cam = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                         np.ones_like(u)], axis=-1)
    dirs = rays_cam @ pose.rotation.T  # optical z = 1, so the ray parameter is the depth
    eye = np.asarray(pose.position, float)

    hx, hy, top = bed.length / 2, bed.width / 2, bed.height
    dz = dirs[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dz < -1e-12, -eye[2] / dz, np.inf) if eye[2] > 0 else np.full(dz.shape, np.inf)
    t_bed = _ray_box(eye, dirs, np.array([-hx, -hy, 0.0]), np.array([hx, hy, top]))
    if coverage > 0:
        x_edge = -hx + coverage * bed.length
        t_blanket = _ray_box(eye, dirs, np.array([-hx, -hy, top]), np.array([x_edge, hy, top + BLANKET_THICKNESS]))
    else:
        t_blanket = np.full(dz.shape, np.inf)

    t = np.stack([t_floor, t_bed, t_blanket])
    which = np.argmin(t, axis=0)
    depth = np.min(t, axis=0)
    hit_z = eye[2] + depth * dz
    label = np.select(
        [which == 2, (which == 1) & (hit_z >= top - 1e-6), which == 1],
        [_LABEL_BLANKET, _LABEL_SHEET, _LABEL_BED_SIDE], default=_LABEL_FLOOR)
    rgb = _COLOURS[label]
    missed = ~np.isfinite(depth)
    rgb[missed] = 0
    depth = np.where(missed, 0.0, depth).astype(np.float32)
    return np.ascontiguousarray(rgb), depth


@functools.lru_cache(maxsize=64)
def _cached_render(bed: BedGeometry, coverage: float, intrinsics: CameraIntrinsics, position: tuple,
                   rotation: tuple) -> tuple[np.ndarray, np.ndarray]:
    """:func:`render_scene`, shared by all stub drivers (its arrays are read-only: callers copy them)."""
    pose = Pose(np.array(position), np.array(rotation).reshape(3, 3))
    rgb, depth = render_scene(bed, coverage, intrinsics, pose)
    rgb.flags.writeable = False
    depth.flags.writeable = False
    return rgb, depth


@dataclass(frozen=True)
class GraspStep:
    """One entry of the grasp script: the outcome, and what a success does to the coverage."""

    outcome: str
    gain: float | None = None
    coverage: float | None = None
    polls: int | None = None


@dataclass(frozen=True)
class MoveStep:
    """One entry of the move script."""

    outcome: str
    polls: int | None = None


@dataclass(frozen=True)
class ViewStep:
    """One entry of the head camera's script: a kind of frame, or a saved image pair."""

    kind: str  # synthetic, fault, garbage, hidden (the corner), files
    rgb: np.ndarray | None = None
    depth: np.ndarray | None = None


def _is_number(value) -> bool:
    """A real number as YAML or Python gives one: not a bool, not a string that looks like one."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _listed(value) -> list | None:
    """``value`` as a list if it is a list-like of items (a list, a tuple, an array), else ``None``."""
    if isinstance(value, str | bytes | Mapping):
        return None
    try:
        return list(value)
    except TypeError:
        return None


def _fraction(value, what: str) -> float:
    x = float(value) if _is_number(value) else float("nan")
    if not (math.isfinite(x) and 0.0 <= x <= 1.0):
        raise ConfigError(f"stub driver: {what} must be a fraction in [0, 1], got {value!r}")
    return x


def _entry(raw, what: str, outcomes: tuple[str, ...], keys: tuple[str, ...]) -> dict:
    """A script entry as a mapping with ``outcome`` (a bare word is ``{outcome: word}``), keys checked."""
    entry = {"outcome": raw} if isinstance(raw, str) else raw
    if not isinstance(entry, Mapping):
        raise ConfigError(f"stub driver: each {what} entry must be one of {', '.join(outcomes)} or a mapping "
                          f"with 'outcome', got {raw!r}")
    entry = dict(entry)
    for key in entry:
        if key not in ("outcome", *keys):
            raise ConfigError(f"stub driver: {what} entry {raw!r} has no key {key!r} "
                              f"(accepted: {', '.join(('outcome', *keys))})")
    outcome = str(entry.get("outcome", "")).lower()
    if outcome not in outcomes:
        kind = "grasp outcome" if what == "outcomes" else f"{what} outcome"
        raise ConfigError(f"stub driver: unknown {kind} {entry.get('outcome')!r}; expected one of: "
                          f"{', '.join(outcomes)}")
    entry["outcome"] = outcome
    if "polls" in entry:
        entry["polls"] = StubDriver._check_polls(entry["polls"], f"{what} entry polls")
    return entry


def grasp_step(raw) -> GraspStep:
    """Parse one grasp-script entry (``"miss"``, ``{outcome: success, gain: 0.2}``, ...)."""
    if isinstance(raw, GraspStep):
        return raw
    e = _entry(raw, "outcomes", OUTCOMES, ("gain", "coverage", "polls"))
    if ("gain" in e or "coverage" in e) and e["outcome"] != "success":
        raise ConfigError(f"stub driver: only a success changes the coverage, got {raw!r}")
    if "gain" in e and "coverage" in e:
        raise ConfigError(f"stub driver: give a grasp's 'gain' or its 'coverage', not both: {raw!r}")
    gain = _fraction(e["gain"], "a grasp's gain") if "gain" in e else None
    cov = _fraction(e["coverage"], "a grasp's coverage") if "coverage" in e else None
    return GraspStep(e["outcome"], gain, cov, e.get("polls"))


def move_step(raw) -> MoveStep:
    """Parse one move-script entry (``"ok"``, ``"timeout"``, ``{outcome: ok, polls: 5}``, ...)."""
    if isinstance(raw, MoveStep):
        return raw
    e = _entry(raw, "moves", MOVE_OUTCOMES, ("polls",))
    return MoveStep(e["outcome"], e.get("polls"))


def view_step(raw, base: str | Path | None = None) -> ViewStep:
    """Parse one head-camera entry: ``"synthetic"``, ``"fault"``, ``"garbage"``, ``{corner: hidden}`` or
    ``{rgb: PATH, depth: PATH}`` (paths relative to ``base``, default the working folder)."""
    if isinstance(raw, ViewStep):
        return raw
    if isinstance(raw, str):
        if raw.lower() not in VIEWS:
            raise ConfigError(f"stub driver: unknown observation {raw!r}; expected one of: {', '.join(VIEWS)}, "
                              "{corner: hidden} or {rgb: PATH, depth: PATH}")
        return ViewStep(raw.lower())
    if not isinstance(raw, Mapping):
        raise ConfigError(f"stub driver: an observation entry must be a word or a mapping, got {raw!r}")
    keys = set(raw)
    if keys == {"corner"}:
        if raw["corner"] != "hidden":
            raise ConfigError(f"stub driver: an observation's 'corner' can only be 'hidden', got {raw['corner']!r}")
        return ViewStep("hidden")
    if "depth" not in keys or not keys <= {"rgb", "depth"}:
        raise ConfigError(f"stub driver: a saved observation is {{depth: PATH}} with an optional rgb: PATH, "
                          f"got keys {sorted(map(str, keys))}")
    root = Path(base) if base is not None else Path()

    def read(what: str, loader):
        path = root / str(raw[what])
        if not path.is_file():
            raise ConfigError(f"stub driver: observation {what} image {path}: no such file")
        try:
            return loader(path)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"stub driver: observation {what} image {path}: {exc}") from None

    depth = read("depth", load_depth)
    rgb = read("rgb", load_rgb) if "rgb" in raw else np.full((*depth.shape, 3), 128, np.uint8)
    if rgb.shape[:2] != depth.shape:
        raise ConfigError(f"stub driver: observation rgb {rgb.shape[1]}x{rgb.shape[0]} and depth "
                          f"{depth.shape[1]}x{depth.shape[0]} differ in size")
    return ViewStep("files", rgb, depth)


class StubDriver(Manipulator):
    """A scripted robot: deterministic outcomes, synthetic images, no physics.

    Parameters (all keyword):

    ``outcomes``
        grasp outcomes, each one of :data:`OUTCOMES` or a mapping (see the
        module docstring), consumed in order by the accepted grasp-pulls; the
        last one then repeats.  Default ``["success"]``.
    ``moves``
        move outcomes, each one of :data:`MOVE_OUTCOMES` or ``{outcome:, polls:}``;
        default ``["ok"]``.
    ``observations``
        the head camera's frames, each one of :data:`VIEWS`, ``{corner: hidden}``
        or ``{rgb: PATH, depth: PATH}``; default ``["synthetic"]``.
    ``action_timeout``
        robot seconds a scripted ``timeout`` action runs before it fails with
        :class:`~bedtask.errors.DriverTimeout` (default 120).
    ``files_base``
        the folder that relative image paths of ``observations`` start from.
    ``grasp_polls`` / ``move_polls``
        how many polls a grasp-pull (default 3) / move (default 2) reports
        ``RUNNING`` before it ends on the next poll (see the module docstring
        for when failures end it).
    ``coverage``
        coverage fraction (0..1) after 0, 1, 2, ... successful grasps; the last
        value repeats.  Default ``[0.6, 0.7, 0.8, 0.9, 1.0]``.
    ``robot_times``
        robot seconds per action, keys ``"move"`` and ``"grasp"`` (defaults 32 and
        18, the HSR's in the paper); time accrues in equal parts per poll.
    ``bed``
        the :class:`~bedtask.types.BedGeometry`.
    ``image_size``
        ``(width, height)`` of both cameras, default ``(640, 480)``, 45° vertical field of view.
    ``fail_observe``
        if true, :meth:`observe` raises :class:`~bedtask.errors.DriverFault`
        (a dead head camera).  A plain attribute: tests may flip it at any time.

    Until :meth:`reset` the robot stands at no side.  Starting a move (other
    than to the current side) puts the robot at no side until the move
    finishes; a cancelled move leaves it at no side.
    """

    name = "stub"
    capabilities = frozenset({SIMULATED_TRUTH, SEEDED_RESET})
    parallel_rollouts = True  # on request: a stub's rollout is quicker than starting a worker
    #: building a stub is cheap: ``bedtask validate`` builds one to check a task file's ``drivers: stub:``
    validate_by_building = True

    def __init__(
        self,
        *,
        outcomes: Sequence[str | Mapping] | None = None,
        moves: Sequence[str | Mapping] | None = None,
        observations: Sequence[str | Mapping] | None = None,
        action_timeout: float = DEFAULT_ACTION_TIMEOUT,
        files_base: str | Path | None = None,
        grasp_polls: int = 3,
        move_polls: int = 2,
        coverage: Sequence[float] | None = None,
        robot_times: Mapping[str, float] | None = None,
        bed: BedGeometry | None = None,
        image_size: tuple[int, int] = (640, 480),
        fail_observe: bool = False,
    ) -> None:
        super().__init__(bed)
        self.outcome_script = self._check_outcomes(outcomes)
        self.move_script = self._check_script(moves, "moves", ["ok"], move_step)
        self.view_script = self._check_script(observations, "observations", ["synthetic"],
                                              lambda raw: view_step(raw, files_base))
        self.action_timeout = self._seconds(action_timeout, "action_timeout")
        self.coverage_script = self._check_coverage(coverage)
        self.grasp_polls = self._check_polls(grasp_polls, "grasp_polls")
        self.move_polls = self._check_polls(move_polls, "move_polls")
        self.robot_times = self._check_times(robot_times)
        self.image_size = self._check_size(image_size)
        if not (isinstance(fail_observe, bool) or (isinstance(fail_observe, numbers.Integral)
                                                   and fail_observe in (0, 1))):
            raise ConfigError(f"stub driver: fail_observe must be true or false, got {fail_observe!r}")
        self.fail_observe = bool(fail_observe)
        w, h = self.image_size
        self.intrinsics = CameraIntrinsics.from_fovy(w, h, CAMERA_FOVY_DEG)
        self._side: Side | None = None
        self._last_side = Side.BOTTOM
        self._robot_time = 0.0
        self._epoch = 0
        self._clear(seed=None)

    # -- parameter checks ---------------------------------------------------
    @staticmethod
    def _check_outcomes(outcomes) -> list:
        """The grasp script: bare words stay words (lower case), mappings become :class:`GraspStep`."""
        raw = ["success"] if outcomes is None else [outcomes] if isinstance(outcomes, str | Mapping) else outcomes
        steps = StubDriver._check_script(raw, "outcomes", ["success"], grasp_step)
        return [step.outcome if isinstance(r, str) else step for r, step in zip(raw, steps, strict=True)]

    @staticmethod
    def _check_script(raw, what: str, default: list, parse) -> list:
        if raw is None:
            return [parse(x) for x in default]
        if isinstance(raw, str | Mapping):
            raw = [raw]
        if not isinstance(raw, list | tuple) or not raw:
            noun = "frame" if what == "observations" else "outcome"
            raise ConfigError(f"stub driver: {what} must list at least one {noun}, got {raw!r}")
        return [parse(x) for x in raw]

    @staticmethod
    def _check_coverage(coverage) -> list[float]:
        if coverage is None:
            return _default_coverage()
        if _is_number(coverage):
            coverage = [coverage]
        given = coverage
        coverage = _listed(coverage)
        if not coverage or not all(_is_number(c) and 0.0 <= c <= 1.0 for c in coverage):
            raise ConfigError(f"stub driver: coverage must be a non-empty list of fractions in [0, 1], "
                              f"got {given!r}")
        return [float(c) for c in coverage]

    @staticmethod
    def _check_polls(n, what: str) -> int:
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError(f"stub driver: {what} must be an integer >= 1, got {n!r}")
        return n

    @staticmethod
    def _check_times(times) -> dict[str, float]:
        out = dict(DEFAULT_ROBOT_TIMES)
        if times is not None and not isinstance(times, Mapping):
            raise ConfigError(f"stub driver: robot_times must be a mapping of action -> seconds "
                              f"({', '.join(out)}), got {times!r}")
        for key, value in (times or {}).items():
            if key not in out:
                raise ConfigError(f"stub driver: unknown robot_times key {key!r}; expected: {', '.join(out)}")
            out[key] = StubDriver._seconds(value, f"robot_times[{key!r}]")
        return out

    @staticmethod
    def _seconds(value, what: str) -> float:
        if not (_is_number(value) and np.isfinite(value) and value > 0):
            raise ConfigError(f"stub driver: {what} must be a positive number of seconds, got {value!r}")
        return float(value)

    @staticmethod
    def _check_size(size) -> tuple[int, int]:
        given, size = size, _listed(size)
        if size is None or len(size) != 2 or \
                not all(_is_number(s) and float(s).is_integer() for s in size):
            raise ConfigError(f"stub driver: image_size must be (width, height) in whole pixels, got {given!r}")
        w, h = (int(s) for s in size)
        if w < 2 or h < 2:
            raise ConfigError(f"stub driver: image_size must be at least 2x2, got {size!r}")
        return w, h

    # -- episode ------------------------------------------------------------
    def _clear(self, seed: int | None) -> None:
        self.seed = seed
        self.calls: list[tuple] = []
        self.outcomes_drawn: list[str] = []
        self.grasps_started = 0
        self.moves_started = 0
        self.cancelled = 0
        self.successes = 0
        self.gripper_closed = False
        self._outcome_index = 0
        self._move_index = 0
        self._view_index = 0
        self._robot_time = 0.0
        self._epoch += 1

    def reset(self, seed: int | None = None, side: Side = Side.BOTTOM) -> None:
        """Restart the scripts, clear :attr:`calls` and the counters, put the robot at ``side``.

        ``seed`` is recorded but changes nothing: the stub is deterministic.
        Actions started before the reset fail with :class:`DriverFault` if polled.
        """
        side = Side.parse(side)
        self._clear(seed)
        self._side = self._last_side = side
        self.calls.append(("reset", seed, side))

    @property
    def side(self) -> Side | None:
        """The side the robot stands at; ``None`` before :meth:`reset` and during a move."""
        return self._side

    @property
    def robot_time(self) -> float:
        """Scripted robot seconds since the last :meth:`reset`."""
        return self._robot_time

    @property
    def coverage(self) -> float:
        """The scripted coverage fraction now (after :attr:`successes` successful grasps)."""
        return self._coverage

    @coverage.setter
    def coverage(self, value: float) -> None:
        self._coverage = _fraction(value, "coverage")

    @property
    def successes(self) -> int:
        """Successful grasp-pulls since the last :meth:`reset`; setting it moves the coverage to
        ``coverage[successes]`` of the script."""
        return self._successes

    @successes.setter
    def successes(self, k: int) -> None:
        self._successes = int(k)
        self._coverage = self.coverage_script[min(self._successes, len(self.coverage_script) - 1)]

    def count(self, kind: str) -> int:
        """How many recorded calls are of ``kind`` (e.g. ``"release"``)."""
        return sum(1 for c in self.calls if c[0] == kind)

    def _next_outcome(self) -> GraspStep:
        step = grasp_step(self.outcome_script[min(self._outcome_index, len(self.outcome_script) - 1)])
        self._outcome_index += 1
        self.outcomes_drawn.append(step.outcome)
        return step

    def _next(self, script: list, counter: str):
        index = getattr(self, counter)
        setattr(self, counter, index + 1)
        return script[min(index, len(script) - 1)]

    def _check_epoch(self, epoch: int, what: str) -> None:
        if epoch != self._epoch:
            raise DriverFault(f"{what} was started before the last reset()")

    # -- actions ------------------------------------------------------------
    def start_move_to_side(self, side: Side) -> ActionHandle:
        """Start driving to ``side``: ``move_polls`` RUNNING polls, then the robot is there.

        Moving to the side the robot already stands at ends on the first poll
        and takes no robot time.  Raises :class:`InvalidTarget` for an unknown side.
        """
        try:
            side = Side.parse(side)
        except ValueError as exc:
            raise InvalidTarget(str(exc)) from None
        already_there = self._side is side
        step = MoveStep("ok") if already_there else self._next(self.move_script, "_move_index")
        if step.outcome == "unreachable":
            raise TargetUnreachable(f"scripted: the base cannot reach the {side.value} side")
        self.calls.append(("move", side))
        self.moves_started += 1
        if not already_there:
            self._side = None
        return ActionHandle("move_to_side", self._move_steps(side, already_there, step, self._epoch),
                            on_cancel=lambda: self._on_cancel("move_to_side", release=False),
                            timeout=self.action_timeout if step.outcome == "timeout" else None)

    def _move_steps(self, side: Side, already_there: bool, step: MoveStep,
                    epoch: int) -> Generator[Step, None, None]:
        if already_there:
            return None
        n, total = step.polls or self.move_polls, self.robot_times["move"]
        if step.outcome == "timeout":
            yield from self._stall("drive", epoch, "move_to_side")
        for k in range(1, n + 1):
            self._check_epoch(epoch, "move_to_side")
            self._robot_time += total / n
            yield "drive", k / n, total * k / n
            if step.outcome == "fault" and k >= max(1, n // 2):
                raise DriverFault("scripted: base controller fault during the move")
        self._check_epoch(epoch, "move_to_side")
        self._side = self._last_side = side
        return None

    def _stall(self, phase: str, epoch: int, what: str) -> Generator[Step, None, None]:
        """An action that never finishes: robot time runs on until the handle's timeout fails it."""
        dt = self.action_timeout / 4
        elapsed = 0.0
        while True:
            self._check_epoch(epoch, what)
            self._robot_time += dt
            elapsed += dt
            yield phase, 0.0, elapsed

    def start_grasp_pull(self, grasp_point, target) -> ActionHandle:
        """Start a grasp at ``grasp_point`` and a pull to ``target`` with the next scripted outcome.

        Both points are checked at once (:class:`InvalidTarget`, then
        :class:`TargetUnreachable` against :meth:`workspace`); a refused call
        draws no outcome.  Cancelling the handle calls :meth:`release`.
        """
        pick = as_point(grasp_point, "grasp point")
        goal = as_point(target, "pull target")
        ws = self.workspace()
        ws.check(pick, "grasp point")
        ws.check(goal, "pull target")
        step = self._next_outcome()
        self.grasps_started += 1
        self.calls.append(("grasp_pull", tuple(pick.tolist()), tuple(goal.tolist())))
        return ActionHandle("grasp_pull", self._grasp_steps(pick, goal, step, self._epoch),
                            on_cancel=lambda: self._on_cancel("grasp_pull", release=True),
                            timeout=self.action_timeout if step.outcome == "timeout" else None)

    def _grasp_steps(self, pick: np.ndarray, goal: np.ndarray, step: GraspStep,
                     epoch: int) -> Generator[Step, None, GraspResult]:
        n, total = step.polls or self.grasp_polls, self.robot_times["grasp"]
        outcome = step.outcome
        wall0 = wall_clock()
        side = self._side
        if outcome == "timeout":
            self.gripper_closed = True
            yield from self._stall("grasp", epoch, "grasp_pull")
        if outcome == "unreachable":
            raise TargetUnreachable(
                f"scripted: no arm motion reaches grasp point {np.round(pick, 3).tolist()} from the "
                f"{side.value if side else 'current'} side")
        fail_after = {"miss": 1, "fault": max(1, n // 2), "slip": max(1, n - 1), "success": n}[outcome]
        for k in range(1, fail_after + 1):
            self._check_epoch(epoch, "grasp_pull")
            self._robot_time += total / n
            if k == 1:
                self.gripper_closed = True
            yield ("grasp" if k == 1 else "pull"), k / n, total * k / n
        self._check_epoch(epoch, "grasp_pull")
        self.gripper_closed = False
        if outcome == "miss":
            raise GraspMissed(f"scripted: the gripper closed on no cloth at {np.round(pick, 3).tolist()}")
        if outcome == "fault":
            raise DriverFault("scripted: arm controller fault during the grasp-pull")
        frac = fail_after / n
        where = pick + frac * (goal - pick)
        if outcome == "slip":
            raise GraspSlipped(
                f"scripted: the cloth slipped after {100 * frac:.0f}% of the pull, at {np.round(where, 3).tolist()}")
        before = self._coverage
        self.successes += 1
        if step.coverage is not None:
            self._coverage = step.coverage
        elif step.gain is not None:
            self._coverage = round(min(1.0, before + step.gain), 6)
        return GraspResult(
            grasp_point=pick.copy(), target=goal.copy(), release_point=goal.copy(),
            pulled=float(np.linalg.norm(goal - pick)), robot_time=total, wall_time=wall_clock() - wall0,
            info={"outcome": outcome, "coverage": self.coverage},
        )

    def _on_cancel(self, action: str, release: bool) -> None:
        self.cancelled += 1
        self.calls.append(("cancel", action))
        if release:
            self.release()

    def release(self) -> None:
        """Open the gripper (recorded as ``("release",)``; idempotent)."""
        self.calls.append(("release",))
        self.gripper_closed = False

    # -- cameras ------------------------------------------------------------
    def head_camera_pose(self, side: Side | None = None) -> Pose:
        """Pose of the head camera at ``side`` (default: the current or, while moving, the last side)."""
        side = Side.parse(side) if side is not None else (self._side or self._last_side)
        eye = np.array([0.0, side.sign * (self.bed.width / 2 + HEAD_CAMERA_BACK), HEAD_CAMERA_HEIGHT])
        return look_at(eye, [0.0, 0.0, self.bed.height])

    def top_camera_pose(self) -> Pose:
        """Pose of the top-down camera: above the bed top's centre, image right = foot (+x), image up = top (+y)."""
        eye = np.array([0.0, 0.0, self.bed.height + TOP_CAMERA_ABOVE])
        return look_at(eye, [0.0, 0.0, self.bed.height], up=(0.0, 1.0, 0.0))

    def blanket_corner(self, side: Side | None = None) -> np.ndarray:
        """The blanket's free corner on ``side`` (default: current or last side), bed frame."""
        side = Side.parse(side) if side is not None else (self._side or self._last_side)
        x = -self.bed.length / 2 + self.coverage * self.bed.length
        return np.array([x, side.sign * self.bed.width / 2, self.bed.height + BLANKET_THICKNESS])

    def _capture(self, view: str, pose: Pose, side: Side | None, step: ViewStep | None = None) -> Observation:
        intrinsics = self.intrinsics
        if step is not None and step.kind == "files":
            rgb, depth = step.rgb, step.depth
            h, w = depth.shape
            if (w, h) != self.image_size:
                intrinsics = CameraIntrinsics.from_fovy(w, h, CAMERA_FOVY_DEG)
        else:
            rgb, depth = _cached_render(self.bed, self.coverage, self.intrinsics, tuple(pose.position.tolist()),
                                        tuple(pose.rotation.ravel().tolist()))
        corner = self.blanket_corner()
        uv, _ = project(corner, intrinsics, pose)
        if step is not None and step.kind in ("hidden", "files"):  # a saved frame: the stub knows no corner in it
            uv = np.array([np.nan, np.nan])
        if step is not None and step.kind == "garbage":
            h, w = depth.shape
            depth = np.full((h // 2, w // 3), np.nan, np.float32)
        return Observation(
            rgb=rgb.copy(), depth=depth.copy(), intrinsics=intrinsics, camera_pose=pose, robot=self.name,
            side=side, timestamp=self._robot_time,
            info={"coverage": self.coverage, "corner_uv": (float(uv[0]), float(uv[1])),
                  "corner_xyz": tuple(corner.tolist()), "camera": view},
        )

    def observe(self) -> Observation:
        """The head camera's next scripted frame from the current side (while moving: from the last side,
        with ``side=None``).  Raises :class:`DriverFault` if ``fail_observe`` is set or the script says
        ``fault``."""
        self.calls.append(("observe",))
        step = self._next(self.view_script, "_view_index")
        if self.fail_observe or step.kind == "fault":
            raise DriverFault("scripted: the head camera returned no frame")
        return self._capture("head", self.head_camera_pose(), self._side, step)

    def observe_top(self) -> Observation:
        """The top-down camera's synthetic RGB-D (``side`` is ``None``; ``fail_observe`` does not apply)."""
        self.calls.append(("observe_top",))
        return self._capture("top", self.top_camera_pose(), None)
