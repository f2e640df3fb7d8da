"""Input forms, crop, resize/pad and augmentation on hand-made frames (exact values)."""

from __future__ import annotations

import numpy as np
import pytest

from walkintent.data.augment import Augmenter, sample_seed
from walkintent.data.inputs import (
    combine,
    crop,
    fit_size,
    make_input,
    make_inputs,
    pad_value,
    resize_pad,
)
from walkintent.errors import ConfigError


def _window(values: list[int], h: int = 4, w: int = 4) -> np.ndarray:
    return np.stack([np.full((h, w, 3), v, dtype=np.uint8) for v in values])


def test_dif_maps_signed_difference_to_unit_range() -> None:
    # last − first only: the middle frames do not matter.
    assert combine(_window([0, 99, 7, 255]), "dif")[0, 0, 0] == pytest.approx(1.0)
    assert combine(_window([255, 0, 0, 0]), "dif")[0, 0, 0] == pytest.approx(0.0)
    assert combine(_window([40, 1, 2, 40]), "dif")[0, 0, 0] == pytest.approx(0.5)
    assert combine(_window([10, 0, 0, 61]), "dif")[0, 0, 0] == pytest.approx((51 + 255) / 510)


def test_add_maps_sum_to_unit_range() -> None:
    image = combine(_window([255, 255, 255, 255]), "add")
    assert image.dtype == np.float32 and image.shape == (4, 4, 3)
    assert image[0, 0, 0] == pytest.approx(1.0)
    assert combine(_window([1, 2, 3, 4]), "add")[0, 0, 0] == pytest.approx(10 / 1020)


def test_combine_is_per_pixel_and_batched() -> None:
    rng = np.random.default_rng(0)
    windows = rng.integers(0, 256, (3, 4, 5, 6, 3), dtype=np.uint8)
    dif = combine(windows, "dif")
    expected = (windows[:, 3].astype(np.float32) - windows[:, 0] + 255) / 510
    np.testing.assert_allclose(dif, expected, rtol=1e-6)
    add = combine(windows, "add")
    np.testing.assert_allclose(add, windows.astype(np.float32).sum(1) / 1020, rtol=1e-6)
    with pytest.raises(ConfigError, match="unknown input form"):
        combine(windows, "sum")


def test_crop_uses_x_y_w_h() -> None:
    image = np.arange(6 * 8).reshape(1, 6, 8, 1)
    out = crop(image, (2, 1, 3, 4))
    assert out.shape == (1, 4, 3, 1)
    assert out[0, 0, 0, 0] == 1 * 8 + 2
    with pytest.raises(ConfigError, match="does not fit"):
        crop(image, (6, 0, 3, 4))


def test_resize_keeps_aspect_and_pads_centred() -> None:
    assert fit_size(144, 80, 224) == (224, 124)
    image = np.full((8, 4, 3), 0.25, dtype=np.float32)  # tall: 8×4 → 16×8, padded to 16×16
    out = resize_pad(image, 16, fill=0.5)
    assert out.shape == (16, 16, 3)
    assert np.all(out[:, 4:12] == 0.25)
    assert np.all(out[:, :4] == 0.5) and np.all(out[:, 12:] == 0.5)
    same = resize_pad(np.zeros((16, 16, 3), np.float32), 16, 0.5)
    assert np.all(same == 0)


def test_shrinking_uses_area_average() -> None:
    image = np.zeros((4, 4, 3), dtype=np.float32)
    image[:2, :2] = 1.0  # top-left quadrant
    out = resize_pad(image, 2, fill=0.0)
    np.testing.assert_allclose(out[..., 0], [[1.0, 0.0], [0.0, 0.0]])
    image[0, 0] = 0.0  # area averaging, not sampling: 3/4 of the quadrant
    assert resize_pad(image, 2, 0.0)[0, 0, 0] == pytest.approx(0.75)


def test_make_input_pads_with_the_forms_no_content_value() -> None:
    frames = _window([0, 0, 0, 255], h=8, w=4)
    dif = make_input(frames, "dif", 16)
    assert pad_value("dif") == 0.5 and pad_value("add") == 0.0
    assert dif[0, 0, 0] == 0.5 and dif[8, 8, 0] == pytest.approx(1.0)
    add = make_input(frames, "add", 16)
    assert add[0, 0, 0] == 0.0 and add[8, 8, 0] == pytest.approx(0.25)
    batch = make_inputs(np.stack([frames, frames]), "dif", 16)
    np.testing.assert_array_equal(batch[1], dif)


def test_make_input_takes_one_window_only() -> None:
    """A single frame or a batch is refused: make_input is one window, make_inputs a batch."""
    frames = _window([0, 0, 0, 255], h=8, w=4)
    for wrong in (frames[0], np.stack([frames, frames])):
        with pytest.raises(ValueError, match="one window"):
            make_input(wrong, "dif", 16)


def test_crop_happens_before_resize() -> None:
    frames = np.zeros((4, 8, 8, 3), dtype=np.uint8)
    frames[-1, :, 4:] = 255  # the right half changes
    out = make_input(frames, "dif", 8, roi=(4, 0, 4, 8))  # crop the right half: 8×4 → 8×4 +pad
    assert np.all(out[:, 2:6] == pytest.approx(1.0))
    assert np.all(out[:, :2] == 0.5)


def test_augmentation_is_seeded_per_sample_and_keeps_range() -> None:
    rng = np.random.default_rng(1)
    image = rng.random((32, 32, 3), dtype=np.float32)
    aug = Augmenter("dif", seed=7)
    a = aug(image.copy(), epoch=0, index=3)
    b = Augmenter("dif", seed=7)(image.copy(), epoch=0, index=3)
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.float32 and a.shape == image.shape
    outs = [aug(image.copy(), 0, i) for i in range(20)]
    assert any(not np.array_equal(o, image) for o in outs)
    assert len({o.tobytes() for o in outs}) > 5
    assert all(o.min() >= 0.0 and o.max() <= 1.0 for o in outs)
    assert sample_seed(7, 0, 3) != sample_seed(7, 1, 3) != sample_seed(8, 0, 3)


def test_augmentation_never_flips() -> None:
    """A left-right gradient keeps its direction (a flip would swap turn right and left)."""
    image = np.repeat(np.linspace(0, 1, 32, dtype=np.float32)[None, :, None], 32, 0)
    image = np.repeat(image, 3, 2)
    aug = Augmenter("add", seed=0)
    for i in range(30):
        out = aug(image.copy(), 0, i)
        row = out[16, 8:24, 0]
        assert row[-1] >= row[0]


def test_add_light_keeps_the_padding_at_zero_and_is_a_gain() -> None:
    """ADD's brightness/contrast touch the content only: the padding stays exactly 0 (as at
    evaluation), and a uniform content is multiplied by a gain (Keras' brightness_range)."""
    from walkintent.data.augment import AugmentConfig, content_box

    frames = np.full((4, 32, 12, 3), 100, dtype=np.uint8)  # tall crop: padding left and right
    image = make_input(frames, "add", 32)
    rows, cols = content_box(image, 0.0)
    assert (rows, cols) == (slice(0, 32), slice(10, 22))
    config = AugmentConfig(p_brightness_contrast=1.0, p_affine=0.0, p_blur=0.0)
    aug = Augmenter("add", seed=3, config=config)
    gains = []
    for index in range(20):
        out = aug(image.copy(), 0, index)
        assert (out[:, :10] == 0).all() and (out[:, 22:] == 0).all()
        content = out[rows, cols]
        assert np.ptp(content) < 1e-6  # uniform stays uniform: contrast about its own mean
        gains.append(float(content[0, 0, 0] / image[0, 10, 0]))
    assert min(gains) >= 0.8 - 1e-6 and max(gains) <= 1.2 + 1e-6
    assert np.ptp(gains) > 0.1
