"""The collision check's cost per grasp plan (the approach and the pull, as the driver times and checks them
before anything moves), on each robot's shipped primitives, without ROS.

Run: ``PYTHONPATH=$PWD python benchmarks/bench_collision.py``; prints ms per checked plan and samples checked.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bedtask.errors import UnsafeMotion  # noqa: E402
from bedtask.types import Side  # noqa: E402
from drivers.ros.driver import HSR, Fetch  # noqa: E402
from tests.ros.test_collision import hsr_at_side, offline  # noqa: E402


def main() -> None:
    for cls in (HSR, Fetch):
        d = offline(cls)
        stand = d._grasp_stand(Side.BOTTOM)
        q0 = hsr_at_side(d)[1] if d.base is not None else None
        target = d.bed.side_corners(Side.BOTTOM)[1] + [0.03, -0.03, 0.01]
        ws, spent, unsafe = d.workspace(Side.BOTTOM), [], 0
        for x in np.linspace(-0.4, 0.4, 5):
            for y in (-0.3, -0.2, -0.1):
                plan = d._plan_grasp(ws.check([x, y, d.bed.height + 0.005], "p"), target, stand, q0)
                t0 = time.perf_counter()
                try:
                    d._check_plan(plan)
                except UnsafeMotion:
                    unsafe += 1
                spent.append(time.perf_counter() - t0)
        ms = 1000 * np.array(spent)
        print(f"{cls.robot}: {len(ms)} grasp plans, check {ms.mean():.1f} ms mean, {ms.max():.1f} ms max per plan "
              f"({unsafe} refused)")


if __name__ == "__main__":
    main()
