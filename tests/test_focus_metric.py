"""Focus metrics (Grad-CAM heatmap vs silhouette) against a NumPy reference of the formulas."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from walkintent.metrics import CamMaskDice, CamMaskFocus, CamMaskIoU
from walkintent.metrics.functional import (
    cam_mask_scores,
    motion_intensity,
    motion_soft_dice,
    outside_mask_share,
)


def _ref(h: np.ndarray, m: np.ndarray, w: np.ndarray, thr: float) -> dict[str, np.ndarray]:
    out: dict[str, list[float]] = {"dice": [], "iou": [], "outside": [], "motion_dice": []}
    for hi, mi, wi in zip(h, m, w, strict=True):
        p, t = hi >= thr, mi >= 0.5
        tp, fp, fn = (p & t).sum(), (p & ~t).sum(), (~p & t).sum()
        out["dice"].append(1.0 if tp + fp + fn == 0 else 2 * tp / (2 * tp + fp + fn))
        out["iou"].append(1.0 if tp + fp + fn == 0 else tp / (tp + fp + fn))
        out["outside"].append(0.0 if hi.sum() == 0 else (hi * ~t).sum() / hi.sum())
        g = t * wi
        g = g / g.max() if g.max() > 0 else g * 0
        den = hi.sum() + g.sum()
        out["motion_dice"].append(1.0 if den == 0 else 2 * (hi * g).sum() / den)
    return {k: np.array(v) for k, v in out.items()}


def _batch(rng: np.random.Generator, b: int, s: int = 8) -> tuple[np.ndarray, ...]:
    h = rng.random((b, 1, s, s))
    h[0] = 0.0  # an all-zero heatmap
    m = (rng.random((b, 1, s, s)) > 0.6).astype(np.float32)
    m[1] = 0.0  # an empty mask
    if b > 2:
        h[2], m[2] = 0.1, 0.0  # both empty after thresholding -> 1
    img = rng.random((b, 3, s, s)).astype(np.float32)
    return h.astype(np.float32), m, img


@pytest.mark.parametrize("thr", [0.5, 0.3])
def test_functional_matches_numpy(thr: float) -> None:
    h, m, img = _batch(np.random.default_rng(0), 6)
    w = np.abs(img - 0.5).mean(axis=1)
    ref = _ref(h[:, 0], m[:, 0], w, thr)
    got = cam_mask_scores(torch.from_numpy(h), torch.from_numpy(m), thr)
    np.testing.assert_allclose(got["dice"].numpy(), ref["dice"], rtol=1e-6)
    np.testing.assert_allclose(got["iou"].numpy(), ref["iou"], rtol=1e-6)
    np.testing.assert_allclose(
        outside_mask_share(torch.from_numpy(h), torch.from_numpy(m)).numpy(),
        ref["outside"],
        rtol=1e-6,
    )
    motion = motion_intensity(torch.from_numpy(img), "dif")
    np.testing.assert_allclose(motion.numpy(), w, rtol=1e-6)
    np.testing.assert_allclose(
        motion_soft_dice(torch.from_numpy(h), torch.from_numpy(m), motion).numpy(),
        ref["motion_dice"],
        rtol=1e-6,
    )


def test_motion_intensity_add_uses_median_background() -> None:
    img = torch.full((1, 3, 4, 4), 0.2)
    img[0, :, 1, 1] = 0.8
    w = motion_intensity(img, "add")
    assert w[0, 1, 1].item() == pytest.approx(0.6)
    assert w.sum().item() == pytest.approx(0.6)
    with pytest.raises(ValueError):
        motion_intensity(img, "sub")


def test_metric_accumulates_like_numpy() -> None:
    rng = np.random.default_rng(1)
    metric, dice, iou = CamMaskFocus(threshold=0.4), CamMaskDice(0.4), CamMaskIoU(0.4)
    refs: list[dict[str, np.ndarray]] = []
    for b in (5, 3, 7):
        h, m, img = _batch(rng, b)
        w = np.abs(img - 0.5).mean(axis=1)
        refs.append(_ref(h[:, 0], m[:, 0], w, 0.4))
        th, tm = torch.from_numpy(h), torch.from_numpy(m)
        metric.update(th, tm, motion_intensity(torch.from_numpy(img)))
        dice.update(th, tm)
        iou.update(th, tm)
        # batch by batch: a fresh metric equals this batch's reference
        one = CamMaskFocus(threshold=0.4)
        one.update(th, tm)
        assert one.compute()["dice"].item() == pytest.approx(refs[-1]["dice"].mean(), abs=1e-6)
    out = metric.compute()
    for key in ("dice", "iou", "outside", "motion_dice"):
        values = np.concatenate([r[key] for r in refs])
        assert out[key].item() == pytest.approx(values.mean(), abs=1e-6), key
        assert out[f"{key}_std"].item() == pytest.approx(values.std(), abs=1e-5), key
    assert dice.compute().item() == pytest.approx(out["dice"].item(), abs=1e-7)
    assert iou.compute().item() == pytest.approx(out["iou"].item(), abs=1e-7)
    assert int(metric.n_images) == 15


def test_no_motion_key_without_motion_and_bad_threshold() -> None:
    metric = CamMaskFocus()
    metric.update(torch.rand(2, 1, 4, 4), torch.ones(2, 1, 4, 4))
    assert "motion_dice" not in metric.compute()
    with pytest.raises(ValueError):
        CamMaskFocus(threshold=1.5)
