"""The speed-up of ``bedtask run`` on Ray: the same rollouts in one process, on a local Ray of 2
workers, and on a two-node Ray cluster on this machine (one CPU per node); wall time of the whole command
(Ray's start included), rollouts per minute, speed-up over one process, and whether every run wrote the
same ``results.jsonl``.

    .venv/bin/python benchmarks/bench_workers.py --rollouts 8
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from ray_cluster import cluster_env, two_node_cluster  # noqa: E402

BEDTASK = str(Path(sys.executable).with_name("bedtask"))


def _run(out: Path, args: list[str], rollouts: int, strategy: str, env=None) -> float:
    t0 = time.perf_counter()
    subprocess.run([BEDTASK, "run", str(ROOT / "trees" / "bed_making.yaml"), "--driver", "sim-hsr", "--strategy",
                    strategy, "--rollouts", str(rollouts), "--out", str(out), "--quiet", *args], check=True,
                   stdout=subprocess.DEVNULL, env=env)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rollouts", type=int, default=8)
    ap.add_argument("--strategy", default="analytic")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-workers-"))
    timed = [("one process (--workers 1)", _run(tmp / "w1", ["--workers", "1"], args.rollouts, args.strategy),
              tmp / "w1"),
             ("local Ray, 2 workers (--workers 2)", _run(tmp / "w2", ["--workers", "2"], args.rollouts, args.strategy),
              tmp / "w2")]
    with two_node_cluster(tmp / "cluster") as address:
        timed.append(("two-node cluster on this machine, 1 CPU each (--ray-address)",
                      _run(tmp / "c2", ["--ray-address", address], args.rollouts, args.strategy,
                           env=cluster_env(tmp / "cluster")), tmp / "c2"))
    base = timed[0][1]
    ref = (timed[0][2] / "results.jsonl").read_bytes()
    print(f"{args.rollouts} rollouts, {args.strategy}, sim-hsr; wall time of the whole command")
    print(f"{'how':64s} {'wall':>8s} {'rollouts/min':>13s} {'speed-up':>9s}  same results.jsonl")
    for how, wall, out in timed:
        same = (out / "results.jsonl").read_bytes() == ref
        print(f"{how:64s} {wall:7.1f}s {60 * args.rollouts / wall:13.1f} {base / wall:8.2f}x  {same}")


if __name__ == "__main__":
    main()
