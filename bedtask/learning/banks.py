"""What the networks train on, held in memory: the frozen extractor's features of every (augmented) frame
(:class:`FeatureBank`, cached on disk) and the network inputs themselves (:class:`ImageBank`, for training
through the extractor)."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .dataset import Dataset
from .log import progress
from .preprocess import Preprocessing, augment, scale_depth, scale_rgb, to_network_input

log = logging.getLogger(__name__)


def image_size_of(ds: Dataset) -> tuple[int, int]:
    """The ``(width, height)`` all of the dataset's images share (``ConfigError`` if they differ)."""
    sizes = {s.size for s in ds}
    if len(sizes) > 1:
        raise ConfigError(f"{ds.root}: the images have different sizes {sorted(sizes)}; train on one size")
    return sizes.pop() if sizes else (640, 480)



@dataclass
class FeatureBank:
    """Frozen-extractor features of (augmented) frames, one row per image.

    ``feats`` (N, C, h, w) float16; per row: ``sample`` (index into ``samples``),
    ``aug`` (0 = the original image), ``target`` (N, 2) the normalised pick point
    (NaN when the frame has no label), ``covered`` (N,) the success label, and
    ``group`` the rollout index (for grouped folds).
    """

    feats: np.ndarray
    sample: np.ndarray
    aug: np.ndarray
    target: np.ndarray
    covered: np.ndarray
    group: np.ndarray
    sample_ids: list[str]
    rollouts: list[str]

    def rows(self, samples_mask: np.ndarray | None = None, labelled: bool = False,
             original_only: bool = False) -> np.ndarray:
        keep = np.ones(len(self.sample), bool)
        if samples_mask is not None:
            keep &= samples_mask[self.sample]
        if labelled:
            keep &= np.isfinite(self.target[:, 0])
        if original_only:
            keep &= self.aug == 0
        return np.flatnonzero(keep)


def covered_of(ds: Dataset) -> np.ndarray:
    """Per sample its ``covered`` label as 1.0/0.0, NaN where coverage was not measured (a recorded frame;
    the success network's rows skip it, :func:`~bedtask.learning.dataset.truth_mask`)."""
    return np.array([np.nan if s.covered is None else float(s.covered) for s in ds], np.float32)


def network_inputs(ds: Dataset, prep: Preprocessing, augmented: bool, seed: int):
    """Yield ``(sample index, variant index, network input H×W×3, label (u, v))`` for every frame of ``ds``:
    10 variants per frame with ``augmented`` (:func:`~bedtask.learning.preprocess.augment`), else the
    original only.  Deterministic in ``seed``; the label is ``(0, 0)`` for a frame without one.  The image is
    the frame's depth image, or its RGB image for ``prep.input == "rgb"``."""
    rng = np.random.default_rng([seed, 5])
    for i, s in enumerate(ds):
        if prep.input == "rgb":
            scaled = scale_rgb(s.rgb())
        else:
            scaled = scale_depth(s.depth(), prep.cutoff)
        lab = s.label if s.label is not None else (0.0, 0.0)
        variants = augment(scaled, lab, rng) if augmented else [("original", scaled, lab)]
        for k, (_, img, lab_k) in enumerate(variants):
            yield i, k, to_network_input(img, prep), lab_k



@dataclass
class ImageBank:
    """Network inputs held in memory, one row per (augmented) image, in the order of :func:`compute_features`'
    rows: what training *through* the extractor needs (fine-tuning, the frozen-vs-full ablation).

    ``images`` (N, H, W) float16, one channel of the three identical ones of a depth input, or (N, 3, H, W)
    for an RGB input (``prep.input``); ``target`` (N, 2) the normalised pick point (NaN without a label) and
    ``covered`` (N,) the success label, as in :class:`FeatureBank`.  36,000 depth images at 224 × 224 take
    3.6 GB; RGB images three times that.
    """

    images: np.ndarray
    target: np.ndarray
    covered: np.ndarray

    @classmethod
    def build(cls, ds: Dataset, prep: Preprocessing, augmented: bool, seed: int) -> ImageBank:
        from .nets import to_target

        per = 10 if augmented else 1
        n = len(ds) * per
        rgb = prep.input == "rgb"
        images = np.empty((n, 3, prep.size[1], prep.size[0]) if rgb else (n, prep.size[1], prep.size[0]),
                          np.float16)
        target = np.full((n, 2), np.nan, np.float32)
        covered = np.repeat(covered_of(ds), per)
        w, h = image_size_of(ds)
        t0 = time.perf_counter()
        for j, (i, _, img, lab) in enumerate(network_inputs(ds, prep, augmented, seed)):
            images[j] = img.transpose(2, 0, 1) if rgb else img[..., 0]
            if ds.samples[i].label is not None:
                target[j] = to_target(lab[0], lab[1], w, h)
        log.info(f"images: {n} network inputs in memory ({images.nbytes / 1e9:.1f} GB, "
                     f"{time.perf_counter() - t0:.0f} s)")
        return cls(images, target, covered)

    def rows(self, labelled: bool = False) -> np.ndarray:
        return np.flatnonzero(np.isfinite(self.target[:, 0])) if labelled else np.arange(len(self.images))

    def inputs(self, idx):
        """``(B, 3, H, W)`` float32 tensor of rows ``idx``."""
        import torch

        if self.images.ndim == 4:  # RGB: the three channels as stored
            return torch.from_numpy(self.images[idx].astype(np.float32))
        return torch.from_numpy(np.repeat(self.images[idx][:, None].astype(np.float32), 3, axis=1))

    def through_network(self, net, idx):
        """The raw head output of rows ``idx`` through the whole network (``train_head``'s ``forward``)."""
        return net.head_forward(net.features(self.inputs(idx)))



def extractor_key(extractor, prep: Preprocessing, augmented: bool, ds: Dataset, seed: int) -> str:
    """A hash that identifies a feature bank: the extractor's weights, the preprocessing, the augmentation
    and seed, and the frames themselves (the dataset folder and every manifest row used, labels included:
    two datasets collected with the same seeds have the same sample ids)."""
    h = hashlib.sha1()
    for k, v in sorted(extractor.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().numpy().tobytes())
    rows = [s.row for s in ds]
    h.update(json.dumps([prep.to_dict(), augmented, seed, str(Path(ds.root).resolve()), rows]).encode())
    if ds.sources:  # several datasets: their folders too
        h.update(json.dumps([str(Path(src.root).resolve()) for src in ds.sources]).encode())
    return h.hexdigest()[:16]


def _load_cached(f_path: Path, m_path: Path, n: int):
    """A cached bank's ``(features, metadata)``, or ``None`` if it is missing, torn or of the wrong length."""
    if not (f_path.is_file() and m_path.is_file()):
        return None
    try:
        m = dict(np.load(m_path, allow_pickle=False))
        feats = np.load(f_path, mmap_mode="r")
    except (OSError, ValueError, EOFError):
        return None
    if feats.shape[0] != n or any(len(m.get(k, ())) != n for k in ("sample", "aug", "target", "covered", "group")):
        return None
    return feats, m


def compute_features(ds: Dataset, extractor, prep: Preprocessing, augmented: bool, seed: int,
                     batch: int = 8, cache_dir: Path | None = None) -> FeatureBank:
    """The :class:`FeatureBank` of ``ds`` (10 rows per frame with ``augmented``, else 1).

    With ``cache_dir``, the bank is saved there and reused when the same
    extractor, preprocessing and frames ask for it again.
    """
    ids = [s.id for s in ds]
    per = 10 if augmented else 1
    key = extractor_key(extractor, prep, augmented, ds, seed)
    if cache_dir is not None:
        f_path, m_path = cache_dir / f"features-{key}.npy", cache_dir / f"features-{key}.npz"
        cached = _load_cached(f_path, m_path, len(ds) * per)
        if cached is not None:
            feats, m = cached
            log.info(f"features: reusing {f_path.name} ({len(m['sample'])} images)")
            return FeatureBank(feats, m["sample"], m["aug"], m["target"], m["covered"], m["group"], ids,
                               ds.rollouts())
    t0 = time.perf_counter()
    bank = _extract(ds, extractor, prep, augmented, seed, batch)
    if cache_dir is not None:
        _save_cached(bank, f_path, m_path)
    log.info(f"features: {len(bank.feats)} images of {len(ds)} frames ({time.perf_counter() - t0:.0f} s)")
    return bank


def _extract(ds: Dataset, extractor, prep: Preprocessing, augmented: bool, seed: int, batch: int) -> FeatureBank:
    """Run every network input of ``ds`` (:func:`network_inputs`) through ``extractor``, ``batch`` at a time."""
    import torch

    from .nets import images_to_tensor, to_target

    per = 10 if augmented else 1
    rollouts = ds.rollouts()
    rindex = {r: i for i, r in enumerate(rollouts)}
    n = len(ds) * per
    extractor.eval()
    w, h = image_size_of(ds)
    fw, fh = extractor.feature_size(*prep.size)
    feats = np.empty((n, extractor.out_channels, fh, fw), np.float16)
    target = np.full((n, 2), np.nan, np.float32)
    pending: list[np.ndarray] = []
    row = 0

    def flush():
        nonlocal row
        with torch.no_grad():
            f = extractor(images_to_tensor(np.stack(pending))).numpy()
        feats[row:row + len(f)] = f.astype(np.float16)
        row += len(f)
        pending.clear()

    with progress(total=len(ds) * per, desc="features", unit="image") as bar:
        for i, k, img, lab_k in network_inputs(ds, prep, augmented, seed):
            pending.append(img)
            if ds.samples[i].label is not None:
                target[i * per + k] = to_target(lab_k[0], lab_k[1], w, h)
            if len(pending) >= batch:
                flush()
            bar.update(1)
    if pending:
        flush()
    return FeatureBank(feats, np.repeat(np.arange(len(ds)), per), np.tile(np.arange(per), len(ds)), target,
                       np.repeat(covered_of(ds), per), np.repeat(np.array([rindex[s.rollout] for s in ds], int), per),
                       [s.id for s in ds], rollouts)


def _save_cached(bank: FeatureBank, f_path: Path, m_path: Path) -> None:
    """Save ``bank`` where :func:`_load_cached` finds it: to temporary names, then renamed into place (the
    metadata last), so a kill never leaves a torn cache."""
    f_path.parent.mkdir(parents=True, exist_ok=True)
    tmp_f, tmp_m = f_path.with_suffix(".tmp.npy"), m_path.with_suffix(".tmp.npz")
    np.save(tmp_f, bank.feats)
    np.savez(tmp_m, sample=bank.sample, aug=bank.aug, target=bank.target, covered=bank.covered, group=bank.group)
    os.replace(tmp_f, f_path)
    os.replace(tmp_m, m_path)
