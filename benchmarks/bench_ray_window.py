"""A huge run on a local Ray, stopped with Ctrl-C: ``bedtask run TREE --driver stub --rollouts 1000000
--workers 2`` as a subprocess.  Prints the time to its first row (beside the same run in this process,
``--workers 1``), the memory of its process tree (the sum of the resident sizes of bedtask, its Ray and
their workers; shared pages such as Ray's object store and the libraries count once per process; the
proportional size beside it splits them) sampled every second over
the first ``--seconds``, then sends SIGINT to its process group (Ctrl-C in a terminal) and prints how long it
took to end, whether every row in results.jsonl is whole, once and in rollout order, and whether anything
of its Ray was left running or on disk.

    .venv/bin/python benchmarks/bench_ray_window.py                 # 90 s of samples
    .venv/bin/python benchmarks/bench_ray_window.py --seconds 10 --rollouts 1000   # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEDTASK = str(Path(sys.executable).with_name("bedtask"))


def _procs() -> dict[int, int]:
    """Every process's parent."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                parent[int(d)] = int(Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    return parent


def _tree(pid: int) -> set[int]:
    """``pid`` and every process below it."""
    parent = _procs()
    found, todo = {pid}, [pid]
    while todo:
        p = todo.pop()
        for c, pp in parent.items():
            if pp == p and c not in found:
                found.add(c)
                todo.append(c)
    return found


def _mem_mb(pids: set[int], file: str, key: str) -> float:
    total = 0
    for pid in pids:
        try:
            for line in Path(f"/proc/{pid}/{file}").read_text().splitlines():
                if line.startswith(key):
                    total += int(line.split()[1])
        except OSError:
            continue
    return total / 1024


def _rss_mb(pids: set[int]) -> float:
    """The sum of the processes' resident sizes (a shared page counts in every process that maps it)."""
    return _mem_mb(pids, "status", "VmRSS:")


def _pss_mb(pids: set[int]) -> float:
    """The sum of their proportional sizes (a shared page split between the processes that map it)."""
    return _mem_mb(pids, "smaps_rollup", "Pss:")


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def _rows(results: Path) -> int:
    try:
        return results.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def _start(tree: Path, out: Path, rollouts: int, workers: int, temp: Path) -> subprocess.Popen:
    return subprocess.Popen([BEDTASK, "run", str(tree), "--driver", "stub", "--rollouts", str(rollouts),
                             "--workers", str(workers), "--out", str(out), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
                            env={**os.environ, "RAY_TMPDIR": str(temp),
                                 "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})


def _first_row(p: subprocess.Popen, results: Path, t0: float, timeout: float = 300) -> float | None:
    while time.perf_counter() - t0 < timeout and p.poll() is None:
        if _rows(results):
            return time.perf_counter() - t0
        time.sleep(0.02)
    return None


def _interrupt(p: subprocess.Popen, timeout: float = 120) -> tuple[float, int | None]:
    t0 = time.perf_counter()
    os.killpg(p.pid, signal.SIGINT)
    try:
        p.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        return time.perf_counter() - t0, None
    return time.perf_counter() - t0, p.returncode


def _check_rows(results: Path) -> str:
    data = results.read_bytes()
    lines = data.split(b"\n")
    whole = data.endswith(b"\n")
    rollouts = []
    for line in lines[:-1]:
        try:
            rollouts.append(json.loads(line)["rollout"])
        except (ValueError, KeyError):
            whole = False
    once_in_order = rollouts == sorted(set(rollouts))
    gaps = (rollouts[-1] + 1 - len(rollouts)) if rollouts else 0
    return (f"{len(rollouts)} rows, every one whole: {whole}; each once and in rollout order: {once_in_order}; "
            f"rollouts 0..{rollouts[-1] if rollouts else '-'} ({gaps} not finished in between)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", default=str(ROOT / "trees" / "bed_making.yaml"))
    ap.add_argument("--rollouts", type=int, default=1_000_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=90, help="how long memory is sampled before Ctrl-C")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-window-"))
    temp = Path(tempfile.mkdtemp(prefix="bw", dir="/tmp"))  # short: Ray's socket paths live under it
    try:
        # the same run in this process, to its first row
        t0 = time.perf_counter()
        p = _start(Path(args.tree), tmp / "here", args.rollouts, 1, temp)
        here = _first_row(p, tmp / "here" / "results.jsonl", t0)
        _interrupt(p)

        t0 = time.perf_counter()
        p = _start(Path(args.tree), tmp / "ray", args.rollouts, args.workers, temp)
        results = tmp / "ray" / "results.jsonl"
        first = _first_row(p, results, t0)
        print(f"bedtask run {Path(args.tree).name} --driver stub --rollouts {args.rollouts} --workers {args.workers}")
        print(f"first row: {first:.1f} s after the start on {args.workers} Ray workers; "
              f"{here:.1f} s in one process (--workers 1)" if first is not None and here is not None
              else f"first row: none (on Ray: {first}, in one process: {here})")
        samples, seen = [], set()
        while time.perf_counter() - t0 < args.seconds and p.poll() is None:
            pids = _tree(p.pid)
            seen |= pids
            samples.append((time.perf_counter() - t0, _rss_mb(pids), _rows(results), len(pids), _pss_mb(pids)))
            time.sleep(1.0)
        print(f"{'t (s)':>6s} {'RSS of the tree (MB)':>21s} {'PSS (MB)':>9s} {'rows':>8s} {'processes':>10s}")
        shown = -10.0
        for t, rss, rows, n, pss in samples:
            if t - shown >= 10 or (t, rss, rows, n, pss) == samples[-1]:
                print(f"{t:6.0f} {rss:21.0f} {pss:9.0f} {rows:8d} {n:10d}")
                shown = t
        later = [rss for t, rss, *_ in samples if t >= 60]
        if later:
            at60 = later[0]
            peak = max(s[1] for s in samples)
            rows = [r for t, _rss, r, *_ in samples if t >= 60]
            per_row = (max(later) - at60) * 1024 / max(1, rows[-1] - rows[0])
            print(f"RSS after the first minute: {min(later):.0f} to {max(later):.0f} MB (at 60 s {at60:.0f} MB, "
                  f"growth {max(later) - at60:+.0f} MB, {per_row:.0f} KB per row written); peak {peak:.0f} MB")
        else:
            print(f"peak {max((s[1] for s in samples), default=0):.0f} MB (sampled for less than a minute)")
        rows_before = _rows(results)
        took, rc = _interrupt(p)
        err = p.stderr.read().decode(errors="replace").strip().splitlines()
        print(f"Ctrl-C (SIGINT to the process group) with {rows_before} rows written: ended in {took:.1f} s, "
              f"exit status {rc}; its last line: {err[-1] if err else '-'}")
        print(_check_rows(results))
        time.sleep(3)
        left = [pid for pid in seen if pid != p.pid and _alive(pid)]
        print(f"3 s later: {len(left)} of its {len(seen)} processes still running; "
              f"its Ray's session folders left: {len(os.listdir(temp))}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(temp, ignore_errors=True)


if __name__ == "__main__":
    main()
