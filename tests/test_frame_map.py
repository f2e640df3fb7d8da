"""Per-frame AP / mAP against scikit-learn's average_precision_score: ties, empty classes."""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest
import torch
from sklearn.metrics import average_precision_score

from walkintent.metrics import FrameMeanAveragePrecision
from walkintent.metrics.functional import frame_average_precision

K = 4


def sklearn_ap(probabilities: np.ndarray, targets: np.ndarray) -> list[float]:
    """scikit-learn's per-class AP (NaN for a class without positives)."""
    return [
        float(average_precision_score(targets == k, probabilities[:, k]))
        if (targets == k).any()
        else math.nan
        for k in range(probabilities.shape[1])
    ]


def random_case(seed: int, n: int, levels: int | None, absent: int | None):
    """Softmax-like rows; ``levels`` rounds the scores to that many values (many ties);
    ``absent`` is a class no frame belongs to."""
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(K), size=n)
    if levels is not None:
        p = np.round(p * levels) / levels
    classes = [k for k in range(K) if k != absent]
    targets = rng.choice(classes, size=n)
    return p.astype(np.float32), targets


@pytest.mark.parametrize(
    ("seed", "n", "levels", "absent"),
    [(0, 50, None, None), (1, 200, 4, None), (2, 120, 3, 3), (3, 7, 2, 1), (4, 300, 10, 0)],
)
def test_matches_sklearn_with_ties_and_a_class_without_positives(seed, n, levels, absent):
    p, y = random_case(seed, n, levels, absent)
    ap, mean = frame_average_precision(torch.from_numpy(p), torch.from_numpy(y), K)
    want = sklearn_ap(p.astype(np.float64), y)
    np.testing.assert_allclose(ap.numpy(), want, rtol=1e-12, atol=1e-12, equal_nan=True)
    assert float(mean) == pytest.approx(np.nanmean(want), abs=1e-12)
    if absent is not None:
        assert math.isnan(float(ap[absent]))


def test_hand_computed_ties() -> None:
    # class 0 scores 0.9 (pos), 0.5 (pos), 0.5 (neg), 0.1 (neg): the tied pair enters together,
    # so the curve points are (R 1/2, P 1) and (R 1, P 2/3): AP = 1/2 * 1 + 1/2 * 2/3 = 5/6.
    p = torch.tensor([[0.9, 0.1], [0.5, 0.5], [0.5, 0.5], [0.1, 0.9]])
    y = torch.tensor([0, 0, 1, 1])
    ap, mean = frame_average_precision(p, y, 2)
    assert float(ap[0]) == pytest.approx(5 / 6)
    # class 1: 0.9 (pos), 0.5 x2 (one pos), 0.1 (neg): (R 1/2, P 1), (R 1, P 2/3) -> 5/6 too
    assert float(ap[1]) == pytest.approx(5 / 6) and float(mean) == pytest.approx(5 / 6)


def test_no_positives_anywhere_is_nan_and_bad_input_is_refused() -> None:
    ap, mean = frame_average_precision(torch.zeros(0, K), torch.zeros(0, dtype=torch.long), K)
    assert torch.isnan(ap).all() and math.isnan(float(mean))
    with pytest.raises(ValueError, match=r"\[N, 4\]"):
        frame_average_precision(torch.zeros(3, 3), torch.zeros(3, dtype=torch.long), K)
    with pytest.raises(ValueError, match="targets"):
        frame_average_precision(torch.zeros(2, K), torch.zeros(3, dtype=torch.long), K)
    with pytest.raises(ValueError, match="class indices"):
        frame_average_precision(torch.zeros(1, K), torch.tensor([4]), K)


def test_metric_accumulates_batches_like_the_pooled_function() -> None:
    p, y = random_case(5, 150, 5, 2)
    metric = FrameMeanAveragePrecision(num_classes=K)
    for lo in range(0, 150, 40):
        metric.update(torch.from_numpy(p[lo : lo + 40]), torch.from_numpy(y[lo : lo + 40]))
    got = metric.compute()
    ap, mean = frame_average_precision(p, y, K)
    np.testing.assert_allclose(got["ap"].numpy(), ap.numpy(), equal_nan=True)
    assert float(got["map"]) == pytest.approx(float(mean))
    np.testing.assert_allclose(got["ap"].numpy(), sklearn_ap(p.astype(np.float64), y),
                               equal_nan=True, atol=1e-12)  # fmt: skip
    # pickling and cloning keep the frames; reset forgets them
    for other in (pickle.loads(pickle.dumps(metric)), copy.deepcopy(metric), metric.clone()):
        assert float(other.compute()["map"]) == pytest.approx(float(mean))
    metric.reset()
    with pytest.warns(UserWarning, match="before the ``update``"):  # torchmetrics' own warning
        assert math.isnan(float(metric.compute()["map"]))
    # forward scores its own batch
    batch = metric(torch.from_numpy(p[:40]), torch.from_numpy(y[:40]))
    assert float(batch["map"]) == pytest.approx(float(frame_average_precision(p[:40], y[:40])[1]))
