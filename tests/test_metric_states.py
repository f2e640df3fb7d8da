"""Metric states that a spawn launch left in shared memory become private (see
``walkintent.metrics.states``); the cross-process case itself is tests/test_ddp.py."""

from __future__ import annotations

import torch

from walkintent.metrics import FrameMeanAveragePrecision, IntentMetrics, unshare_metric_states
from walkintent.models import get_model
from walkintent.tasks import IntentClassifier


def _shared_update(metric: IntentMetrics) -> None:
    metric.update(torch.tensor([0, 1, 1]), torch.tensor([0, 1, 2]))
    metric.confmat.share_memory_()  # as torch.multiprocessing leaves a pickled CPU tensor


def test_shared_tensor_states_get_private_copies_of_equal_value() -> None:
    metric = IntentMetrics(3)
    _shared_update(metric)
    shared = metric.confmat
    assert unshare_metric_states(metric) >= 1
    assert not metric.confmat.is_shared()
    assert torch.equal(metric.confmat, shared)
    metric.update(torch.tensor([2]), torch.tensor([2]))
    # The other rank's view (the shared tensor) no longer receives this rank's counts.
    assert int(shared.sum()) == 3 and int(metric.confmat.sum()) == 4


def test_list_states_get_private_items() -> None:
    metric = FrameMeanAveragePrecision(num_classes=2)
    metric.update(torch.tensor([[0.9, 0.1], [0.2, 0.8]]), torch.tensor([0, 1]))
    for item in metric.preds + metric.target:
        item.share_memory_()
    assert unshare_metric_states(metric) == len(metric.preds) + len(metric.target)
    assert not any(t.is_shared() for t in metric.preds + metric.target)


def test_nothing_shared_nothing_replaced() -> None:
    metric = IntentMetrics(3)
    metric.update(torch.tensor([0]), torch.tensor([0]))
    state = metric.confmat
    assert unshare_metric_states(metric) == 0
    assert metric.confmat is state


def test_the_lightning_module_unshares_in_setup() -> None:
    module = IntentClassifier(get_model("resnet18", num_classes=4))
    for metric in (module.train_metrics, module.val_metrics, module.test_metrics):
        metric.confmat.share_memory_()
    weight = next(module.parameters())
    module.setup("validate")
    assert not any(m.confmat.is_shared() for m in (module.train_metrics, module.val_metrics))
    assert not module.test_metrics.confmat.is_shared()
    assert next(module.parameters()) is weight  # parameters are Lightning's business
