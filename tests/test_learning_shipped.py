"""The shipped models: their records name only what a fresh clone has, and their predictions stay as they were."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bedtask.learning.model import MODELS_DIR, load_model

ROOT = Path(__file__).resolve().parents[1]


def _strings(value):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _strings(k)
            yield from _strings(v)
    elif isinstance(value, list | tuple):
        for v in value:
            yield from _strings(v)
    elif isinstance(value, str):
        yield value


def _paths(record) -> list[str]:
    """Every string of a record that looks like a file or folder path (a slash, or a file suffix)."""
    return [s for s in _strings(record)
            if "/" in s or s.endswith((".pt", ".pth", ".json", ".csv", ".npy", ".npz", ".png"))]


@pytest.mark.parametrize("kind", ["grasp", "success"])
def test_a_shipped_record_names_only_files_of_the_repository(kind):
    rec = dict(load_model(kind=kind).record)
    assert rec.pop("format") == "bedtask-picknet/1"
    for path in _paths(rec):
        assert (ROOT / path).exists(), f"{kind}.pt names {path!r}, which a fresh clone lacks"
    assert rec["config"]["extractor"] is None  # the shipped bedtask/models/extractor.pt


def test_the_extractor_record_names_only_files_of_the_repository():
    rec = json.loads((MODELS_DIR / "extractor.json").read_text(encoding="utf-8"))
    for word in rec["command"].split():
        if "/" in word:
            assert (ROOT / word).exists(), f"extractor.json's command names {word!r}, which a fresh clone lacks"
    assert (MODELS_DIR / rec["file"]).is_file()


def _depths():
    rng = np.random.default_rng(7)
    out = []
    for k in range(3):
        v, u = np.mgrid[0:480, 0:640]
        d = 1.0 + 0.3 * np.sin(u / (60.0 + 20 * k)) * np.cos(v / 50.0) + 0.05 * rng.standard_normal((480, 640))
        d[100 + 40 * k:220 + 40 * k, 200:420] -= 0.25
        out.append(d.astype(np.float32))
    return out


#: what the shipped networks predicted for :func:`_depths` before their records were rewritten (in float32, on
#: one CPU: other CPUs, thread counts and the double-precision predictions differ in the last float32 bits)
POINTS = [[100.53619384765625, 231.54017597436905], [83.15906524658203, 228.8801497220993],
          [100.83406448364258, 229.64725255966187]]
COVERED = [0.1191444336644258, 0.08345047341443526, 1.8278592749511322e-06]
PEAK = [0.10173590618153878, 0.07752777409678371, 0.05632630515002267]

#: How far a pick point may lie from :data:`POINTS`: a point is acted on at its whole pixel, so what matters is
#: that pixel; 0.01 px is a hundredth of the pixel (a model that moved a point by a pixel, or by a tenth of one,
#: fails) and far above float rounding (the last bits of float32, which differ between CPUs).  None of
#: :data:`POINTS` lies within it of a half pixel, so the pixels acted on are asserted too.
POINT_TOL_PX = 0.01
#: The success network's probabilities: the checker decides on them rounded to 1e-6; a model that changed moves
#: them by far more than this, float rounding by far less.
COVERED_TOL = 1e-5
#: The score map's peak probability, relative (the softmax of logits that float rounding moves in their last
#: float32 bits).
PEAK_RTOL = 1e-4


def test_the_shipped_models_predict_as_before():
    grasp, success = load_model(kind="grasp"), load_model(kind="success")
    depths = _depths()
    points = grasp.predict_points(depths)
    np.testing.assert_allclose(points, POINTS, rtol=0, atol=POINT_TOL_PX)
    assert np.all(np.abs(np.asarray(POINTS) % 1 - 0.5) > POINT_TOL_PX)  # so the pixels below are those acted on
    np.testing.assert_array_equal(np.round(points), np.round(POINTS))
    np.testing.assert_allclose(grasp.predict_scores(depths).max(axis=(1, 2)), PEAK, rtol=PEAK_RTOL, atol=0)
    covered = success.predict_covered(depths)
    np.testing.assert_allclose(covered, COVERED, rtol=0, atol=COVERED_TOL)
    assert list(covered >= 0.5) == [p >= 0.5 for p in COVERED]  # the checker's decisions


#: sha256 of the depth augmentation of :func:`_depths`' first image (scaled, 10 variants, seed 3), computed by the
#: code from before RGB inputs existed: elementwise float32 operations and numpy's generator, the same everywhere
AUGMENTED_SHA256 = "c9f83a9366f9eb3a6893b8412ad5377f9c77758bc765855bf3449785eb0258ee"


def test_the_shipped_models_take_depth_and_the_depth_path_is_as_it_was():
    import hashlib

    from bedtask.learning.preprocess import Preprocessing, augment, scale_depth

    for kind in ("grasp", "success"):
        m = load_model(kind=kind)
        assert m.input == "depth" and "input" not in m.record["preprocessing"]  # no key: depth
        assert "input" not in m.record["config"]
    assert Preprocessing(size=(224, 224)).to_dict() == {"cutoff": 1.4, "size": [224, 224]}  # feature-cache keys
    h = hashlib.sha256()
    for _, img, _ in augment(scale_depth(_depths()[0]), (320.5, 200.25), np.random.default_rng(3)):
        h.update(np.ascontiguousarray(img, np.float32).tobytes())
    assert h.hexdigest() == AUGMENTED_SHA256
