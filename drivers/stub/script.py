"""The stub's scripts: what each grasp-pull, move and head-camera frame does (:class:`GraspStep`,
:class:`MoveStep`, :class:`ViewStep` and their parsers), and the checks of the stub's parameters, each a
one-line :class:`~bedtask.errors.ConfigError` naming the parameter."""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bedtask.errors import ConfigError
from bedtask.imageio import load_depth, load_rgb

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


def default_coverage() -> list[float]:
    """The default coverage script: 0.6 before any success, 0.1 more per success, up to 1.0."""
    return [round(min(1.0, 0.6 + 0.1 * k), 6) for k in range(5)]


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


def fraction(value, what: str) -> float:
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
        entry["polls"] = check_polls(entry["polls"], f"{what} entry polls")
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
    gain = fraction(e["gain"], "a grasp's gain") if "gain" in e else None
    cov = fraction(e["coverage"], "a grasp's coverage") if "coverage" in e else None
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



def check_outcomes(outcomes) -> list:
    """The grasp script: bare words stay words (lower case), mappings become :class:`GraspStep`."""
    raw = ["success"] if outcomes is None else [outcomes] if isinstance(outcomes, str | Mapping) else outcomes
    steps = check_script(raw, "outcomes", ["success"], grasp_step)
    return [step.outcome if isinstance(r, str) else step for r, step in zip(raw, steps, strict=True)]


def check_script(raw, what: str, default: list, parse) -> list:
    """A script (``what``: outcomes, moves, observations) as its parsed entries: ``default`` when ``None``, a
    single entry as a list of one; an empty or non-list script is refused."""
    if raw is None:
        return [parse(x) for x in default]
    if isinstance(raw, str | Mapping):
        raw = [raw]
    if not isinstance(raw, list | tuple) or not raw:
        noun = "frame" if what == "observations" else "outcome"
        raise ConfigError(f"stub driver: {what} must list at least one {noun}, got {raw!r}")
    return [parse(x) for x in raw]


def check_coverage(coverage) -> list[float]:
    """The coverage script: a fraction or a non-empty list of them (default :func:`default_coverage`)."""
    if coverage is None:
        return default_coverage()
    if _is_number(coverage):
        coverage = [coverage]
    given = coverage
    coverage = _listed(coverage)
    if not coverage or not all(_is_number(c) and 0.0 <= c <= 1.0 for c in coverage):
        raise ConfigError(f"stub driver: coverage must be a non-empty list of fractions in [0, 1], "
                          f"got {given!r}")
    return [float(c) for c in coverage]


def check_polls(n, what: str) -> int:
    """``n`` polls, an integer >= 1 (``what`` names the parameter in the error)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"stub driver: {what} must be an integer >= 1, got {n!r}")
    return n


def check_times(times) -> dict[str, float]:
    """Robot seconds per action (``move``, ``grasp``) over :data:`DEFAULT_ROBOT_TIMES`."""
    out = dict(DEFAULT_ROBOT_TIMES)
    if times is not None and not isinstance(times, Mapping):
        raise ConfigError(f"stub driver: robot_times must be a mapping of action -> seconds "
                          f"({', '.join(out)}), got {times!r}")
    for key, value in (times or {}).items():
        if key not in out:
            raise ConfigError(f"stub driver: unknown robot_times key {key!r}; expected: {', '.join(out)}")
        out[key] = check_seconds(value, f"robot_times[{key!r}]")
    return out


def check_seconds(value, what: str) -> float:
    """``value`` as a positive, finite number of seconds."""
    if not (_is_number(value) and np.isfinite(value) and value > 0):
        raise ConfigError(f"stub driver: {what} must be a positive number of seconds, got {value!r}")
    return float(value)


def check_size(size) -> tuple[int, int]:
    """The cameras' ``(width, height)``: whole pixels, at least 2x2."""
    given, size = size, _listed(size)
    if size is None or len(size) != 2 or \
            not all(_is_number(s) and float(s).is_integer() for s in size):
        raise ConfigError(f"stub driver: image_size must be (width, height) in whole pixels, got {given!r}")
    w, h = (int(s) for s in size)
    if w < 2 or h < 2:
        raise ConfigError(f"stub driver: image_size must be at least 2x2, got {size!r}")
    return w, h
