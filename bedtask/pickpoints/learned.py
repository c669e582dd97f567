"""``learned``: the paper's grasp network — a pick point regressed from the depth image.

The network (:mod:`bedtask.learning.nets`: a frozen pre-trained feature
extractor plus two convolution and two dense layers) sees only the depth image,
preprocessed as it was in training (the checkpoint carries its own
:class:`~bedtask.learning.preprocess.Preprocessing`: the 1.4 m cut-off, scaling
to 0-255, triplication, resizing).  It regresses the pick point as
``(u/640 - 0.5, v/480 - 0.5)``; that is turned back into pixels.  The network
was trained on images from both sides of the bed (and their mirror images), so
no per-side flipping is done here.

The checkpoint (``model``; default the shipped ``bedtask/models/grasp.pt``, made
by ``bedtask train``) is loaded when the strategy is built, so a missing, foreign
or incompatible file is a :class:`~bedtask.errors.ConfigError` naming the file
before a robot moves.  The result's ``info`` records ``model`` (the file name),
``raw`` (the unclipped prediction ``[u, v]``, rounded to 0.01 px) and ``ms``
(the inference time).  torch is imported only when the strategy is built.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..types import Observation, Side
from ._common import check_bool, check_int
from .base import PickPointResult, PickPointStrategy


class LearnedStrategy(PickPointStrategy):
    """The grasp network's pick point, from the depth image (registered as ``learned``).

    Parameters
    ----------
    model:
        path to a grasp-network checkpoint written by ``bedtask train``
        (default ``None``: the shipped ``bedtask/models/grasp.pt``).
    clip:
        clamp the predicted point into the image (default true); with false a
        prediction outside the image is a ``none`` result.
    threads:
        torch threads used for inference (default 1); the previous setting is
        restored afterwards.
    """

    name = "learned"

    def __init__(self, model: str | os.PathLike | None = None, clip: bool = True, threads: int = 1) -> None:
        super().__init__()
        n = "learned"
        if model is not None and not isinstance(model, str | os.PathLike):
            raise ValueError(f"{n}: model must be the path of a grasp-network checkpoint, got {model!r}")
        self.clip = check_bool(n, "clip", clip)
        self.threads = check_int(n, "threads", threads, lo=1)
        from ..learning.model import load_model

        try:
            self.model = load_model(None if model is None else Path(model), kind="grasp")
        except ConfigError as exc:
            raise ConfigError(f"pick-point strategy 'learned': {exc}") from None
        self.model_path: Path = self.model.path

    def predict(self, depth: np.ndarray) -> tuple[float, float, float]:
        """``(u, v, ms)``: the network's raw pick point for one depth image and the inference time."""
        import torch

        previous = torch.get_num_threads()
        torch.set_num_threads(self.threads)
        try:
            t0 = time.perf_counter()
            uv = self.model.predict_points([depth])[0]
            ms = 1000.0 * (time.perf_counter() - t0)
        finally:
            torch.set_num_threads(previous)
        return float(uv[0]), float(uv[1]), ms

    def propose(self, obs: Observation, side: Side) -> PickPointResult:
        w, h = self.model.image_size
        if obs.depth.shape != (h, w):
            raise ValueError(f"the grasp network {self.model_path.name} was trained on {w}x{h} depth images, "
                             f"got {obs.depth.shape[1]}x{obs.depth.shape[0]}")
        u, v, ms = self.predict(obs.depth)
        info = {"model": self.model_path.name, "raw": [round(u, 2), round(v, 2)], "ms": round(ms, 2)}
        if not (np.isfinite(u) and np.isfinite(v)):
            return PickPointResult.none("the grasp network's output is not finite", **info)
        if self.clip:
            u, v = float(np.clip(u, 0, w - 1)), float(np.clip(v, 0, h - 1))
        return PickPointResult.found(u, v, **info)

    def __repr__(self) -> str:
        return f"LearnedStrategy(model={str(self.model_path)!r}, clip={self.clip}, threads={self.threads})"
