"""The report's PNG plots: end coverage per method, per blanket, and pixel error against training-set size."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from . import paper
from .formatting import CHECKS, ROBOT_NAME, is_number
from .stats import Estimate


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _err(e: Estimate) -> tuple[float, float]:
    if not e.has_ci:
        return 0.0, 0.0
    return 100 * (e.mean - e.low), 100 * (e.high - e.mean)


def plot_main(path: Path, plotted: dict) -> None:
    """Bars of our end coverage per method (one per check, with the 95 % interval and the start coverage
    as a dashed line), and beside them the paper's mean ± std."""
    plt = _plt()
    path.parent.mkdir(parents=True, exist_ok=True)
    checks = [c for c in CHECKS if any(k[2] == c for k in plotted)]
    slots = len(checks) + 1
    width = 0.8 / slots
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.3), sharey=True, dpi=100)
    colors = {"net": "#4c72b0", "image": "#55a868"}
    for ax, robot in zip(axes, paper.ROBOTS, strict=True):
        for j, c in enumerate(checks):
            xs, ys, lo, hi, st = [], [], [], [], []
            for i, m in enumerate(paper.METHODS):
                if (robot, m, c) not in plotted:
                    continue
                start, end = plotted[(robot, m, c)]
                if end.mean is None:
                    continue
                xs.append(i - 0.4 + width * (j + 0.5))
                ys.append(100 * end.mean)
                a, b = _err(end)
                lo.append(a)
                hi.append(b)
                st.append(None if start.mean is None else 100 * start.mean)
            if xs:
                ax.bar(xs, ys, width * 0.9, yerr=[lo, hi], capsize=4, color=colors[c],
                       label=f"ours, {c} check: end (95 % CI)")
                for x, s in zip(xs, st, strict=True):
                    if s is not None:
                        ax.plot([x - width * 0.45, x + width * 0.45], [s, s], color="0.25", lw=1.5, ls="--")
        for i, m in enumerate(paper.METHODS):
            pv = paper.COVERAGE[(robot, m)]
            ax.errorbar(i - 0.4 + width * (slots - 0.5), 100 * pv.mean, yerr=100 * pv.std, fmt="D",
                        color="#c44e52", ms=6, capsize=4, label="paper: end (mean ± std)" if i == 0 else None)
        ax.plot([], [], color="0.25", lw=1.5, ls="--", label="ours: start")
        ax.set_xticks(range(len(paper.METHODS)), ["analytic", "oracle\n(paper: human)", "learned"])
        ax.set_title(f"{ROBOT_NAME[robot]}, white blanket")
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("coverage of the bed top (%)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    _save_png(fig, path)
    plt.close(fig)


def plot_transfer(path: Path, plotted: dict) -> None:
    """Per blanket: our depth network's bar and the paper's mean ± std beside it, then the RGB network's."""
    plt = _plt()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4.3), dpi=100)
    w = 0.2
    for j, (net, name, color, pcolor) in enumerate((("depth", "depth", "#4c72b0", "#c44e52"),
                                                    ("rgb", "RGB", "#dd8452", "#8c1c13"))):
        xs, ys, lo, hi = [], [], [], []
        for i, b in enumerate(paper.BLANKETS):
            e = plotted.get((net, b))
            if e is not None and e.mean is not None:
                xs.append(i - 0.3 + 2 * w * j)
                ys.append(100 * e.mean)
                a, c = _err(e)
                lo.append(a)
                hi.append(c)
        if xs:
            ax.bar(xs, ys, w * 0.9, yerr=[lo, hi], capsize=4, color=color, label=f"ours, {name} network (95 % CI)")
        table = paper.TRANSFER if net == "depth" else paper.RGB
        first = True
        for i, b in enumerate(paper.BLANKETS):
            pv = table.get(b)
            if pv is not None:
                ax.errorbar(i - 0.3 + 2 * w * j + w, 100 * pv.mean, yerr=100 * pv.std, fmt="D" if j == 0 else "s",
                            color=pcolor, ms=6, capsize=4, label=f"paper, {name} network (mean ± std)" if first
                            else None)
                first = False
    ax.set_xticks(range(len(paper.BLANKETS)), [paper.BLANKET_NAME[b] for b in paper.BLANKETS])
    ax.set_ylabel("end coverage (%)")
    ax.set_title("HSR: the grasp networks on three blankets")
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    _save_png(fig, path)
    plt.close(fig)


def _fraction(s) -> float | None:
    try:
        a, b = str(s).split("/")
        return int(a) / int(b)
    except (ValueError, ZeroDivisionError):
        return None


def plot_size(path: Path, size: list[dict]) -> None:
    """Our held-out pixel error against the fraction of the training set, beside the paper's."""
    plt = _plt()
    path.parent.mkdir(parents=True, exist_ok=True)
    pts = [(_fraction(r.get("fraction")), r.get("error_px_mean"), r.get("error_px_std")) for r in size]
    pts = [(f, m, s if is_number(s) else 0.0) for f, m, s in pts if f is not None and is_number(m)]
    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=100)
    if pts:
        ax.errorbar([p[0] for p in pts], [p[1] for p in pts], yerr=[p[2] for p in pts], marker="o", capsize=3,
                    label="ours (mean ± std over held-out frames)")
    ax.plot([1.0], [paper.PIXEL_HELD_OUT.mean], "D", color="#c44e52", label="paper: about 30 px with all images")
    ax.axvline(6 / 9, color="0.5", ls=":", lw=1, label="paper: diminishing returns from about 2/3")
    ax.set_xticks([_fraction(f) for f in paper.DATA_SIZE_FRACTIONS], list(paper.DATA_SIZE_FRACTIONS))
    ax.set_xlabel("fraction of the training set")
    ax.set_ylabel("held-out L2 error (px, 640×480)")
    ax.set_ylim(bottom=0)
    ax.set_title("grasp network: error against training-set size")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save_png(fig, path)
    plt.close(fig)



def _save_png(fig, path: Path) -> None:
    """``fig`` as a PNG at ``path``, atomically (a full disk leaves the previous plot whole)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        fig.savefig(tmp, format="png")
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)

