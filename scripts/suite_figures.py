"""The test suite's figures from the JUnit reports of a timed run (``scripts/time_suite.sh`` makes them):
docs/reference/figures/test_suite.json, which the pages include (``python -m bedtask.reproduce.figures``).

    python scripts/suite_figures.py --full full.xml --fast fast.xml --setup-s 130 --commit abc1234 --out FILE
"""

from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bedtask.reproduce.figures import write_figures  # noqa: E402

COMMAND = "bash scripts/setup.sh --test && .venv/bin/python -m pytest -q -n auto --dist loadfile"
FAST = '.venv/bin/python -m pytest -q -n auto --dist loadfile -m "not slow"'


def test_file(classname: str) -> str:
    """``tests.ros.test_x.TestY`` -> ``tests/ros/test_x.py``."""
    parts = classname.split(".")
    n = next((i + 1 for i, p in enumerate(parts) if p.startswith("test_")), len(parts))
    return "/".join(parts[:n]) + ".py"


def read(path: Path) -> dict:
    """A JUnit report's totals: wall seconds, tests run, failed, skipped, and the seconds per test file."""
    root = ET.parse(path).getroot()
    suites = [root] if root.tag == "testsuite" else list(root.iter("testsuite"))
    per_file: dict[str, float] = defaultdict(float)
    for case in root.iter("testcase"):
        per_file[test_file(case.get("classname", ""))] += float(case.get("time", 0))
    return {"wall_s": sum(float(s.get("time", 0)) for s in suites),
            "tests": sum(int(s.get("tests", 0)) for s in suites),
            "failed": sum(int(s.get("failures", 0)) + int(s.get("errors", 0)) for s in suites),
            "skipped": sum(int(s.get("skipped", 0)) for s in suites),
            "per_file": dict(per_file)}


def duration(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min"


def figures(full: dict, fast: dict, setup_s: float) -> dict[str, dict]:
    def counts(r: dict) -> str:
        extra = [f"{r['failed']} failed" if r["failed"] else "", f"{r['skipped']} skipped" if r["skipped"] else ""]
        return ", ".join([f"{r['tests']} tests", *[e for e in extra if e]])

    slowest = sorted(full["per_file"].items(), key=lambda kv: -kv[1])[:8]
    table = ["", "| run | time on 2 cores | command |", "|---|---|---|",
             f"| the whole suite on a fresh clone, spread over both cores | {counts(full)} in "
             f"{duration(full['wall_s'])}, after {duration(setup_s)} of set-up | `{COMMAND}` |",
             f"| the fast lane (no tests marked `slow`) | {counts(fast)} in {duration(fast['wall_s'])} | `{FAST}` |",
             ""]
    files = ["", "| test file | seconds (summed over its tests, set-up included) |", "|---|---|",
             *[f"| `{name}` | {secs:.0f} |" for name, secs in slowest], ""]
    return {"full": {"text": duration(full["wall_s"]), "seconds": round(full["wall_s"], 1)},
            "full_tests": {"text": str(full["tests"])},
            "fast": {"text": duration(fast["wall_s"]), "seconds": round(fast["wall_s"], 1)},
            "fast_tests": {"text": str(fast["tests"])},
            "setup": {"text": duration(setup_s), "seconds": setup_s},
            "table": {"text": "\n".join(table)},
            "slowest_files": {"text": "\n".join(files)}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", type=Path, required=True, help="JUnit report of the whole suite")
    ap.add_argument("--fast", type=Path, required=True, help="JUnit report of the fast lane")
    ap.add_argument("--setup-s", type=float, required=True, help="seconds scripts/setup.sh --test took")
    ap.add_argument("--commit", required=True, help="the commit that was timed")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    full, fast = read(args.full), read(args.fast)
    meta = {"made_by": f"bash scripts/time_suite.sh (a fresh clone of {args.commit}, 2 cores): `{COMMAND}`, then "
                       f"`{FAST}`"}
    write_figures(args.out, figures(full, fast, args.setup_s), meta)
    print(f"whole suite {duration(full['wall_s'])} ({full['tests']} tests, {full['failed']} failed); fast lane "
          f"{duration(fast['wall_s'])} ({fast['tests']} tests); wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
