"""The files a training writes beside its checkpoints: cross-validation tables and learning curves."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_cv_csv(path: Path, table: list[dict]) -> None:
    """Write a cross-validation table (:func:`~bedtask.learning.crossval.cross_validate`'s rows) as CSV: one
    line per setting, its mean and spread over the folds, its time and each fold's figure."""
    lines = ["kind,lr,reg,folds,steps,mean,std,wall_s," + ",".join(f"fold{i}" for i in range(table[0]["folds"]))]
    for r in table:
        lines.append(f"{r['kind']},{r['lr']:g},{r['reg']:g},{r['folds']},{r['steps']},{r['mean']:.4f},{r['std']:.4f},"
                     f"{r['wall_s']:.1f}," + ",".join(f"{x:.4f}" for x in r["per_fold"]))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def plot_curve(path: Path, curve: list[dict], kind: str, loss_name: str = "L2", stage: str = "learning curve",
                val_name: str = "held-out") -> None:
    """Plot a learning curve (:func:`~bedtask.learning.fit.train_head`'s points) to the PNG ``path``: the
    training loss (``loss_name``), and where the points have one the watched ``val_name`` figure (pixel error
    for the grasp network, accuracy for the success network) on a second axis; ``stage`` titles it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    steps = [p["step"] for p in curve]
    ax.plot(steps, [p["train_loss"] for p in curve], label="training loss", color="tab:blue")
    ax.set_xlabel("Adam step")
    ax.set_ylabel(f"training loss ({loss_name})")
    if any("val" in p for p in curve):
        ax2 = ax.twinx()
        ax2.plot(steps, [p.get("val", np.nan) for p in curve], color="tab:red",
                 label=f"{val_name} error (px)" if kind == "grasp" else f"{val_name} accuracy")
        ax2.set_ylabel(f"{val_name} L2 error at 640x480 (px)" if kind == "grasp" else f"{val_name} accuracy")
        fig.legend(loc="upper right", bbox_to_anchor=(0.86, 0.86), fontsize=8)
    ax.set_title(f"{kind} network: {stage}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
