"""A simulated bed-making demo, and the example image set of ``docs/images/``.

For each robot and blanket: toss the blanket (re-tossing like the authors when
the nearest free corner is hidden or out of reach), capture the head RGB-D
frame and the top-down coverage image, pull the nearest free corner to the
foot corner on the robot's side (the simulator's true corner: an ideal
supervisor), and capture everything again.  Writes, per robot and blanket::

    <robot>_<blanket>_sheet.png                      contact sheet: head RGB | head depth | top view + coverage
    with --raw also:
    <robot>_<blanket>_{before,after}_head_rgb.png     head RGB
    <robot>_<blanket>_{before,after}_head_depth.png   head depth, 16-bit PNG, millimetres
    <robot>_<blanket>_{before,after}_top_rgb.png      top-down RGB

and prints a table of coverage (image metric and mesh ground truth), robot
time and wall time.

Usage: ``python -m bedtask_drivers.sim.demo --out docs/images``

The default seed (:data:`DEFAULT_SEED`) is one whose first pull holds on every robot and blanket, so that the
demo shows the task working; with other seeds a pull may slip (the grasp model's dice, the same for every robot
and blanket at one seed) and is tried again, up to three times.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from bedtask.coverage import image_coverage
from bedtask.errors import BedtaskError, DriverError
from bedtask.imageio import colorize_depth, save_depth, save_rgb
from bedtask.manipulator import wait

from .robots import SimFetch, SimHSR

ROBOTS = {"hsr": SimHSR, "fetch": SimFetch}
#: The demo's seed: the blanket's toss and the grasp model's dice (its first pull holds on every robot and blanket).
DEFAULT_SEED = 2


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.rectangle(out, (0, out.shape[0] - 30), (out.shape[1], out.shape[0]), (0, 0, 0), -1)
    cv2.putText(out, text, (8, out.shape[0] - 9), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def demo_one(robot_name: str, blanket: str, seed: int, out: Path | None, raw: bool = False) -> dict:
    """Run the demo for one robot and blanket; returns its figures."""
    robot = ROBOTS[robot_name](blanket=blanket)
    t0 = time.perf_counter()
    robot.reset(seed=seed)
    t_reset = time.perf_counter() - t0
    rows, figures = [], {"robot": robot_name, "blanket": blanket, "seed": seed, "tosses": robot.toss_count,
                         "reset_wall_s": t_reset}
    for stage in ("before", "after"):
        if stage == "after":
            outcomes, walls = [], []
            for _attempt in range(3):  # like the task: a missed or slipped grasp is tried again
                corner, target = robot.ideal_pull()
                t0 = time.perf_counter()
                try:
                    wait(robot.start_grasp_pull(corner, target))
                    outcomes.append("success")
                except DriverError as exc:
                    outcomes.append(exc.reason)
                walls.append(time.perf_counter() - t0)
                if outcomes[-1] == "success":
                    break
            figures["outcome"] = ",".join(outcomes)
            figures["pull_wall_s"] = float(np.mean(walls))
        obs = robot.observe()
        top = robot.observe_top()
        cov = image_coverage(top, robot.bed)
        figures[f"coverage_{stage}_image"] = cov.coverage
        figures[f"coverage_{stage}_mesh"] = robot.world.coverage()
        figures[f"robot_time_{stage}_s"] = robot.robot_time
        if out is not None:
            if raw:
                stem = f"{robot_name}_{blanket}_{stage}"
                save_rgb(out / f"{stem}_head_rgb.png", obs.rgb)
                save_depth(out / f"{stem}_head_depth.png", obs.depth)
                save_rgb(out / f"{stem}_top_rgb.png", top.rgb)
            truth = obs.info["truth"]
            k = truth["nearest"]
            rgb = obs.rgb.copy()
            if truth["visible"][k]:
                u, v = (int(round(c)) for c in truth["uv"][k])
                cv2.circle(rgb, (u, v), 14, (0, 255, 0), 2)
            rows.append(np.hstack([
                _label(rgb, f"{robot_name} head RGB, {stage} (green: true nearest corner)"),
                _label(colorize_depth(obs.depth), "head depth (PrimeSense model)"),
                _label(cov.draw(top.rgb), f"top-down: image {100 * cov.coverage:.1f}% / mesh "
                       f"{100 * figures[f'coverage_{stage}_mesh']:.1f}%"),
            ]))
    if out is not None:
        sheet = cv2.resize(np.vstack(rows), None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        save_rgb(out / f"{robot_name}_{blanket}_sheet.png", sheet)
    robot.close()
    return figures


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(prog="python -m bedtask_drivers.sim.demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/demo"), help="folder for the images")
    ap.add_argument("--robots", nargs="+", default=["hsr", "fetch"], choices=sorted(ROBOTS))
    ap.add_argument("--blankets", nargs="+", default=["white", "yb", "teal"])
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED,
                    help=f"the toss and the grasp dice (default {DEFAULT_SEED}: every first pull holds)")
    ap.add_argument("--raw", action="store_true", help="also write full-size head RGB, 16-bit depth and top images")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"{'robot':6s} {'blanket':7s} {'tosses':>6s} {'cov before img/mesh':>20s} {'cov after img/mesh':>19s} "
          f"{'outcome(s)':>28s} {'robot s':>8s} {'pull wall s':>11s}")
    try:
        for r in args.robots:
            for b in args.blankets:
                f = demo_one(r, b, args.seed, args.out, args.raw)
                print(f"{r:6s} {b:7s} {f['tosses']:6d} {100 * f['coverage_before_image']:9.1f} / "
                      f"{100 * f['coverage_before_mesh']:5.1f}%  {100 * f['coverage_after_image']:8.1f} / "
                      f"{100 * f['coverage_after_mesh']:5.1f}% {f['outcome']:>28s} {f['robot_time_after_s']:8.1f} "
                      f"{f['pull_wall_s']:11.2f}", flush=True)
    except BedtaskError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"images written to {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
