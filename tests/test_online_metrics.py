"""Online detection metrics (IA, wIA, IP, cIP) against a loop reference of the paper's equations."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
import torch

from walkintent.metrics import OnlineIntentMetrics
from walkintent.metrics import functional as F

CURVES = ("ia", "wia", "ip", "cip")


def _div(num: float, den: float) -> float:
    return num / den if den != 0 else math.nan


def _class_counts(preds: np.ndarray, target: np.ndarray, t: int, c: int) -> list[int]:
    """TP, TN, FP, FN of class c (one-vs-rest) over decisions 0..t."""
    tp = tn = fp = fn = 0
    for j in range(t + 1):
        p, y = preds[j] == c, target[j] == c
        tp += p and y
        tn += (not p) and (not y)
        fp += p and not y
        fn += y and not p
    return [tp, tn, fp, fn]


def _paper(tp: float, tn: float, fp: float, w: float, population: float) -> dict[str, float]:
    """The four equations as printed; ``population`` is K n (micro) or K (one class)."""
    if math.isnan(w) or w == 0:
        wia = cip = math.nan
    else:
        wia = (w * tp + tn / w) / population
        cip = _div(w * tp, w * tp + fp)
    return {"ia": (tp + tn) / population, "wia": wia, "ip": _div(tp, tp + fp), "cip": cip}


def _mean_defined(values: list[float]) -> float:
    kept = [v for v in values if not math.isnan(v)]
    return sum(kept) / len(kept) if kept else math.nan


def _per_class_w(p_c: int, k: int) -> float:
    """gramuah/ia's weight: negatives / positives seen, 1 while either count is zero."""
    return 1.0 if p_c == 0 or p_c == k else (k - p_c) / p_c


def reference_curves(
    preds, target, n: int = 4, average: str = "micro", w_reading: str = "micro"
) -> dict[str, np.ndarray]:
    """Straight from the paper: explicit loops over instants, decisions and classes."""
    preds, target = np.asarray(preds), np.asarray(target)
    out = {k: np.full(len(preds), np.nan) for k in CURVES}
    for t in range(len(preds)):
        k = t + 1
        counts = [_class_counts(preds, target, t, c) for c in range(n)]
        if average == "micro" and w_reading == "per_class":
            # w_c inside the sums over classes, the paper's 1 / (K n) normaliser
            ws = [_per_class_w(tp + fn, k) for tp, _, _, fn in counts]
            w_tp = sum(w * c[0] for w, c in zip(ws, counts, strict=True))
            tn_w = sum(c[1] / w for w, c in zip(ws, counts, strict=True))
            tp, tn, fp = (sum(c[i] for c in counts) for i in range(3))
            values = {
                "ia": (tp + tn) / (k * n),
                "wia": (w_tp + tn_w) / (k * n),
                "ip": _div(tp, tp + fp),
                "cip": _div(w_tp, w_tp + fp),
            }
        elif average == "micro":
            tp, tn, fp, fn = (sum(col) for col in zip(*counts, strict=True))
            positives = sum(c[0] + c[3] for c in counts)  # ground truth, over classes
            w = (k * n - positives) / positives
            values = _paper(tp, tn, fp, w, k * n)
        else:
            per_class = []
            for tp, tn, fp, fn in counts:
                p_c = tp + fn
                if p_c == 0:
                    continue  # class not seen in the ground truth yet
                per_class.append(_paper(tp, tn, fp, (k - p_c) / p_c, k))
            values = {m: _mean_defined([v[m] for v in per_class]) for m in CURVES}
        for m in CURVES:
            out[m][t] = values[m]
    return out


def assert_curves(curves: dict[str, torch.Tensor], expected: dict) -> None:
    assert set(curves) == set(CURVES)
    for m in CURVES:
        assert curves[m].dtype == torch.float64
        np.testing.assert_allclose(curves[m].numpy(), expected[m], rtol=1e-12, atol=1e-12)


def circuit(lengths=(5, 6, 4, 6, 5), turn: int = 2) -> np.ndarray:
    classes = (0, 1, turn, 1, 0)
    return np.concatenate([np.full(n, c) for c, n in zip(classes, lengths, strict=True)])


MODES = [("micro", "per_class"), ("micro", "micro"), ("macro", "per_class")]


@pytest.mark.parametrize(("average", "w_reading"), MODES)
@pytest.mark.parametrize("seed", range(5))
def test_matches_loop_reference_on_random_streams(seed: int, average: str, w_reading: str) -> None:
    rng = np.random.default_rng(seed)
    target = circuit(tuple(rng.integers(3, 12, size=5)), turn=int(rng.integers(2, 4)))
    flips = rng.random(target.size) < 0.3
    preds = np.where(flips, rng.integers(0, 4, size=target.size), target)
    expected = reference_curves(preds, target, 4, average, w_reading)
    kw = {"average": average, "w_reading": w_reading}
    assert_curves(
        F.online_curves(torch.from_numpy(preds), torch.from_numpy(target), **kw), expected
    )
    assert_curves(F.online_curves(preds, target, **kw), expected)  # NumPy in


@pytest.mark.parametrize(("average", "w_reading"), MODES)
def test_matches_reference_uniform_noise_three_classes(average: str, w_reading: str) -> None:
    rng = np.random.default_rng(42)
    preds, target = rng.integers(0, 3, size=30), rng.integers(0, 3, size=30)
    expected = reference_curves(preds, target, 3, average, w_reading)
    curves = F.online_curves(preds, target, num_classes=3, average=average, w_reading=w_reading)
    assert_curves(curves, expected)


def test_default_is_the_per_class_reading() -> None:
    preds, target = _stream(3)
    default = F.online_curves(preds, target)
    per_class = F.online_curves(preds, target, w_reading="per_class")
    for m in CURVES:
        torch.testing.assert_close(default[m], per_class[m], rtol=0, atol=0)


@pytest.mark.parametrize("seed", range(3))
def test_micro_reading_is_a_function_of_the_running_accuracy(seed: int) -> None:
    # Pooled over the classes w = n - 1 = 3 at every instant, so with the running accuracy a:
    # IA = (1+a)/2, wIA = (1+5a)/6, IP = a, cIP = 3a/(1+2a). The per-class reading differs.
    preds, target = _stream(seed)
    a = (preds == target).double().cumsum(0) / torch.arange(1, preds.numel() + 1)
    micro = F.online_curves(preds, target, w_reading="micro")
    expected = {"ia": (1 + a) / 2, "wia": (1 + 5 * a) / 6, "ip": a, "cip": 3 * a / (1 + 2 * a)}
    for m in CURVES:
        torch.testing.assert_close(micro[m], expected[m])
    per_class = F.online_curves(preds, target)
    torch.testing.assert_close(per_class["ia"], micro["ia"])  # IA and IP have no w
    torch.testing.assert_close(per_class["ip"], micro["ip"])
    assert not torch.allclose(per_class["wia"], micro["wia"])
    assert not torch.allclose(per_class["cip"], micro["cip"])


def test_all_correct_scores_one() -> None:
    target = circuit()
    for reading in ("micro", "per_class"):
        micro = F.online_curves(target, target, w_reading=reading)
        for m in CURVES:
            torch.testing.assert_close(micro[m], torch.ones(target.size, dtype=torch.float64))
    macro = F.online_curves(target, target, average="macro")
    torch.testing.assert_close(macro["ia"], torch.ones(target.size, dtype=torch.float64))
    torch.testing.assert_close(macro["ip"], torch.ones(target.size, dtype=torch.float64))
    # wIA/cIP of a class that is all the ground truth seen (w_c = 0) are undefined: NaN until
    # the first walk label (instant 5), then 1.
    for m in ("wia", "cip"):
        assert torch.isnan(macro[m][:5]).all()
        torch.testing.assert_close(macro[m][5:], torch.ones(target.size - 5, dtype=torch.float64))
    for curves in (micro, macro):
        for m, v in F.online_means(curves).items():
            assert v.item() == pytest.approx(1.0), m


def test_hand_computed_four_decisions() -> None:
    # target [0, 1, 1, 2], preds [0, 0, 1, 3], n = 4.
    # Micro (counts summed over classes; w = 3K / K = 3):
    #   t0: TP1 TN3 FP0        K=1: IA 4/4=1  wIA (3+3/3)/4=1       IP 1    cIP 1
    #   t1: TP1 TN5 FP1 (FN1)  K=2: IA 6/8    wIA (3+5/3)/8=7/12    IP 1/2  cIP 3/4
    #   t2: TP2 TN8 FP1        K=3: IA 10/12  wIA (6+8/3)/12=13/18  IP 2/3  cIP 6/7
    #   t3: TP2 TN10 FP2       K=4: IA 12/16  wIA (6+10/3)/16=7/12  IP 2/4  cIP 6/8
    preds, target = torch.tensor([0, 0, 1, 3]), torch.tensor([0, 1, 1, 2])
    micro = F.online_curves(preds, target, w_reading="micro")
    expected_micro = {
        "ia": [1, 3 / 4, 5 / 6, 3 / 4],
        "wia": [1, 7 / 12, 13 / 18, 7 / 12],
        "ip": [1, 1 / 2, 2 / 3, 1 / 2],
        "cip": [1, 3 / 4, 6 / 7, 3 / 4],
    }
    # Macro (per class over K, w_c = (K - P_c) / P_c, mean over classes with P_c > 0):
    #   t0: class 0 only, P0 = K = 1 -> w0 = 0: wIA, cIP undefined (NaN); IA 1, IP 1.
    #   t1: c0 TP1 FP1 w0=1; c1 FN1 TN1 w1=1: IA (1/2+1/2)/2, wIA (1/2+(1/1)/2)/2 = 1/2,
    #       IP c0 1/2 (c1 not predicted: excluded), cIP c0 1/(1+1).
    #   t2: c0 TP1 FP1 TN1 w0=2; c1 TP1 FN1 TN1 w1=1/2: IA 2/3, wIA ((2+1/2)/3 + (1/2+2)/3)/2
    #       = 5/6, IP (1/2+1)/2 = 3/4, cIP (2/3 + 1)/2 = 5/6.
    #   t3: c0 TP1 FP1 TN2 w0=3; c1 TP1 FN1 TN2 w1=1; c2 FN1 TN3 w2=3 (c3 unseen): IA 3/4,
    #       wIA ((3+2/3)/4 + (1+2)/4 + (3/3)/4)/3 = 23/36, IP (1/2+1)/2, cIP (3/4+1)/2 = 7/8.
    macro = F.online_curves(preds, target, average="macro")
    expected_macro = {
        "ia": [1, 1 / 2, 2 / 3, 3 / 4],
        "wia": [math.nan, 1 / 2, 5 / 6, 23 / 36],
        "ip": [1, 1 / 2, 3 / 4, 3 / 4],
        "cip": [math.nan, 1 / 2, 5 / 6, 7 / 8],
    }
    # Per class (the default: w_c = negatives_c / positives_c seen, 1 while either is 0, inside
    # the sums over classes; IA and IP as micro):
    #   t0: every w_c = 1 (class 0: no negative yet; others: no positive): wIA = IA = 1, cIP 1.
    #   t1: c0 TP1 FP1 P1 N1 w0=1; c1 FN1 TN1 w1=1; c2, c3 TN2 w=1: wIA = IA = 6/8,
    #       cIP = 1/(1+1) = 1/2.
    #   t2: c0 TP1 FP1 TN1 w0=2/1; c1 TP1 FN1 TN1 w1=1/2; c2, c3 TN3 w=1:
    #       wIA ((2+1/2) + (1/2+2) + 3 + 3)/12 = 11/12, cIP (2+1/2)/(2+1/2+1) = 5/7.
    #   t3: c0 TP1 FP1 TN2 w0=3; c1 TP1 FN1 TN2 w1=1; c2 FN1 TN3 w2=3; c3 FP1 TN3 w3=1:
    #       wIA ((3+2/3) + (1+2) + (0+1) + (0+3))/16 = 2/3, cIP (3+1)/(3+1+2) = 2/3.
    per_class = F.online_curves(preds, target)
    expected_per_class = {
        "ia": expected_micro["ia"],
        "wia": [1, 3 / 4, 11 / 12, 2 / 3],
        "ip": expected_micro["ip"],
        "cip": [1, 1 / 2, 5 / 7, 2 / 3],
    }
    assert_curves(micro, expected_micro)
    assert_curves(macro, expected_macro)
    assert_curves(per_class, expected_per_class)
    assert_curves(micro, reference_curves(preds.numpy(), target.numpy()))
    assert_curves(per_class, reference_curves(preds.numpy(), target.numpy(), w_reading="per_class"))


def test_per_class_w_follows_the_seen_portion() -> None:
    # 3 stops then 1 walk, all predicted stop: the walk at t3 is missed.
    # t3: c0 TP3 FP1 TN0 (P 3, N 1) w0 = 1/3; c1 FN1 TN3 (P 1, N 3) w1 = 3; c2, c3 TN4 w = 1.
    #     wIA = (w0 TP0 + TN0/w0 + w1 TP1 + TN1/w1 + 4 + 4)/16 = (1 + 0 + 0 + 1 + 8)/16
    #     cIP = w0 TP0 / (w0 TP0 + FP) = 1/(1 + 1) = 1/2 (micro, w = 3: 9/(9 + 1) = 9/10).
    preds, target = torch.tensor([0, 0, 0, 0]), torch.tensor([0, 0, 0, 1])
    per_class = F.online_curves(preds, target)
    assert per_class["wia"][-1].item() == pytest.approx(10 / 16)
    assert per_class["cip"][-1].item() == pytest.approx(1 / 2)
    micro = F.online_curves(preds, target, w_reading="micro")
    assert micro["cip"][-1].item() == pytest.approx(9 / 10)
    assert micro["wia"][-1].item() == pytest.approx((1 + 5 * 3 / 4) / 6)


def test_counts_shapes_and_values() -> None:
    counts = F.online_counts(torch.tensor([0, 0, 1, 3]), torch.tensor([0, 1, 1, 2]))
    assert all(c.shape == (4, 4) and c.dtype == torch.int64 for c in counts)
    assert counts.tp[-1].tolist() == [1, 1, 0, 0]
    assert counts.fp[-1].tolist() == [1, 0, 0, 1]
    assert counts.fn[-1].tolist() == [0, 1, 1, 0]
    total = counts.tp + counts.tn + counts.fp + counts.fn
    assert total[:, 0].tolist() == [1, 2, 3, 4]  # K at every instant


def test_macro_ip_is_nan_before_any_positive_prediction() -> None:
    preds, target = torch.tensor([1, 1, 1]), torch.tensor([0, 0, 1])
    macro = F.online_curves(preds, target, average="macro")
    assert torch.isnan(macro["ip"][:2]).all() and torch.isnan(macro["cip"][:2]).all()
    assert macro["ip"][2].item() == pytest.approx(1 / 3)  # class 1: TP 1, FP 2
    assert F.online_means(macro)["ip"].item() == pytest.approx(1 / 3)  # NaN instants left out
    micro = F.online_curves(preds, target)
    assert micro["ip"][:2].tolist() == [0.0, 0.0]  # micro: the wrong predictions are FP


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="average"):
        F.online_curves([0], [0], average="weighted")
    with pytest.raises(ValueError, match="outside"):
        F.online_curves([4], [0])
    with pytest.raises(ValueError):
        OnlineIntentMetrics(average="weighted")
    with pytest.raises(ValueError, match="w_reading"):
        F.online_curves([0], [0], w_reading="global")
    with pytest.raises(ValueError, match="w_reading"):
        F.online_curves([0], [0], average="macro", w_reading="micro")
    with pytest.raises(ValueError, match="w_reading"):
        OnlineIntentMetrics(w_reading="global")


def _stream(seed: int = 0, length: int = 40) -> tuple[torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(seed)
    target = torch.from_numpy(circuit(tuple(rng.integers(5, 12, size=5))))[:length]
    noise = torch.from_numpy(rng.integers(0, 4, size=target.numel()))
    preds = torch.where(torch.from_numpy(rng.random(target.numel()) < 0.25), noise, target)
    return preds, target


@pytest.mark.parametrize(("average", "w_reading"), MODES)
def test_metric_batches_equal_one_update(average: str, w_reading: str) -> None:
    preds, target = _stream()
    whole = OnlineIntentMetrics(average=average, w_reading=w_reading)
    whole.update(preds, target)
    pieces = OnlineIntentMetrics(average=average, w_reading=w_reading)
    for cut in torch.tensor_split(torch.arange(preds.numel()), [3, 10, 11, 25]):
        pieces.update(preds[cut], target[cut])
    expected = whole.compute()
    for k, v in pieces.compute().items():
        torch.testing.assert_close(v, expected[k], equal_nan=True)
    for k, v in pieces.curves().items():
        torch.testing.assert_close(v, whole.curves()[k], equal_nan=True)
    functional = F.online_curves(preds, target, average=average, w_reading=w_reading)
    for k, v in functional.items():
        torch.testing.assert_close(whole.curves()[k], v, equal_nan=True)


def test_metric_compute_keys_and_values() -> None:
    preds, target = _stream(1)
    m = OnlineIntentMetrics()
    m.update(preds, target)
    result = m.compute()
    assert set(result) == {*CURVES, *(f"{k}_mean" for k in CURVES)}
    curves = F.online_curves(preds, target)
    for k in CURVES:
        assert result[k].item() == pytest.approx(curves[k][-1].item())
        assert result[f"{k}_mean"].item() == pytest.approx(curves[k].mean().item())
    m.reset()  # a new trial
    assert m.curves()["ia"].numel() == 0


def test_metric_pickle_and_clone() -> None:
    preds, target = _stream(2)
    m = OnlineIntentMetrics(average="macro")
    m.update(preds, target)
    for copy in (m.clone(), pickle.loads(pickle.dumps(m))):
        for k, v in m.compute().items():
            torch.testing.assert_close(copy.compute()[k], v, equal_nan=True)
        copy.update(preds, target)
        assert copy.curves()["ia"].numel() == 2 * preds.numel()
    assert m.curves()["ia"].numel() == preds.numel()  # the original is untouched


def test_metric_attributes() -> None:
    assert OnlineIntentMetrics.is_differentiable is False
    assert OnlineIntentMetrics.higher_is_better is True
    assert OnlineIntentMetrics.full_state_update is False
