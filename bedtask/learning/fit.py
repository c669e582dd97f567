"""The training loop: Adam on a network's trainable parameters (:func:`train_head`), and the figures of a
network on cached features or on images (:func:`evaluate_head`, :func:`evaluate_images`)."""

from __future__ import annotations

import logging

import numpy as np

from .banks import FeatureBank, ImageBank
from .log import progress

log = logging.getLogger(__name__)


def make_net(kind: str, extractor, head: dict, freeze: bool = True):
    """A :class:`~bedtask.learning.nets.PickNet` of ``kind`` on ``extractor`` with the head sizes ``head``."""
    from .nets import INPUT_SIZE, PickNet

    kwargs = {k: tuple(v) if isinstance(v, list | tuple) else v for k, v in head.items()}
    return PickNet(kind, extractor, kwargs, freeze_extractor=freeze, input_size=INPUT_SIZE)


def evaluate_head(net, bank: FeatureBank, rows: np.ndarray, kind: str, image_size=(640, 480),
                  batch: int = 256) -> dict:
    """Metrics of the head of ``net`` on feature rows: pixel L2 error (grasp) or accuracy (success)."""
    import torch

    net.eval()
    outs = []
    with torch.no_grad():
        for i in range(0, len(rows), batch):
            f = torch.from_numpy(np.asarray(bank.feats[rows[i:i + batch]], np.float32))
            outs.append(net.decode(net.head_forward(f)).numpy())
    out = np.concatenate(outs) if outs else np.zeros((0, 2 if kind == "grasp" else 1))
    return metrics_of(kind, out, bank.target[rows] if kind == "grasp" else bank.covered[rows], image_size)


def evaluate_images(net, bank: ImageBank, rows: np.ndarray, kind: str = "grasp", image_size=(640, 480),
                    batch: int = 64) -> dict:
    """:func:`evaluate_head`'s metrics for ``net`` run whole (extractor included) on image rows."""
    import torch

    net.eval()
    with torch.no_grad():
        outs = [net(bank.inputs(rows[i:i + batch])).numpy() for i in range(0, len(rows), batch)]
    out = np.concatenate(outs) if outs else np.zeros((0, 2 if kind == "grasp" else 1))
    return metrics_of(kind, out, bank.target[rows] if kind == "grasp" else bank.covered[rows], image_size)


def metrics_of(kind: str, out: np.ndarray, y: np.ndarray, image_size=(640, 480)) -> dict:
    """Grasp: pixel errors from normalised outputs; success: accuracy and false-"covered" rate from logits."""
    w, h = image_size
    if kind == "grasp":
        d = (out - y) * np.array([w, h])
        err = np.hypot(d[:, 0], d[:, 1])
        return {"n": int(len(err)), "error_px_mean": float(err.mean()) if len(err) else float("nan"),
                "error_px_std": float(err.std()) if len(err) else float("nan"), "errors": err}
    p = out[:, 0] > 0
    t = y > 0.5
    neg = ~t
    return {"n": int(len(t)), "accuracy": float((p == t).mean()) if len(t) else float("nan"),
            "false_covered_rate": float((p & neg).sum() / max(neg.sum(), 1)),
            "missed_covered_rate": float((~p & t).sum() / max(t.sum(), 1)),
            "positives": int(t.sum())}


def cosine_schedule(opt, steps: int):
    """torch's :class:`~torch.optim.lr_scheduler.LambdaLR` for ``steps`` Adam steps: the starting learning rate
    at the first step, then along half a cosine to nearly 0 at the last (``lr·(1 + cos(π·(steps-1)/steps))/2``);
    step it after every optimiser step."""
    from torch.optim.lr_scheduler import LambdaLR

    return LambdaLR(opt, lambda done: float(0.5 * (1.0 + np.cos(np.pi * done / steps))))


def train_head(net, bank: FeatureBank, rows: np.ndarray, kind: str, lr: float, reg: float, steps: int, batch: int,
               seed: int, val_fn=None, curve_every: int = 0,
               label: str = "", forward=None, cosine: bool = False, val_name: str = "held-out",
               weights: np.ndarray | None = None) -> list[dict]:
    """Adam on the trainable parameters of ``net`` over the bank's ``rows`` for ``steps`` steps of ``batch``.

    The learning rate is ``lr`` throughout; with ``cosine``, ``lr`` at the first step, then along half a
    cosine to nearly 0 at the last (:func:`cosine_schedule`).  The batches run through the rows in a fresh
    random order each epoch; with ``weights`` (the probability of each of ``rows``, from several datasets'
    weights: :func:`~bedtask.learning.dataset.sampling_weights`) an epoch is ``len(rows)`` rows drawn with
    those probabilities instead.

    By default a batch is the cached features of its rows through the head
    (``net.head_forward``); ``forward(net, rows) -> raw head outputs`` replaces that,
    e.g. to run images through the whole network when nothing is frozen.  The loss is ``net.loss``.
    Every ``curve_every`` steps a point of the learning curve is recorded: the
    mean training loss since the last point and, with ``val_fn(net) -> float``,
    a held-out figure.  Returns the curve (empty without ``curve_every``).
    """
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, 11])
    opt = torch.optim.Adam(net.trainable_parameters(), lr=lr, weight_decay=reg)
    sched = cosine_schedule(opt, steps) if cosine else None
    ys = torch.from_numpy(bank.target if kind == "grasp" else bank.covered)
    curve, running = [], []
    batches = _batches(rows, batch, rng, weights)
    bar = progress(total=steps, desc=label.strip() or kind, unit="step")
    for step in range(1, steps + 1):
        idx = next(batches)
        net.train()
        y = ys[idx]
        if forward is None:
            out = net.head_forward(torch.from_numpy(np.asarray(bank.feats[idx], np.float32)))
        else:
            out = forward(net, idx)
        loss = net.loss(out, y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if sched is not None:
            sched.step()
        bar.update(1)
        running.append(float(loss.detach()) / net.members)  # an ensemble's loss is its members' sum
        if curve_every and (step % curve_every == 0 or step == steps):
            point = {"step": step, "train_loss": float(np.mean(running))}
            running = []
            if val_fn is not None:
                point["val"] = float(val_fn(net))
            curve.append(point)
            log.info(f"{label}step {step}/{steps}: loss {point['train_loss']:.4f}"
                     + (f", {val_name} {point['val']:.3f}" if "val" in point else ""))
    bar.close()
    return curve


def _batches(rows: np.ndarray, batch: int, rng: np.random.Generator, weights: np.ndarray | None):
    """Endless batches of ``rows`` (each sorted): through the rows in a fresh random order each epoch, or with
    ``weights`` an epoch of ``len(rows)`` rows drawn with those probabilities; a last part-batch is dropped."""

    def epoch():
        return rng.permutation(rows) if weights is None else rng.choice(rows, size=len(rows), p=weights)

    order, pos = epoch(), 0
    while True:
        if pos + batch > len(order):
            order, pos = epoch(), 0
        yield np.sort(order[pos:pos + batch])
        pos += batch


def train_with_curve(net, bank, rows, kind, best, cfg, test_bank, val_rows, weights=None):
    """Final training on all folds, recording the training loss and the held-out figure every few steps
    (the held-out frames are only watched, never used to choose anything)."""
    val_fn = None
    if test_bank is not None and len(val_rows):
        key = "error_px_mean" if kind == "grasp" else "accuracy"

        def val_fn(n):
            return evaluate_head(n, test_bank, val_rows, kind)[key]

    return train_head(net, bank, rows, kind, best["lr"], best["reg"], cfg.steps, cfg.batch, cfg.seed,
                      val_fn=val_fn, curve_every=max(1, cfg.steps // 20), label=f"{kind} ", weights=weights)


#: What each network's training loss is, by ``(kind, head type)`` (the learning curves' axis label).
LOSS_NAMES = {("grasp", "regression"): "L2", ("grasp", "heatmap"): "KL divergence over cells",
               ("success", "regression"): "BCE"}
