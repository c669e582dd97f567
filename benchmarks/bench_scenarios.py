"""Time of one scenario run (`bedtask test`'s work: load the tree, run it on the stub, check every expectation),
for each scenario shipped in trees/scenarios/, median over repeated runs.

    .venv/bin/python benchmarks/bench_scenarios.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from bedtask.testing import run_scenario

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=10, metavar="N", help="runs of each scenario (default 10)")
    args = p.parse_args()
    paths = sorted((ROOT / "trees" / "scenarios").glob("*.yaml"))
    run_scenario(paths[0])  # imports and first-use caches out of the timing
    medians = []
    for path in paths:
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            result = run_scenario(path)
            times.append(time.perf_counter() - t0)
            assert result.passed, result.message
        med = statistics.median(times)
        medians.append(med)
        print(f"{path.stem:32s} {1000 * med:7.1f} ms   ({result.ticks} ticks, min {1000 * min(times):.1f} ms)")
    print(f"{'all ' + str(len(paths)) + ' scenarios':32s} {1000 * sum(medians):7.1f} ms   (sum of the medians)")


if __name__ == "__main__":
    main()
