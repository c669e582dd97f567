"""The collision check's cost per grasp plan (the approach and the pull, as the driver times and checks them
before anything moves), on each robot's shipped primitives, without ROS; and the planning of the free-space move
to the pre-grasp (from the tucked arm on the Fetch, as the driver does): how each was found and its cost.

Run: ``PYTHONPATH=$PWD python benchmarks/bench_collision.py``; prints ms per checked plan and per planned route.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bedtask.errors import UnsafeMotion  # noqa: E402
from bedtask.types import Side  # noqa: E402
from bedtask_drivers.ros.driver import HSR, Fetch  # noqa: E402
from tests.ros.test_collision import hsr_at_side, offline  # noqa: E402


def main() -> None:
    for cls in (HSR, Fetch):
        d = offline(cls)
        stand = d._grasp_stand(Side.BOTTOM)
        q0 = hsr_at_side(d)[1] if d.base is not None else None
        tucked = None if q0 else {k: v for k, v in d.facts.observe_posture.items() if k in d.iface.arm_joints}
        target = d.bed.side_corners(Side.BOTTOM)[1] + [0.03, -0.03, 0.01]
        ws, spent, unsafe, routes = d.workspace(Side.BOTTOM), [], 0, Counter()
        planning = []
        for x in np.linspace(-0.4, 0.4, 5):
            for y in (-0.3, -0.2, -0.1, 0.0):
                t0 = time.perf_counter()
                try:
                    plan = d._plan_grasp(ws.check([x, y, d.bed.height + 0.005], "p"), target, stand, q0, tucked)
                    routes[d.planner.last] += 1
                except UnsafeMotion:
                    routes["none found"] += 1
                    continue
                finally:
                    planning.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                try:
                    d._check_plan(plan)
                except UnsafeMotion:
                    unsafe += 1
                spent.append(time.perf_counter() - t0)
        ms = 1000 * np.array(spent)
        pl = 1000 * np.array(planning)
        print(f"{cls.robot}: {len(ms)} grasp plans, check {ms.mean():.1f} ms mean, {ms.max():.1f} ms max per plan "
              f"({unsafe} refused); planning (IK and the free-space route) {pl.mean():.0f} ms mean, {pl.max():.0f} ms "
              f"max; routes: {dict(routes)}")


if __name__ == "__main__":
    main()
