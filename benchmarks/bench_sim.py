"""Speed of the simulated world on this machine, on one core.

Prints wall seconds per toss, per grasp-pull and milliseconds per observation
for the simulated HSR and Fetch, and the physics floor of a grasp-pull: the share of its wall time spent in
MuJoCo's ``mj_step`` (what is left to make cheaper without changing the physics).  Targets (issue 2): a
grasp-pull in at most 1.5 s wall, an observation in at most 50 ms.

Usage: ``python benchmarks/bench_sim.py [--seeds 8] [--figures docs/reference/figures/bench_sim.json]``
(``--figures``: write the table that ``docs/reference/performance.md`` includes).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from bedtask import DriverError, wait  # noqa: E402
from bedtask.reproduce.figures import write_figures  # noqa: E402
from bedtask_drivers.sim import GraspModel, SimFetch, SimHSR  # noqa: E402


class StepClock:
    """Times every physics step of ``world`` (``mj_step`` and its finiteness check) while it is installed."""

    def __init__(self, world) -> None:
        self.world, self.seconds, self.steps = world, 0.0, 0
        self._step = world._step

    def __enter__(self) -> StepClock:
        def timed(n: int = 1) -> None:
            t = time.perf_counter()
            self._step(n)
            self.seconds += time.perf_counter() - t
            self.steps += n

        self.world._step = timed
        return self

    def __exit__(self, *exc) -> None:
        self.world._step = self._step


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
    tosses, pulls, obs, tops, steps, n_tosses, pull_sim, pull_physics = [], [], [], [], [], [], [], []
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
        with StepClock(world) as clock:
            try:
                wait(robot.start_grasp_pull(corner, target))
            except DriverError:
                pass
        pulls.append(time.perf_counter() - t)
        pull_physics.append(clock.seconds / pulls[-1])
        if robot.last_trace is not None:
            pull_sim.append(robot.last_trace.sim_time)
        n = 50
        t = time.perf_counter()
        world.settle(n * world.model.opt.timestep, until_still=False)
        steps.append((time.perf_counter() - t) / n)
    robot.close()
    return {"renderer": t_renderer, "toss": tosses, "tosses": n_tosses, "pull": pulls, "pull_sim": pull_sim,
            "pull_physics": pull_physics, "obs": obs, "top": tops, "step": steps}


def figures(results: dict[str, dict], seeds: int) -> dict[str, dict]:
    """The table ``docs/reference/performance.md`` includes, from both robots' :func:`bench` results."""
    h, f = results["SimHSR"], results["SimFetch"]
    ms = lambda xs: f"{1e3 * statistics.mean(xs):.1f} ms"  # noqa: E731

    def spread(xs, scale=1.0, unit="s", digits=2, lead="mean"):
        xs = [x * scale for x in xs]
        fmt = lambda x: f"{x:.{digits}f}"  # noqa: E731
        first, other = (statistics.mean(xs), statistics.median(xs)) if lead == "mean" else \
            (statistics.median(xs), statistics.mean(xs))
        return (f"**{lead} {fmt(first)} {unit}**, {'median' if lead == 'mean' else 'mean'} {fmt(other)} {unit}, "
                f"max {fmt(max(xs))} {unit}")

    share = lambda r: f"{100 * statistics.mean(r['pull_physics']):.0f} %"  # noqa: E731
    rows = [
        ("physics step", ms(h["step"]), ms(f["step"]), ""),
        ("toss (one throw, throw, settle)", f"{statistics.mean(h['toss']):.2f} s",
         f"{statistics.mean(f['toss']):.2f} s", ""),
        ("tosses per reset (re-tossed while the near corner is hidden or out of reach)",
         f"{statistics.mean(h['tosses']):.2f}", f"{statistics.mean(f['tosses']):.2f}", ""),
        ("**grasp-pull, wall**", spread(h["pull"]), spread(f["pull"]), "≤ 1.5 s"),
        ("grasp-pull, simulated time", f"{statistics.mean(h['pull_sim']):.1f} s (max {max(h['pull_sim']):.1f} s)",
         f"{statistics.mean(f['pull_sim']):.1f} s (max {max(f['pull_sim']):.1f} s)", ""),
        ("grasp-pull, share of its wall time in MuJoCo's `mj_step` (the physics floor)", share(h), share(f), ""),
        ("**`observe()`**: head RGB-D with the sensor model and simulator truth",
         spread(h["obs"], 1e3, "ms", 0, "median"), spread(f["obs"], 1e3, "ms", 0, "median"), "≤ 50 ms"),
        ("`observe_top()`", f"{1e3 * statistics.mean(h['top']):.0f} ms", f"{1e3 * statistics.mean(f['top']):.0f} ms",
         ""),
        ("renderer creation (once per world)", f"{h['renderer']:.2f} s", f"{f['renderer']:.2f} s", ""),
    ]
    table = "\n| | HSR | Fetch | target |\n|---|---|---|---|\n" + "".join(f"| {' | '.join(r)} |\n" for r in rows)
    return {"table": {"text": table}, "grasp_pull_hsr": {"text": f"mean {statistics.mean(h['pull']):.2f} s"},
            "observe_hsr": {"text": f"median {1e3 * statistics.median(h['obs']):.0f} ms"},
            "pull_physics_hsr": {"text": share(h)}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--all-cores", action="store_true", help="do not pin the process to one core")
    ap.add_argument("--figures", type=Path, help="write the figures file docs/reference/performance.md includes")
    args = ap.parse_args()
    if not args.all_cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"bedtask simulation benchmark: {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}, {cores} core(s), MUJOCO_GL={os.environ['MUJOCO_GL']}")
    results = {}
    for cls in (SimHSR, SimFetch):
        r = results[cls.__name__] = bench(cls, args.seeds)
        print(f"\n{cls.__name__}")
        print(f"  renderer creation        {r['renderer']:.3f} s (once per world)")
        print(f"  physics step (dt 0.02)   {stats(r['step'], 1e3, 'ms')}")
        print(f"  toss (one throw-settle)  {stats(r['toss'])}")
        print(f"  tosses per reset         mean {np.mean(r['tosses']):.2f} (re-tossed while the near corner is "
              f"hidden or out of reach)")
        print(f"  grasp-pull, wall         {stats(r['pull'])}")
        print(f"  grasp-pull, sim time     {stats(r['pull_sim'])}")
        print(f"  grasp-pull in mj_step    {stats(r['pull_physics'], 100, '%')}  (the physics floor)")
        print(f"  observe() head RGB-D     {stats(r['obs'], 1e3, 'ms')}")
        print(f"  observe_top()            {stats(r['top'], 1e3, 'ms')}")
    if args.figures:
        write_figures(args.figures, figures(results, args.seeds),
                      {"made_by": f"python benchmarks/bench_sim.py --seeds {args.seeds} --figures {args.figures} "
                                  f"({cores} core(s) of {os.cpu_count()}, MUJOCO_GL={os.environ['MUJOCO_GL']})"})
        print(f"\nwrote {args.figures}")


if __name__ == "__main__":
    main()
