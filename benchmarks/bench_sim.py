"""Speed of the simulated world on this machine, on one core.

Prints wall seconds per toss, per grasp-pull and milliseconds per observation
for the simulated HSR and Fetch; the figures go in ``docs/performance.md``.
Targets (issue 2): a grasp-pull in at most 1.5 s wall, an observation in at most 50 ms.

Usage: ``python benchmarks/bench_sim.py [--seeds 8]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from bedtask import DriverError, wait  # noqa: E402
from bedtask_drivers.sim import GraspModel, SimFetch, SimHSR  # noqa: E402


def stats(xs: list[float], scale: float = 1.0, unit: str = "s") -> str:
    xs = [x * scale for x in xs]
    return (f"mean {statistics.mean(xs):7.3f} {unit}  median {statistics.median(xs):7.3f} {unit}  "
            f"max {max(xs):7.3f} {unit}  (n={len(xs)})")


def bench(cls, seeds: int) -> dict:
    robot = cls(grasp=GraspModel(miss_prob=0.0, slip_prob=0.0))  # full-length pulls: the worst case
    world = robot.world
    t = time.perf_counter()
    robot.observe_top()  # creates the renderer
    t_renderer = time.perf_counter() - t
    tosses, pulls, obs, tops, steps, n_tosses, pull_sim = [], [], [], [], [], [], []
    for seed in range(seeds):
        t = time.perf_counter()
        robot.reset(seed=seed)
        tosses.append((time.perf_counter() - t) / robot.toss_count)
        n_tosses.append(robot.toss_count)
        for _ in range(5):
            t = time.perf_counter()
            robot.observe()
            obs.append(time.perf_counter() - t)
        t = time.perf_counter()
        robot.observe_top()
        tops.append(time.perf_counter() - t)
        corner, target = robot.ideal_pull()
        t = time.perf_counter()
        try:
            wait(robot.start_grasp_pull(corner, target))
        except DriverError:
            pass
        pulls.append(time.perf_counter() - t)
        if robot.last_trace is not None:
            pull_sim.append(robot.last_trace.sim_time)
        n = 50
        t = time.perf_counter()
        world.settle(n * world.model.opt.timestep, until_still=False)
        steps.append((time.perf_counter() - t) / n)
    robot.close()
    return {"renderer": t_renderer, "toss": tosses, "tosses": n_tosses, "pull": pulls, "pull_sim": pull_sim,
            "obs": obs, "top": tops, "step": steps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--all-cores", action="store_true", help="do not pin the process to one core")
    args = ap.parse_args()
    if not args.all_cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"bedtask simulation benchmark: {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}, {cores} core(s), MUJOCO_GL={os.environ['MUJOCO_GL']}")
    for cls in (SimHSR, SimFetch):
        r = bench(cls, args.seeds)
        print(f"\n{cls.__name__}")
        print(f"  renderer creation        {r['renderer']:.3f} s (once per world)")
        print(f"  physics step (dt 0.02)   {stats(r['step'], 1e3, 'ms')}")
        print(f"  toss (one throw-settle)  {stats(r['toss'])}")
        print(f"  tosses per reset         mean {np.mean(r['tosses']):.2f} (re-tossed while the near corner is "
              f"hidden or out of reach)")
        print(f"  grasp-pull, wall         {stats(r['pull'])}")
        print(f"  grasp-pull, sim time     {stats(r['pull_sim'])}")
        print(f"  observe() head RGB-D     {stats(r['obs'], 1e3, 'ms')}")
        print(f"  observe_top()            {stats(r['top'], 1e3, 'ms')}")


if __name__ == "__main__":
    main()
