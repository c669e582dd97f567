"""The output files: :class:`LineFile` (whole JSON lines appended), reading JSON-lines files back
(:func:`read_results`; :func:`read_run`, a run folder's rows checked against its ``run.json``), and the output
folder made ready for a run (``--resume``, ``--overwrite``): one that holds anything but a run's own files is
refused, and the run locks it (:class:`~bedtask.fileio.FolderLock`)."""

from __future__ import annotations

import errno
import json
import os
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError
from ..fileio import LOCK, FolderLock, OutputError, write_atomic
from ..fileio import why as _why
from .options import config_mismatch
from .records import is_int, record_problem

if TYPE_CHECKING:
    from .progress import Progress

#: What ``existing=`` may say about an output folder that already holds results.
EXISTING = ("refuse", "resume", "overwrite")

#: The files a run writes into its folder, besides ``images/`` and the lock file.
RUN_FILES = ("run.json", "results.jsonl", "ticks.jsonl", "timing.jsonl", "summary.md")
#: The images a run writes into ``images/`` (:class:`bedtask.media.ImageSink`, prefixed per rollout ``r000``).
_IMAGE = re.compile(r"r\d{3,}_[^/]+\.png")
#: The temporary file of a run file that a kill left (:func:`bedtask.fileio.write_atomic`).
_TEMP = re.compile(r"\.(" + "|".join(re.escape(f) for f in RUN_FILES) + r")\.\d+\.tmp")
#: What makes a folder another command's: its file -> what the folder is.
_OTHERS = {"manifest.csv": "a dataset", "meta.json": "a dataset", "plan.json": "a reproduction"}
_ONLY = "bedtask run writes only into an empty folder or a run folder of its own"


@dataclass(frozen=True)
class RunFiles:
    """The files of the run folder ``out`` (:data:`RUN_FILES`): the resolved options (``run``), the rows
    (``results``), the tick log (``ticks``), the wall times (``timing``) and the summary table (``summary``)."""

    out: Path

    @property
    def run(self) -> Path:
        return self.out / "run.json"

    @property
    def results(self) -> Path:
        return self.out / "results.jsonl"

    @property
    def ticks(self) -> Path:
        return self.out / "ticks.jsonl"

    @property
    def timing(self) -> Path:
        return self.out / "timing.jsonl"

    @property
    def summary(self) -> Path:
        return self.out / "summary.md"

    def as_dict(self) -> dict[str, Path]:
        """``{"run": ..., "results": ..., "ticks": ..., "timing": ..., "summary": ...}`` (:attr:`RunResult.files`)."""
        return {key: getattr(self, key) for key in ("run", "results", "ticks", "timing", "summary")}


class LineFile:
    """A JSON-lines file appended to whole lines at a time.

    Each line is one ``os.write`` of the whole encoded line (so a killed
    process leaves no half line); a write that fails or comes up short (a
    full disk) is cut back off to the last whole line and raises
    :class:`OutputError`.  ``sync`` makes a line durable (``fsync``) before
    :meth:`write` returns.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {_why(exc)}") from None
        self.size = os.fstat(self.fd).st_size

    def write(self, obj: Any, sync: bool = False) -> None:
        data = (json.dumps(obj) + "\n").encode("utf-8")
        try:
            n = os.write(self.fd, data)
            if n != len(data):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            if sync:
                os.fsync(self.fd)
        except OSError as exc:
            try:
                os.ftruncate(self.fd, self.size)
            except OSError:
                pass
            raise OutputError(f"cannot write {self.path}: {_why(exc)}") from None
        self.size += n

    def sync(self) -> None:
        try:
            os.fsync(self.fd)
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {_why(exc)}") from None

    def close(self) -> None:
        if self.fd >= 0:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = -1


@dataclass
class JsonLine:
    """One line of a JSON-lines file: its number, byte span and value (``error`` if it is not JSON)."""

    ln: int
    start: int
    end: int  # past its newline (or the end of the file)
    value: Any = None
    error: str | None = None
    terminated: bool = True


def read_jsonl(p: Path, what: str) -> list[JsonLine]:
    """The non-blank lines of JSON-lines file ``p``, each parsed or with the reason it is not a JSON line."""
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read {what}: {_why(exc)}") from None
    out, pos, ln = [], 0, 0
    while pos < len(data):
        ln += 1
        nl = data.find(b"\n", pos)
        end = len(data) if nl < 0 else nl + 1
        raw = data[pos:end]
        if raw.strip():
            line = JsonLine(ln, pos, end, terminated=nl >= 0)
            try:
                line.value = json.loads(raw.decode("utf-8"))
            except UnicodeDecodeError:
                line.error = "not UTF-8 text"
            except json.JSONDecodeError:
                line.error = "not a JSON line"
            out.append(line)
        pos = end
    return out


def torn_last(lines: list[JsonLine]) -> JsonLine | None:
    """The last line if a crash tore it (not UTF-8 or not JSON), else ``None``."""
    if lines and lines[-1].error is not None:
        return lines[-1]
    return None


def note(warn: Callable[[str], None] | None, text: str) -> None:
    """Give ``text`` to ``warn``, or print it as ``note: text`` on stderr when ``warn`` is ``None``."""
    if warn is None:
        print(f"note: {text}", file=sys.stderr)
    else:
        warn(text)



def _scan_results(p: Path, warn: Callable[[str], None] | None = None) -> tuple[list[dict], list[JsonLine]]:
    """The records of results file ``p`` and their lines; a torn last line is reported and skipped, any other
    bad line is a ConfigError naming it."""
    lines = read_jsonl(p, "results")
    torn = torn_last(lines)
    if torn is not None:
        lines = lines[:-1]
        note(warn, f"{p}:{torn.ln}: a torn last line (a crash mid-write?) skipped")
    for line in lines:
        if line.error is not None:
            raise ConfigError(f"{p}:{line.ln}: {line.error} (is this a bedtask results file?)")
        problem = record_problem(line.value)
        if problem is not None:
            raise ConfigError(f"{p}:{line.ln}: not a rollout record: {problem}")
    return [ln.value for ln in lines], lines


def results_path(path: str | Path) -> Path:
    """The ``results.jsonl`` of run folder ``path``, or ``path`` itself."""
    p = Path(path)
    return p / "results.jsonl" if p.is_dir() else p


def read_results(path: str | Path, warn: Callable[[str], None] | None = None) -> list[dict]:
    """The rollout records of a ``results.jsonl`` (or of the one in run folder ``path``).

    A torn last line (a crash in mid-write) is reported to ``warn`` (default: stderr) and skipped; a line
    elsewhere that is not UTF-8 JSON, or not a rollout record, is a ConfigError naming it (``file:line``).
    """
    p = results_path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such results file")
    return _scan_results(p, warn)[0]


def read_run(path: str | Path, warn: Callable[[str], None] | None = None, *, rollouts: int | None = None,
             seed: int | None = None) -> list[dict]:
    """The rollout records of run folder ``path`` (or of results file ``path``), checked as ``--resume`` checks
    them: every line a rollout record (a torn last line is reported to ``warn`` and skipped), and each row one
    of the run's rollouts ``0 .. rollouts - 1`` with the seed ``seed + rollout``, each rollout once.

    ``rollouts`` and ``seed`` come from the folder's ``run.json``; ``rollouts=`` and ``seed=`` stand in for
    a folder without one (else only the rows themselves are checked: each rollout once, all from one first
    seed).  Any other line is a :class:`ConfigError`, one line: ``file:line: why``."""
    p = results_path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such results file")
    cfg = p.with_name("run.json")
    if cfg.is_file():
        old = _read_run_json(cfg)
        rollouts, seed = old.get("rollouts"), old.get("seed")
        if not is_int(rollouts) or not is_int(seed):
            raise ConfigError(f"{cfg}: not a bedtask run's configuration (no integer 'rollouts' and 'seed')")
    return _scan_run(p, rollouts, seed, warn)[0]


def _read_run_json(path: Path) -> dict:
    """A run's ``run.json``; :class:`ConfigError` naming it when it is not a JSON object."""
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(old, dict):
            raise ValueError("not a JSON object")
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot be read as a run's configuration ({str(exc).splitlines()[0]})") from None
    return old


def _scan_run(p: Path, rollouts: int | None, seed: int | None,
              warn: Callable[[str], None] | None) -> tuple[list[dict], list[JsonLine]]:
    """:func:`_scan_results`, then each row checked against the run (see :func:`read_run`)."""
    records, lines = _scan_results(p, warn)
    first: dict[int, int] = {}
    for rec, line in zip(records, lines, strict=True):
        r, s = rec["rollout"], rec["seed"]
        if seed is None:  # nothing to go by but the rows: the first one's
            seed = s - r
        if r < 0 or (rollouts is not None and r >= rollouts):
            why = f"the run has rollouts 0..{rollouts - 1}" if rollouts is not None else "a negative rollout"
        elif s != seed + r:
            why = f"its seed would be {seed + r} (seeds from {seed})"
        elif r in first:
            why = f"it is recorded twice (first on line {first[r]})"
        else:
            first[r] = line.ln
            continue
        raise ConfigError(f"{p}:{line.ln}: rollout {r} with seed {s} does not belong to the run: {why}")
    return records, lines


def _is_run_json(path: Path) -> bool:
    """Whether ``path`` is a ``run.json`` that bedtask wrote."""
    try:
        return "bedtask_version" in _read_run_json(path)
    except ConfigError:
        return False


def _names(names: list[str], most: int = 5) -> str:
    return ", ".join(names[:most]) + (f" and {len(names) - most} more" if len(names) > most else "")


def check_folder(out: Path) -> None:
    """Refuse, in one :class:`ConfigError`, an output folder that holds anything but what a run writes: a
    dataset (``manifest.csv``, ``meta.json``), a reproduction (``plan.json``), or files that no run wrote.  A
    run's files are those of :data:`RUN_FILES` beside a ``run.json`` bedtask wrote, the images it writes
    (``images/r000_NAME.png``), its lock file and temporary files; an empty folder passes."""
    try:
        names = sorted(os.listdir(out))
    except OSError as exc:
        raise ConfigError(f"cannot read output folder {out}: {_why(exc)}") from None
    others = [n for n in names if n in _OTHERS]
    if others:
        what = " and ".join(dict.fromkeys(_OTHERS[n] for n in others))
        raise ConfigError(f"{out} holds {what} ({', '.join(others)}), not a run: choose another --out ({_ONLY})")
    is_run = "run.json" in names and _is_run_json(out / "run.json")
    unknown = []
    for name in names:
        p = out / name
        if name == LOCK or _TEMP.fullmatch(name) or (is_run and name in RUN_FILES and p.is_file()):
            continue
        if name == "images" and p.is_dir() and not p.is_symlink():
            try:
                inner = sorted(os.listdir(p))
            except OSError as exc:
                raise ConfigError(f"cannot read {p}: {_why(exc)}") from None
            unknown += [f"images/{m}" for m in inner
                        if not (is_run and _IMAGE.fullmatch(m) and (p / m).is_file() and not (p / m).is_symlink())]
            continue
        unknown.append(name + ("/" if p.is_dir() else ""))
    if unknown:
        raise ConfigError(f"{out} holds files that no bedtask run wrote ({_names(unknown)}): move them or choose "
                          f"another --out ({_ONLY})")


def lock_folder(out: Path) -> FolderLock:
    """The lock of run folder ``out`` (made if need be), for the whole run: another writer (a process, or
    another run in this one) is refused in one line naming the holder."""
    return FolderLock(out, "run folder", reentrant=False).acquire()



@dataclass
class Prior:
    """What an output folder already holds that the run keeps, and what must change in it when the run
    starts (nothing is deleted or cut before the driver, the strategy and the tree are all set up)."""

    records: list[dict] = field(default_factory=list)
    started: str | None = None
    resumes: list[str] = field(default_factory=list)
    #: a new run (--overwrite, or a folder without results): the old results, tick log, summary and images go
    fresh: bool = True
    #: --resume: cut results.jsonl back to this many bytes (a torn last line), ending it with a newline
    results_size: int | None = None
    terminate: bool = False
    #: --resume: the rollouts whose tick-log sections stay
    ticks_kept: set[int] = field(default_factory=set)
    #: --resume: the timing rows of the rollouts kept
    timing: list[dict] = field(default_factory=list)


def prepare_out(files: RunFiles, config: dict, existing: str, progress: Progress) -> Prior:
    """Check ``existing`` against what the run folder ``files.out`` holds; with ``resume``, keep the whole rollouts
    of a run of the same configuration (a torn last results line is cut off, the tick log is cut back to those
    rollouts); what the run keeps and what must change when it starts."""
    out = files.out
    if existing not in EXISTING:
        raise ValueError(f"existing must be one of {EXISTING}, got {existing!r}")
    check_folder(out)
    res = files.results
    has_results = res.is_file() and res.stat().st_size > 0
    if existing == "refuse" and has_results:
        raise ConfigError(f"{out} already holds the results of a run: add --resume to continue it, or "
                          "--overwrite to delete them and start again")
    if existing != "resume" or not has_results:  # a new run: nothing finished is deleted unless asked
        return Prior()
    old = _read_run_json(files.run)
    why = config_mismatch(old, config)
    if why is not None:
        raise ConfigError(f"--resume: {out} holds a run of another configuration: {why}; resume with the same "
                          "options, or start again with --overwrite")
    records, lines = _scan_run(res, config["rollouts"], config["seed"], warn=progress.message)
    seen = {rec["rollout"] for rec in records}
    good = lines[-1].end if lines else 0
    return Prior(records, old.get("started"), list(old.get("resumed") or []), fresh=False, results_size=good,
                  terminate=bool(lines) and not lines[-1].terminated, ticks_kept=seen,
                  timing=_timing_rows(files.timing, seen))


def _timing_rows(path: Path, done: set[int]) -> list[dict]:
    """The ``timing.jsonl`` rows of the rollouts in ``done`` (the first of each; torn or foreign lines skipped)."""
    if not path.is_file():
        return []
    rows, have = [], set()
    for line in read_jsonl(path, "the timing rows"):
        rec = line.value if line.error is None else None
        if isinstance(rec, dict) and rec.get("rollout") in done and rec["rollout"] not in have:
            rows.append(rec)
            have.add(rec["rollout"])
    return rows


def read_timing(path: str | Path) -> list[dict]:
    """The ``timing.jsonl`` rows of run folder ``path`` (or of the one beside results file ``path``); ``[]``
    if it has none (a run made before wall times moved out of ``results.jsonl``)."""
    p = Path(path)
    p = p / "timing.jsonl" if p.is_dir() else p.with_name("timing.jsonl")
    rows = [ln.value for ln in read_jsonl(p, "the timing rows") if ln.error is None] if p.is_file() else []
    return [r for r in rows if isinstance(r, dict) and is_int(r.get("rollout"))]


def start_out(files: RunFiles, prior: Prior) -> None:
    """Make the run folder what the run starts from (see :class:`Prior`): called once everything is set up."""
    out, res = files.out, files.results
    try:
        if prior.fresh:  # only what a run wrote (check_folder refused anything else)
            for path in (files.results, files.ticks, files.timing, files.summary):
                path.unlink(missing_ok=True)
            images = out / "images"
            if images.is_dir() and not images.is_symlink():
                for p in images.iterdir():
                    if _IMAGE.fullmatch(p.name) and p.is_file() and not p.is_symlink():
                        p.unlink()
                if not any(images.iterdir()):
                    images.rmdir()
            return
        if res.stat().st_size != prior.results_size:
            os.truncate(res, prior.results_size)  # the torn last line
        if prior.terminate:
            with res.open("ab") as fh:
                fh.write(b"\n")
    except OSError as exc:
        raise OutputError(f"cannot prepare {out}: {_why(exc)}") from None
    _keep_ticks(files.ticks, prior.ticks_kept)
    write_atomic(files.timing, "".join(json.dumps(t) + "\n" for t in prior.timing))


def sort_outputs(files: RunFiles) -> None:
    """Put ``results.jsonl``, ``timing.jsonl`` and the tick log's rollout sections in rollout order, if they are
    not (rollouts that finished out of order before an interruption, then a resumed run): the same bytes as
    a run that was never interrupted.  Nothing is rewritten when they are in order already."""
    for key, p in (("results", files.results), ("timing", files.timing)):
        if not p.is_file():
            continue
        data = p.read_bytes()
        lines = [ln for ln in read_jsonl(p, key) if ln.error is None and isinstance(ln.value, dict)]
        order = [ln.value.get("rollout") for ln in lines]
        if all(isinstance(r, int) for r in order) and order != sorted(order):
            raw = sorted((data[ln.start:ln.end].rstrip(b"\n") + b"\n" for ln in lines),
                         key=lambda b: json.loads(b)["rollout"])
            write_atomic(p, b"".join(raw).decode("utf-8"))
    _sort_ticks(files.ticks)


def _sort_ticks(path: Path) -> None:
    if not path.is_file():
        return
    data = path.read_bytes()
    sections: list[tuple[int, bytes]] = []
    for line in read_jsonl(path, "the tick log"):
        raw = data[line.start:line.end].rstrip(b"\n") + b"\n"
        rec = line.value if line.error is None else None
        if isinstance(rec, dict) and rec.get("event") == "rollout" and is_int(rec.get("rollout")):
            sections.append((rec["rollout"], raw))
        elif sections:
            sections[-1] = (sections[-1][0], sections[-1][1] + raw)
    order = [r for r, _ in sections]
    if order != sorted(order):
        write_atomic(path, b"".join(b for _, b in sorted(sections, key=lambda s: s[0])).decode("utf-8"))


def _keep_ticks(path: Path, done: set[int]) -> None:
    """Cut the tick log back to the sections of the rollouts in ``done`` that ended (each once)."""
    if not path.is_file():
        return
    lines = read_jsonl(path, "the tick log")
    data = path.read_bytes()
    kept: list[bytes] = []
    section: list[bytes] | None = None
    current, have = None, set()
    for line in lines:
        rec = line.value if line.error is None else None
        if not isinstance(rec, dict):
            continue
        raw = data[line.start:line.end]
        raw = raw if raw.endswith(b"\n") else raw + b"\n"
        if rec.get("event") == "rollout":
            current = rec.get("rollout")
            section = [raw] if current in done and current not in have else None
        elif section is not None:
            section.append(raw)
            if rec.get("event") == "end":
                if rec.get("status") != "interrupted":
                    kept += section
                    have.add(current)
                section = None
    text = b"".join(kept).decode("utf-8")
    write_atomic(path, text)
