"""The evaluation's plots (``bedtask evaluate``): the training labels and the held-out errors over a
representative image (the paper's Fig. 6), Harris' choices beside the network's (Fig. 8), a heatmap head's score
maps, and the axes of the held-out-error plots of the ablations."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from ..imageio import colorize_depth
from .dataset import Dataset


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def representative(test: Dataset):
    """A typical held-out frame: the HSR frame (if any) taken right after a toss, of median coverage."""
    cands = [s for s in test if s.pull == 0 and s.robot == "hsr" and s.side.value == "bottom"] or \
        [s for s in test if s.pull == 0] or list(test)
    cands.sort(key=lambda s: (s.side_coverage is None, s.side_coverage or 0.0))  # measured ones first
    return cands[len(cands) // 2]


@contextlib.contextmanager
def error_plot(path: Path, xlabel: str, title: str):
    """Axes for a held-out-error plot; saved to ``path`` when the block ends."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=100)
    try:
        yield ax
        ax.set_xlabel(xlabel)
        ax.set_ylabel("held-out L2 error (px, 640x480)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


def _over_image(rep):
    """A figure showing ``rep``'s depth image, ready for overlays: ``(plt, fig, ax)``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=100)
    ax.imshow(colorize_depth(rep.depth()))
    return plt, fig, ax


def _finish(plt, fig, ax, path: Path, title: str) -> None:
    ax.set_title(title, fontsize=9)
    ax.set_xlim(0, 639)
    ax.set_ylim(479, 0)
    ax.axis("off")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_scatter(path: Path, rep, labels, what: str = "training") -> None:
    """The ``what`` labels (``(u, v)`` each) as red dots over the frame ``rep``'s depth image (Fig. 6, left)."""
    plt, fig, ax = _over_image(rep)
    lab = np.array(labels) if labels else np.zeros((0, 2))
    ax.scatter(lab[:, 0], lab[:, 1], s=6, c="red", alpha=0.5, linewidths=0)
    _finish(plt, fig, ax, path, f"{len(lab)} {what} labels over a representative image ({rep.id})")


def plot_heatmap(path: Path, rep, rows: list[dict], what: str = "held-out", bandwidth: float = 25.0) -> None:
    """The errors on the ``what`` frames as a kernel-weighted average over the image, where labels are (Fig. 6,
    right)."""
    plt, fig, ax = _over_image(rep)
    if rows:
        pts = np.array([[r["label_u"], r["label_v"]] for r in rows])
        err = np.array([r["error_px"] for r in rows])
        gu, gv = np.meshgrid(np.arange(0, 640, 8), np.arange(0, 480, 8))
        d2 = (gu[..., None] - pts[:, 0]) ** 2 + (gv[..., None] - pts[:, 1]) ** 2
        wgt = np.exp(-d2 / (2 * bandwidth ** 2))
        tot = wgt.sum(-1)
        grid = np.where(tot > 0.05, (wgt * err).sum(-1) / np.maximum(tot, 1e-9), np.nan)
        im = ax.imshow(grid, extent=(0, 640, 480, 0), cmap="magma_r", alpha=0.7, vmin=0,
                       vmax=max(40.0, float(np.nanpercentile(grid, 95))))
        fig.colorbar(im, ax=ax, fraction=0.035, label="L2 error (px)")
    _finish(plt, fig, ax, path, f"{what} grasp-network error by label position ({len(rows)} frames)")


def plot_harris(path: Path, test: Dataset, rows: list[dict], n: int = 3) -> None:
    """Three held-out frames: the label (green x), the network (red o), Harris' choice (blue x) — Fig. 8."""
    plt = _plt()
    by_id = {s.id: s for s in test}
    pick = rows[:: max(1, len(rows) // n)][:n]
    fig, axes = plt.subplots(1, max(len(pick), 1), figsize=(4.2 * max(len(pick), 1), 3.4), dpi=100)
    axes = np.atleast_1d(axes)
    for ax, r in zip(axes, pick, strict=False):
        ax.imshow(colorize_depth(by_id[r["sample"]].depth()))
        ax.plot(r["label_u"], r["label_v"], "x", color="lime", ms=10, mew=2, label="label")
        ax.plot(r["pred_u"], r["pred_v"], "o", mfc="none", color="red", ms=12, mew=2, label="network")
        if r["harris_u"] is not None:
            ax.plot(r["harris_u"], r["harris_v"], "x", color="blue", ms=10, mew=2, label="Harris")
        ax.set_title(f"{r['sample']}: net {r['error_px']:.0f} px, Harris "
                     + (f"{r['harris_error_px']:.0f} px" if r["harris_error_px"] is not None else "none"), fontsize=8)
        ax.axis("off")
    axes[0].legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_scores(path: Path, test: Dataset, rows: list[dict], grasp, n: int = 4) -> None:
    """A heatmap grasp network's score map over held-out frames: two of its best and two of its worst."""
    import cv2

    plt = _plt()
    by_id = {s.id: s for s in test}
    ranked = sorted(rows, key=lambda r: r["error_px"])
    pick = ranked[: n // 2] + ranked[len(ranked) - (n - n // 2):] if len(ranked) > n else ranked
    fig, axes = plt.subplots(1, len(pick), figsize=(4.2 * len(pick), 3.4), dpi=100)
    axes = np.atleast_1d(axes)
    for ax, r in zip(axes, pick, strict=False):
        depth = by_id[r["sample"]].depth()
        p = grasp.predict_scores([by_id[r["sample"]].rgb() if grasp.input == "rgb" else depth])[0]
        big = cv2.resize((p / max(p.max(), 1e-12)).astype(np.float32), depth.shape[::-1],
                         interpolation=cv2.INTER_NEAREST)
        ax.imshow(colorize_depth(depth))
        ax.imshow(big, cmap="magma", alpha=0.55 * (big > 0.02), vmin=0, vmax=1)
        ax.plot(r["label_u"], r["label_v"], "x", color="lime", ms=10, mew=2, label="label")
        ax.plot(r["pred_u"], r["pred_v"], "o", mfc="none", color="cyan", ms=12, mew=2, label="network")
        ax.set_title(f"{r['sample']}: {r['error_px']:.0f} px (best cell p = {p.max():.2f})", fontsize=8)
        ax.axis("off")
    axes[0].legend(loc="lower left", fontsize=7)
    fig.suptitle("heatmap head: probability of each feature cell (brighter = likelier)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
