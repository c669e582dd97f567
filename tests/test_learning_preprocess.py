"""The paper's Section 4.1 preprocessing and augmentation, transform by transform."""

from __future__ import annotations

import numpy as np
import pytest

from bedtask.learning.preprocess import (
    Preprocessing,
    augment,
    black_dots,
    black_white_dots,
    gaussian_noise,
    mirror,
    preprocess_depth,
    scale_depth,
    uniform_noise,
)


def grey(h=480, w=640, value=128.0):
    return np.full((h, w), value, np.float32)


def test_cutoff_and_scaling():
    d = np.array([[0.0, 0.7, 1.4, 1.41], [np.nan, np.inf, -1.0, 2.0]], np.float32)
    s = scale_depth(d)
    assert s.dtype == np.float32
    np.testing.assert_allclose(s[0], [0.0, 127.5, 255.0, 0.0], atol=1e-3)
    assert np.all(s[1] == 0)  # NaN, inf, negative, beyond the cut-off: no return
    with pytest.raises(ValueError, match="HxW"):
        scale_depth(np.zeros((4, 4, 3)))


def test_preprocess_triplicates_and_resizes():
    d = np.linspace(0.5, 1.3, 640 * 480, dtype=np.float32).reshape(480, 640)
    x = preprocess_depth(d)
    assert x.shape == (448, 448, 3) and x.dtype == np.float32
    assert np.array_equal(x[..., 0], x[..., 1]) and np.array_equal(x[..., 1], x[..., 2])
    assert 0 <= x.min() and x.max() <= 255
    small = preprocess_depth(d, Preprocessing(size=(224, 224)))
    assert small.shape == (224, 224, 3)
    p = Preprocessing(size=(224, 160))
    assert Preprocessing.from_dict(p.to_dict()) == p


def test_uniform_noise_is_bounded():
    rng = np.random.default_rng(0)
    img = grey()
    diff = uniform_noise(img, rng) - img
    assert diff.min() >= -4 and diff.max() <= 4
    assert abs(diff.mean()) < 0.05 and diff.std() == pytest.approx(8 / np.sqrt(12), rel=0.02)


def test_gaussian_noise_sigma_15():
    diff = gaussian_noise(grey(), np.random.default_rng(1)) - grey()
    assert diff.std() == pytest.approx(15.0, rel=0.02) and abs(diff.mean()) < 0.1
    assert gaussian_noise(grey(value=250.0), np.random.default_rng(1)).max() <= 255  # clipped


def test_black_dots_on_0_4_percent():
    out = black_dots(grey(), np.random.default_rng(2))
    frac = (out == 0).mean()
    assert frac == pytest.approx(0.004, abs=1e-5)
    assert np.all(out[out != 0] == 128)


def test_black_or_white_dots_on_0_4_percent():
    out = black_white_dots(grey(), np.random.default_rng(3))
    black, white = (out == 0).mean(), (out == 255).mean()
    assert black + white == pytest.approx(0.004, abs=1e-5)
    assert black > 0.001 and white > 0.001


def test_mirror_flips_image_and_label():
    img = np.arange(12, dtype=np.float32).reshape(3, 4)
    m, lab = mirror(img, (0.0, 2.0))
    assert np.array_equal(m[:, 0], img[:, 3]) and lab == (3.0, 2.0)
    back, lab2 = mirror(m, lab)
    assert np.array_equal(back, img) and lab2 == (0.0, 2.0)


def test_augment_gives_ten_images_with_consistent_labels():
    img = np.zeros((480, 640), np.float32)
    img[100:110, 500:510] = 200.0  # a bright patch at the label
    out = augment(img, (505.0, 105.0), np.random.default_rng(4))
    assert len(out) == 10
    names = [n for n, _, _ in out]
    assert names[:5] == ["original", "uniform", "gaussian", "black_dots", "black_white_dots"]
    for name, a, (u, v) in out:
        assert a.shape == img.shape
        # the label still sits on the patch (possibly mirrored)
        assert a[int(v), int(round(u))] > 100, name
    assert out[5][2] == (639 - 505.0, 105.0)
    # seeded: the same rng seed gives the same augmentations
    again = augment(img, (505.0, 105.0), np.random.default_rng(4))
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(out, again, strict=True))
