"""``learned``: the paper's grasp network — a pick point found in the depth image.

The network (:mod:`bedtask.learning.nets`: a pre-trained feature extractor
plus a head — the shipped one is an ensemble of heads that score every feature
cell, averaged, and takes the best cell, trained on the frozen extractor's
features and then fine-tuned whole;
the paper's regresses with two convolution and two dense layers) sees
only the depth image, preprocessed as it was in training (the checkpoint
carries its own :class:`~bedtask.learning.preprocess.Preprocessing`: the 1.4 m
cut-off, scaling to 0-255, triplication, resizing).  It outputs the pick point
as ``(u/640 - 0.5, v/480 - 0.5)``; that is turned back into pixels.  The network
was trained on images from both sides of the bed (and their mirror images), so
no per-side flipping is done here.

**An RGB network.**  A checkpoint trained with ``bedtask train --input rgb`` (its preprocessing records
``"input": "rgb"``; one without the key is a depth network) is fed ``obs.rgb`` instead, preprocessed as in
its training; the result's ``info`` then also says ``"input": "rgb"`` (a depth network's ``info`` has no
``input``).  Snapping, the reach and the grasp point still use the depth image.

The checkpoint (``model``; default the shipped ``bedtask/models/grasp.pt``, made
by ``bedtask train``) is loaded and checked whole when the strategy is built, so a
missing, foreign, damaged (wrong structure or shapes, NaN weights) or incompatible
file is a one-line :class:`~bedtask.errors.ConfigError` naming the file before a
robot moves; :meth:`LearnedStrategy.check_camera` (given the driver) refuses a
camera whose images are not of the size the network was trained on, which every
prediction would otherwise refuse.  The result's ``info`` records ``model`` (the file name),
``raw`` (the unclipped prediction ``[u, v]``, rounded to 0.01 px) and ``ms``
(the inference time).  torch is imported only when the strategy is built.

**Whole pixels, the same on every CPU.**  A point in the image is acted on at its nearest whole pixel (the
depth rule's window, the snapping and the reach all start from it): a grasp is not placed to a fraction of a
pixel, and a sub-pixel difference in the network's output (another CPU's float rounding) would otherwise move
the grasp and, through the cloth, change the whole rest of the rollout.  The network's predictions compute in
double precision, with near-tied cells taken in a fixed order (:mod:`bedtask.learning.model`), so the raw
point, and the pixel it rounds to, are the same on any CPU and thread count; a learned run's ``results.jsonl``
is then the same on every machine, as the other strategies' are.

**Snapping to the cloth.**  A regression network that is unsure between two
corners answers with a point between them, which is often bare sheet: a grasp
there closes on nothing, and the next attempt sees the same image and repeats
it.  So by default (``snap``, in pixels) a prediction that does not lie on the
blanket on the robot's half of the bed is moved to the nearest blanket pixel
within ``snap`` pixels, blanket being what stands more than ``min_height`` above
the bed top in the depth image (the ``analytic`` strategy's height map).  The
result's ``info`` then says ``snapped`` (the distance moved, px).  ``snap: 0``
gives the network's point (its whole pixel) unchanged.

**Out of reach.**  The network was trained on the corner a supervisor would pull,
which after pulls from the other side can lie on the far half of the bed.  The
driver refuses such a grasp, and since the next attempt sees the same image, the
network answers the same point again: a side's attempts run out without a
grasp.  So by default (``reach: nearest``, as the ``oracle`` does) a point whose
grasp point (the depth rule) lies out of the arm's reach is replaced by the
blanket within reach whose bed-frame point lies nearest to it; the result's
``info`` then says ``out_of_reach`` and ``distance_to_point`` (m, in plan).  With
no blanket within reach the answer is ``none``.  ``reach: ignore`` leaves the
point to the driver.  The reach is the robot's (:meth:`PickPointStrategy.workspace`):
its half of the bed up to its driver's ``reach_beyond_centre`` past the centre
line (HSR 5 cm, Fetch 8 cm; 5 cm for a strategy built without a driver).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError, InvalidTarget
from ..geometry import grasp_point_from_depth
from ..types import Observation, Side
from .analytic import AnalyticStrategy
from .base import PickPointResult, PickPointStrategy
from .params import check_bool, check_choice, check_int, check_number, choice, flag, integer, number, text
from .scene import nearest_reachable_blanket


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
    snap:
        move a prediction that is not on the blanket to the nearest blanket
        pixel at most this many pixels away (default 120; 0: never).
    min_height:
        blanket = more than this above the bed top, m (default 0.01), for ``snap`` and ``reach``.
    reach:
        ``"nearest"`` (default): a point whose grasp point is out of the arm's reach becomes the blanket
        within reach nearest to it; ``"ignore"``: the point is left to the driver (which refuses it).
    """

    name = "learned"
    PARAMS = {
        "model": text(None, "path to a grasp-network checkpoint written by `bedtask train` (null: the shipped one)",
                      nullable=True,
                      check=lambda v: None if Path(v).is_file() else f"model checkpoint {v} does not exist"),
        "clip": flag(True, "clamp the predicted point into the image"),
        "threads": integer(1, "torch threads used for inference", lo=1),
        "snap": number(120.0, "move a prediction off the blanket to the nearest blanket pixel this near, pixels",
                       lo=0.0),
        "min_height": number(0.01, "blanket = more than this above the bed top, m", lo=0.0),
        "reach": choice("nearest", "a point out of reach: the blanket within reach nearest to it, or the point",
                        ("nearest", "ignore")),
    }
    validate_by_building = False  # it loads the network: validate checks the declarations (the model exists)

    def __init__(self, model: str | os.PathLike | None = None, clip: bool = True, threads: int = 1,
                 snap: float = 120.0, min_height: float = 0.01,
                 reach: str = "nearest") -> None:
        super().__init__()
        n = "learned"
        if model is not None and not isinstance(model, str | os.PathLike):
            raise ValueError(f"{n}: model must be the path of a grasp-network checkpoint, got {model!r}")
        self.clip = check_bool(n, "clip", clip)
        self.threads = check_int(n, "threads", threads, lo=1)
        self.snap = check_number(n, "snap", snap, 0.0)
        self.min_height = check_number(n, "min_height", min_height, 0.0)
        self.reach = check_choice(n, "reach", reach, ("nearest", "ignore"))
        self._cloth = AnalyticStrategy(min_height=self.min_height)
        from ..learning.model import load_model

        try:
            self.model = load_model(None if model is None else Path(model), kind="grasp")
        except ConfigError as exc:
            raise ConfigError(f"pick-point strategy 'learned': {exc}") from None
        self.model_path: Path = self.model.path

    def check_camera(self, camera) -> None:
        """Refuse, with a :class:`~bedtask.errors.ConfigError`, a camera whose depth images are not of the size
        the network was trained on (``camera``: a driver, its ``intrinsics`` or ``(width, height)``; a driver
        that does not say is not checked): call it when the run is built, before anything moves."""
        self.model.check_camera(camera, user="pick-point strategy 'learned'")

    def predict(self, depth: np.ndarray) -> tuple[float, float, float]:
        """``(u, v, ms)``: the network's raw pick point for one depth image (an RGB image for an RGB network)
        and the inference time."""
        from ..learning.model import torch_threads

        with torch_threads(self.threads):
            t0 = time.perf_counter()
            uv = self.model.predict_points([depth])[0]
            ms = 1000.0 * (time.perf_counter() - t0)
        return float(uv[0]), float(uv[1]), ms

    def propose(self, obs: Observation, side: Side) -> PickPointResult:
        w, h = self.model.image_size
        # obs.depth, or obs.rgb for an RGB network; ValueError for a size the network was not trained on
        u, v, ms = self.predict(self.model.image_of(obs))
        info = {"model": self.model_path.name, "raw": [round(u, 2), round(v, 2)], "ms": round(ms, 2)}
        if self.model.input != "depth":
            info["input"] = self.model.input
        if not (np.isfinite(u) and np.isfinite(v)):
            return PickPointResult.none("the grasp network's output is not finite", **info)
        if self.clip:
            u, v = float(np.clip(u, 0, w - 1)), float(np.clip(v, 0, h - 1))
        if 0 <= round(u) <= w - 1 and 0 <= round(v) <= h - 1:
            u, v = float(round(u)), float(round(v))  # acted on at the whole pixel (outside: refused as it is)
        if self.snap > 0 and 0 <= u <= w - 1 and 0 <= v <= h - 1:
            u, v, moved = self._snap(obs, side, u, v)
            if moved:
                info["snapped"] = round(moved, 1)
        if self.reach == "nearest" and 0 <= u <= w - 1 and 0 <= v <= h - 1:
            ws = self.workspace(side)
            try:
                point = grasp_point_from_depth(obs, u, v)
            except InvalidTarget:  # no valid depth around the pixel: the grasp-pull refuses it with that reason
                point = None
            if point is not None and not ws.contains(point):
                near = nearest_reachable_blanket(obs, point, ws, self.bed, self.min_height)
                info["out_of_reach"] = True
                if near is None:
                    return PickPointResult.none("the network's point is out of reach and no blanket is within "
                                                "reach", **info)
                u, v, d = near
                info["distance_to_point"] = round(d, 4)
        return PickPointResult.found(u, v, **info)

    def _snap(self, obs: Observation, side: Side, u: float, v: float) -> tuple[float, float, float]:
        """The nearest blanket pixel to the pixel ``(u, v)`` within ``snap`` px (of equally near ones the first in
        row-major order: squared distances in integers, exact), and how far it moved (0: not moved)."""
        self._cloth.bed = self.bed
        hmap, _ = self._cloth.height_map(obs, side)
        cloth = hmap > self.min_height
        ui, vi = int(round(u)), int(round(v))
        if cloth[vi, ui] or not cloth.any():
            return u, v, 0.0
        vs, us = np.nonzero(cloth)
        d2 = (us.astype(np.int64) - ui) ** 2 + (vs.astype(np.int64) - vi) ** 2
        k = int(np.argmin(d2))
        if d2[k] > self.snap ** 2:
            return u, v, 0.0
        return float(us[k]), float(vs[k]), float(np.sqrt(d2[k]))

    def __repr__(self) -> str:
        return (f"LearnedStrategy(model={str(self.model_path)!r}, clip={self.clip}, threads={self.threads}, "
                f"snap={self.snap}, min_height={self.min_height}, reach={self.reach!r})")
