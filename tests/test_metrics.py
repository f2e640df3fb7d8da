"""Intention and segmentation metrics against scikit-learn / NumPy references."""

from __future__ import annotations

import pickle
import socket

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from sklearn import metrics as skm
from torch import Tensor

from walkintent.metrics import (
    BinaryDice,
    BinaryIoU,
    IntentAccuracy,
    IntentConfusionMatrix,
    IntentMetrics,
    KerasF1,
    KerasPrecision,
    KerasRecall,
    MacroF1,
    MacroPrecision,
    MacroRecall,
    PaperF1,
    SegmentationMetrics,
)
from walkintent.metrics import functional as F

NUM_CLASSES = 4
N_BATCHES, BATCH = 6, 16


def _is_probabilities(preds: Tensor) -> bool:
    return bool((preds >= 0).all() and torch.allclose(preds.sum(1), torch.ones(len(preds))))


def keras_reference(preds: Tensor, target: Tensor) -> dict[str, float]:
    """Keras' default Precision()/Recall(): sklearn's micro scores of the one-hot targets and
    the probabilities thresholded at 0.5 (strictly above), as multilabel indicator matrices."""
    y_true = np.eye(NUM_CLASSES, dtype=int)[target.numpy()]
    if preds.ndim == 1:
        y_hat = np.eye(NUM_CLASSES, dtype=int)[preds.numpy()]
    else:
        probs = preds if _is_probabilities(preds) else preds.softmax(1)
        y_hat = (probs.numpy() > 0.5).astype(int)
    kw = {"average": "micro", "zero_division": 0}
    p = skm.precision_score(y_true, y_hat, **kw)
    r = skm.recall_score(y_true, y_hat, **kw)
    return {
        "precision_keras": p,
        "recall_keras": r,
        "f1_keras": 0.0 if p + r == 0 else 2 * p * r / (p + r),
    }


def sk_reference(preds: Tensor, target: Tensor) -> dict[str, np.ndarray | float]:
    """sklearn's numbers; preds are scores [N, C] (logits or probabilities) or indices [N]."""
    y_pred = (preds.argmax(1) if preds.ndim == 2 else preds).numpy()
    y_true = target.numpy()
    kw = {"average": "macro", "zero_division": 0}
    p = skm.precision_score(y_true, y_pred, **kw)
    r = skm.recall_score(y_true, y_pred, **kw)
    acc = skm.accuracy_score(y_true, y_pred)
    return {
        **keras_reference(preds, target),
        "acc": acc,
        "precision": p,
        "recall": r,
        "f1": 0.0 if p + r == 0 else 2 * p * r / (p + r),
        "macro_f1": skm.f1_score(y_true, y_pred, **kw),
        "wrong_pct": 100 * (1 - acc),
        "confusion": skm.confusion_matrix(y_true, y_pred, labels=range(NUM_CLASSES)),
    }


CLASS_METRICS = {
    "acc": IntentAccuracy,
    "precision": MacroPrecision,
    "recall": MacroRecall,
    "f1": PaperF1,
    "macro_f1": MacroF1,
    "precision_keras": KerasPrecision,
    "recall_keras": KerasRecall,
    "f1_keras": KerasF1,
    "confusion": IntentConfusionMatrix,
}
FUNCTIONAL = {
    "acc": F.accuracy,
    "precision": F.macro_precision,
    "recall": F.macro_recall,
    "f1": F.paper_f1,
    "macro_f1": F.macro_f1,
    "precision_keras": F.keras_precision,
    "recall_keras": F.keras_recall,
    "f1_keras": F.keras_f1,
    "confusion": F.confusion_matrix,
}


def assert_matches(value: Tensor | dict, reference: dict, key: str | None = None) -> None:
    if isinstance(value, dict):
        assert set(value) == set(reference)
        for k in value:
            assert_matches(value[k], reference, k)
        return
    assert key is not None
    expected = reference[key]
    if key == "confusion":
        np.testing.assert_array_equal(value.numpy(), expected)
    else:
        assert value.item() == pytest.approx(float(expected), abs=1e-5), key


def make_batches(seed: int, scores: bool, skew: bool = False) -> list[tuple[Tensor, Tensor]]:
    g = torch.Generator().manual_seed(seed)
    batches = []
    for _ in range(N_BATCHES):
        target = torch.randint(0, NUM_CLASSES, (BATCH,), generator=g)
        if scores:
            preds = torch.randn(BATCH, NUM_CLASSES, generator=g)
            if skew:  # class 3 is never predicted: zero_division matters
                preds[:, 3] = -1e3
            preds = preds.softmax(1) if seed % 2 else preds  # probabilities or logits
        else:
            preds = torch.randint(0, NUM_CLASSES - (1 if skew else 0), (BATCH,), generator=g)
        batches.append((preds, target))
    return batches


@pytest.mark.parametrize("skew", [False, True])
@pytest.mark.parametrize("scores", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_intent_metrics_against_sklearn(seed: int, scores: bool, skew: bool) -> None:
    batches = make_batches(seed, scores, skew)
    metric = IntentMetrics()
    singles = {k: cls() for k, cls in CLASS_METRICS.items()}
    for preds, target in batches:
        reference = sk_reference(preds, target)
        assert_matches(metric(preds, target), reference)  # forward: this batch only
        for key, m in singles.items():
            assert_matches(m(preds, target), reference, key)
            assert_matches(FUNCTIONAL[key](preds, target), reference, key)
    all_preds = torch.cat([p for p, _ in batches])
    all_target = torch.cat([t for _, t in batches])
    reference = sk_reference(all_preds, all_target)
    assert_matches(metric.compute(), reference)  # accumulated over every batch
    for key, m in singles.items():
        assert_matches(m.compute(), reference, key)


def test_paper_f1_is_not_macro_f1() -> None:
    target = torch.tensor([0, 0, 0, 0, 1, 1, 2, 3])
    preds = torch.tensor([0, 0, 0, 1, 1, 0, 2, 2])
    out = IntentMetrics()(preds, target)
    p = skm.precision_score(target, preds, average="macro", zero_division=0)
    r = skm.recall_score(target, preds, average="macro", zero_division=0)
    assert out["f1"].item() == pytest.approx(2 * p * r / (p + r))
    assert out["f1"].item() != pytest.approx(out["macro_f1"].item())


def test_absent_class_left_out_of_macro_average_like_sklearn() -> None:
    target = torch.tensor([0, 1, 1, 2])  # class 3 neither present nor predicted
    preds = torch.tensor([0, 1, 2, 2])
    assert_matches(IntentMetrics()(preds, target), sk_reference(preds, target))


def test_forward_equals_update_compute() -> None:
    batches = make_batches(5, scores=True)
    a, b = IntentMetrics(), IntentMetrics()
    for preds, target in batches:
        fwd = a(preds, target)
        fresh = IntentMetrics()
        fresh.update(preds, target)
        single = fresh.compute()
        for k in fwd:
            torch.testing.assert_close(fwd[k], single[k])
        b.update(preds, target)
    for k, v in a.compute().items():
        torch.testing.assert_close(v, b.compute()[k])


def test_keras_precision_recall_hand_case_with_an_unsure_row() -> None:
    probs = torch.tensor(
        [
            [0.90, 0.05, 0.03, 0.02],  # target 0: TP
            [0.40, 0.30, 0.20, 0.10],  # target 0: nothing above 0.5 -> FN only (argmax is right)
            [0.10, 0.70, 0.10, 0.10],  # target 2: FP (class 1) and FN (class 2)
            [0.20, 0.20, 0.55, 0.05],  # target 2: TP
            [0.50, 0.50, 0.00, 0.00],  # target 0: 0.5 is not above the threshold -> FN only
        ]
    )
    target = torch.tensor([0, 0, 2, 2, 0])
    # TP 2, FP 1, FN 3: P = 2/3, R = 2/5, F1 = 2PR/(P+R) = (8/15)/(16/15) = 1/2; ACC = 4/5.
    out = IntentMetrics()(probs, target)
    assert out["precision_keras"].item() == pytest.approx(2 / 3)
    assert out["recall_keras"].item() == pytest.approx(2 / 5)
    assert out["f1_keras"].item() == pytest.approx(1 / 2)
    assert out["acc"].item() == pytest.approx(4 / 5)
    assert out["precision_keras"].item() != pytest.approx(out["recall_keras"].item())
    assert_matches(out, sk_reference(probs, target))
    # the same probabilities as logits (their log) and scores="logits": the same figures
    logits = torch.log(probs.clamp_min(1e-12))
    from_logits = IntentMetrics(scores="logits")(logits, target)
    for k in ("precision_keras", "recall_keras", "f1_keras"):
        assert from_logits[k].item() == pytest.approx(out[k].item())
        assert F.keras_precision(logits, target, scores="logits").item() == pytest.approx(2 / 3)


def test_keras_scores_modes_and_indices() -> None:
    target = torch.tensor([0, 1, 2, 3, 1])
    preds = torch.tensor([0, 1, 1, 3, 2])  # class indices: one class per row, P = R = ACC
    out = IntentMetrics()(preds, target)
    for k in ("precision_keras", "recall_keras", "f1_keras"):
        assert out[k].item() == pytest.approx(out["acc"].item()) == pytest.approx(3 / 5)
    # probabilities given as such are not softmaxed again (a softmax would put none above 0.5)
    probs = torch.eye(4)[preds] * 0.6 + 0.1
    assert F.keras_recall(probs, target, scores="probabilities").item() == pytest.approx(3 / 5)
    assert F.keras_recall(probs, target).item() == pytest.approx(3 / 5)  # auto sees them
    assert F.keras_recall(probs, target, scores="logits").item() == 0.0
    with pytest.raises(ValueError, match="scores"):
        IntentMetrics(scores="odds")
    with pytest.raises(ValueError, match="threshold"):
        KerasPrecision(threshold=1.5)


def test_reset_and_wrong_pct() -> None:
    m = IntentMetrics()
    m.update(torch.tensor([0, 1, 2, 2]), torch.tensor([0, 1, 2, 3]))
    assert m.compute()["wrong_pct"].item() == pytest.approx(25.0)
    m.reset()
    m.update(torch.tensor([0, 1, 2, 2]), torch.tensor([0, 1, 2, 3]))
    assert set(IntentMetrics.scalars(m.compute())) == {
        "acc",
        "precision",
        "recall",
        "f1",
        "macro_f1",
        "wrong_pct",
        "precision_keras",
        "recall_keras",
        "f1_keras",
    }
    m.reset()
    assert int(m.confmat.sum()) == 0 and int(m.keras_stats.sum()) == 0


def test_clone_and_pickle() -> None:
    m = IntentMetrics()
    preds, target = make_batches(3, scores=True)[0]
    m.update(preds, target)
    for copy in (m.clone(), pickle.loads(pickle.dumps(m))):
        for k, v in m.compute().items():
            torch.testing.assert_close(copy.compute()[k], v)
        copy.update(preds, target)
        assert int(copy.confmat.sum()) == 2 * BATCH
    assert int(m.confmat.sum()) == BATCH  # the original is untouched
    seg = SegmentationMetrics()
    seg.update(torch.rand(2, 1, 8, 8), torch.rand(2, 8, 8) > 0.5)
    for copy in (seg.clone(), pickle.loads(pickle.dumps(seg))):
        for k, v in seg.compute().items():
            torch.testing.assert_close(copy.compute()[k], v)


def test_metric_attributes() -> None:
    for cls in [*CLASS_METRICS.values(), IntentMetrics, BinaryIoU, BinaryDice, SegmentationMetrics]:
        assert cls.is_differentiable is False
        assert cls.full_state_update is False
    assert PaperF1.higher_is_better is True and BinaryIoU.higher_is_better is True
    assert IntentMetrics().confmat.dtype == torch.long


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="columns"):
        IntentMetrics().update(torch.randn(3, 5), torch.tensor([0, 1, 2]))
    with pytest.raises(ValueError, match="outside"):
        IntentMetrics().update(torch.tensor([0, 4]), torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="target"):
        IntentMetrics().update(torch.tensor([0, 1]), torch.tensor([0, 1, 2]))


# --- segmentation -----------------------------------------------------------------------------


def np_reference(preds: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """Written from the formulas: per image IoU, Dice (empty vs empty = 1), micro, mean, std."""
    p = preds.reshape(len(preds), -1).astype(bool)
    t = target.reshape(len(target), -1).astype(bool)
    tp = (p & t).sum(1).astype(float)
    fp = (p & ~t).sum(1).astype(float)
    fn = (~p & t).sum(1).astype(float)
    out: dict[str, float] = {}
    for name, num, den in (("iou", tp, tp + fp + fn), ("dice", 2 * tp, (tp + fp) + (tp + fn))):
        per_image = np.where(den > 0, num / np.maximum(den, 1), 1.0)
        out[name] = per_image.mean()
        out[f"{name}_std"] = per_image.std()
        out[f"{name}_micro"] = num.sum() / den.sum() if den.sum() > 0 else 1.0
    out["accuracy"] = (p == t).mean()  # pixel accuracy, pooled over every pixel
    return out


def seg_batches(seed: int) -> list[tuple[Tensor, Tensor]]:
    g = torch.Generator().manual_seed(seed)
    out = []
    for i in range(4):
        logits = torch.randn(3, 1, 16, 16, generator=g)
        target = torch.rand(3, 1, 16, 16, generator=g) > 0.6
        if i == 1:  # an empty target with an empty prediction, and one with false positives
            target[0], logits[0] = False, -5.0
            target[1] = False
        out.append((logits, target))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_segmentation_against_numpy(seed: int) -> None:
    from walkintent.metrics.functional.segmentation import pixel_accuracy

    batches = seg_batches(seed)
    metric, iou, dice = SegmentationMetrics(), BinaryIoU(), BinaryDice()
    iou_micro, dice_micro = BinaryIoU(average="micro"), BinaryDice(average="micro")
    for logits, target in batches:
        ref = np_reference((logits >= 0).numpy(), target.numpy())  # sigmoid(x) >= .5 <=> x >= 0
        out = metric(logits, target)
        for k, v in ref.items():
            assert out[k].item() == pytest.approx(v, abs=1e-5), k
        assert iou(logits, target).item() == pytest.approx(ref["iou"], abs=1e-5)
        assert dice(logits, target).item() == pytest.approx(ref["dice"], abs=1e-5)
        assert iou_micro(logits, target).item() == pytest.approx(ref["iou_micro"], abs=1e-5)
        assert dice_micro(logits, target).item() == pytest.approx(ref["dice_micro"], abs=1e-5)
        assert F.iou_score(logits, target).item() == pytest.approx(ref["iou"], abs=1e-5)
        assert pixel_accuracy(logits, target).item() == pytest.approx(ref["accuracy"], abs=1e-6)
        assert F.dice_score(logits, target, average="micro").item() == pytest.approx(
            ref["dice_micro"], abs=1e-5
        )
    all_logits = torch.cat([b[0] for b in batches])
    all_target = torch.cat([b[1] for b in batches])
    ref = np_reference((all_logits >= 0).numpy(), all_target.numpy())
    for k, v in metric.compute().items():
        assert v.item() == pytest.approx(ref[k], abs=1e-5), k
    assert iou.compute().item() == pytest.approx(ref["iou"], abs=1e-5)
    assert dice_micro.compute().item() == pytest.approx(ref["dice_micro"], abs=1e-5)


def test_segmentation_hand_cases() -> None:
    mask = torch.zeros(2, 8, 8, dtype=torch.bool)
    mask[:, 2:5, 2:5] = True
    perfect = SegmentationMetrics()(mask, mask)
    assert perfect["iou"].item() == 1.0 and perfect["dice"].item() == 1.0
    assert perfect["iou_std"].item() == 0.0
    disjoint = torch.zeros_like(mask)
    disjoint[:, 6:, 6:] = True
    out = SegmentationMetrics()(disjoint, mask)
    assert out["iou"].item() == 0.0 and out["dice_micro"].item() == 0.0
    empty = torch.zeros_like(mask)
    assert SegmentationMetrics()(empty, empty)["dice"].item() == 1.0  # empty vs empty
    # half overlap, by hand: tp = 9, fp = 9, fn = 0 -> IoU 1/2, Dice 2/3
    pred = mask.clone()
    pred[:, 5:8, 2:5] = True
    out = SegmentationMetrics()(pred, mask)
    assert out["iou"].item() == pytest.approx(0.5)
    assert out["dice"].item() == pytest.approx(2 / 3)
    assert out["accuracy"].item() == pytest.approx(55 / 64)  # 9 wrong pixels of 64 per image


def test_segmentation_input_formats() -> None:
    target = torch.tensor([[[1, 0], [1, 1]]])
    probs = torch.tensor([[[0.9, 0.4], [0.6, 0.2]]])  # in [0, 1]: probabilities
    assert BinaryIoU()(probs, target).item() == pytest.approx(2 / 3)
    assert BinaryIoU(threshold=0.1)(probs, target).item() == pytest.approx(3 / 4)
    logits = torch.logit(probs)  # outside [0, 1]: logits, sigmoid first
    assert BinaryIoU()(logits, target).item() == pytest.approx(2 / 3)
    # from_logits=True forces the sigmoid even when values happen to lie in [0, 1]
    assert BinaryIoU(from_logits=True)(torch.full((1, 2, 2), 0.1), target).item() == 0.75
    with pytest.raises(ValueError, match="1 channel"):
        BinaryIoU().update(torch.rand(1, 2, 4, 4), torch.rand(1, 2, 4, 4) > 0.5)


# --- DDP --------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ddp_worker(rank: int, world_size: int, port: int) -> None:
    dist.init_process_group(
        "gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world_size
    )
    try:
        batches = make_batches(7, scores=True)
        seg = seg_batches(3)
        intent, segm = IntentMetrics(), SegmentationMetrics()
        for preds, target in batches[rank::world_size]:
            intent.update(preds, target)
        for logits, target in seg[rank::world_size]:
            segm.update(logits, target)
        result, seg_result = intent.compute(), segm.compute()  # syncs over both ranks
        reference = sk_reference(
            torch.cat([p for p, _ in batches]), torch.cat([t for _, t in batches])
        )
        assert_matches(result, reference)
        assert int(intent.confmat.sum()) == N_BATCHES * BATCH // world_size  # local half only
        seg_ref = np_reference(
            (torch.cat([b[0] for b in seg]) >= 0).numpy(), torch.cat([b[1] for b in seg]).numpy()
        )
        for k, v in seg_result.items():
            assert v.item() == pytest.approx(seg_ref[k], abs=1e-5), k
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_ddp_sync_gloo() -> None:
    world_size = 2
    mp.spawn(_ddp_worker, args=(world_size, _free_port()), nprocs=world_size, join=True)
