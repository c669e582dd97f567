"""Pixel error of the pick-point strategies against the simulator's nearest free blanket corner.

For seeded tosses on the simulated HSR and Fetch (alternating sides), every
strategy is asked for a pick point on the first head observation, and its L2
distance in pixels (640x480) to the true nearest free corner
(``obs.info["truth"]``, the paper's label) is measured — the measure of the
paper's Section IV (its Harris detector: no corner in 10 % of images, 175 px
otherwise; its network ~30 px).  The highest point is not meant to be a corner
detector; its error says how far from the corner it grasps.

Usage: ``python experiments/pickpoint_error.py [--seeds 10] [--strategies analytic harris random]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from bedtask.pickpoints import make_strategy  # noqa: E402
from bedtask.types import Side  # noqa: E402
from bedtask_drivers.sim import SimFetch, SimHSR  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="tosses per robot (default 10)")
    ap.add_argument("--strategies", nargs="+", default=["analytic", "harris", "random"])
    args = ap.parse_args()
    strategies = {name: make_strategy(name) for name in args.strategies}
    rows = []
    t0 = time.perf_counter()
    for robot_cls in (SimHSR, SimFetch):
        robot = robot_cls()
        errors: dict[str, list[float]] = {n: [] for n in strategies}
        none: dict[str, int] = {n: 0 for n in strategies}
        for seed in range(args.seeds):
            side = Side.BOTTOM if seed % 2 == 0 else Side.TOP
            robot.reset(seed=seed, side=side)
            obs = robot.observe()
            truth = obs.info["truth"]
            cu, cv = truth["uv"][truth["nearest"]]
            for name, strategy in strategies.items():
                strategy.reset(seed)
                r = strategy.select(obs, side)
                if r.ok:
                    errors[name].append(float(np.hypot(r.point.u - cu, r.point.v - cv)))
                else:
                    none[name] += 1
        robot.close()
        for name in strategies:
            e = errors[name]
            rows.append((robot.name, name, len(e) + none[name], none[name],
                         statistics.mean(e) if e else float("nan"), statistics.median(e) if e else float("nan"),
                         sum(x < 30 for x in e)))
    print("| robot | strategy | images | no point | mean px | median px | within 30 px |")
    print("|---|---|---|---|---|---|---|")
    for robot, name, n, nn, mean, med, close in rows:
        print(f"| {robot} | {name} | {n} | {nn} | {mean:.0f} | {med:.0f} | {close} |")
    print(f"\n({time.perf_counter() - t0:.0f} s wall; seeds 0..{args.seeds - 1}, even seeds bottom side, odd top)")


if __name__ == "__main__":
    main()
