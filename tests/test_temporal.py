"""Approach 4's network, losses and per-step export: causal, streamable, exported exactly."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from walkintent.errors import ConfigError, WalkIntentError
from walkintent.export import export_step_model, load_exported, read_contract
from walkintent.models import get_model
from walkintent.models.temporal import (
    StatefulModel,
    TemporalDecoder,
    load_encoder,
    stateful_model,
)
from walkintent.run.recipe import init_from_checkpoint
from walkintent.tasks.losses import (
    anticipation_loss,
    clip_cross_entropy,
    clip_loss,
    previous_labels,
)

SIZE = 32


def _decoder(head: str = "tcn", **kw: object) -> TemporalDecoder:
    torch.manual_seed(0)
    options = {"hidden": 16, "layers": 2, **kw}
    return get_model("temporal_decoder", backbone="resnet18", head=head, **options).eval()


def _clip(length: int = 10, batch: int = 1, seed: int = 1) -> torch.Tensor:
    return torch.rand(batch, length, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("head", ["tcn", "gru"])
def test_streaming_step_by_step_equals_the_clip_forward(head: str) -> None:
    net = _decoder(head)
    clip = _clip(12)
    with torch.no_grad():
        batched = net(clip)[0]
    stream = stateful_model(net)
    stepped = torch.cat([stream(clip[:, t]) for t in range(clip.shape[1])])
    assert stepped.shape == batched.shape == (12, 4)
    assert torch.allclose(stepped, batched, atol=1e-5)
    stream.reset()  # a new stream starts from the zero state again
    assert torch.allclose(stream(clip[:, 0]), batched[:1], atol=1e-5)


@pytest.mark.parametrize("head", ["tcn", "gru"])
def test_no_look_ahead(head: str) -> None:
    """Changing window t changes no decision before t."""
    net = _decoder(head)
    clip = _clip(10)
    changed = clip.clone()
    changed[:, 6] = torch.rand(1, 3, SIZE, SIZE)
    with torch.no_grad():
        a, b = net(clip)[0], net(changed)[0]
    assert torch.allclose(a[:6], b[:6], atol=1e-6)
    assert not torch.allclose(a[6], b[6], atol=1e-6)


def test_tcn_receptive_field_is_what_it_says() -> None:
    net = _decoder("tcn", layers=2, kernel=3)
    assert net.receptive_field == 1 + 2 * (1 + 2)  # 7 windows
    clip = _clip(12)
    changed = clip.clone()
    changed[:, 2] = torch.rand(1, 3, SIZE, SIZE)
    with torch.no_grad():
        a, b = net(clip)[0], net(changed)[0]
    rf = net.receptive_field
    assert not torch.allclose(a[2 + rf - 1], b[2 + rf - 1], atol=1e-6)  # still inside
    assert torch.allclose(a[2 + rf :], b[2 + rf :], atol=1e-6)  # beyond it: unchanged


def test_gru_truncated_backprop_cuts_the_gradient_but_not_the_values() -> None:
    net = _decoder("gru", tbptt_steps=3, dropout=0.0)
    head = net.head
    head.train()
    x = torch.rand(1, 8, head.proj.in_features, requires_grad=True)
    state = torch.zeros(head.state_shape(1))
    logits, _ = head(x, state)
    logits[0, -1].sum().backward()
    grad = x.grad[0].abs().sum(dim=1)
    assert grad[6:].sum() > 0  # the last chunk (windows 6, 7) gets gradient
    assert torch.all(grad[:6] == 0)  # earlier chunks do not: the state was detached
    head.eval()
    with torch.no_grad():
        full, _ = head(x, state)
    assert torch.allclose(full, logits.detach(), atol=1e-6)


def test_anticipation_loss_against_the_formula() -> None:
    g = torch.Generator().manual_seed(3)
    logits = torch.randn(2, 5, 4, generator=g)
    labels = torch.randint(0, 4, (2, 5), generator=g)
    mask = torch.ones(2, 5, dtype=torch.bool)
    mask[0, :2] = False
    since = torch.tensor([[0.0, 0.1, 0.32, 0.64, 5.0], [0.0, 0.2, 0.4, 1e3, 0.16]])
    ramp = 0.64
    p = torch.softmax(logits, -1).numpy().astype(np.float64)
    total, count = 0.0, 0
    for b in range(2):
        for t in range(5):
            if not mask[b, t]:
                continue
            c = int(labels[b, t])
            w = min(1.0, float(since[b, t]) / ramp)
            wrong = sum(np.log(1 - p[b, t, k]) for k in range(4) if k != c)
            total += -np.log(p[b, t, c]) - w * wrong
            count += 1
    got = float(anticipation_loss(logits, labels, mask, since, ramp))
    assert got == pytest.approx(total / count, rel=1e-5)
    # right after a change (weight 0) it is the cross-entropy
    zero = torch.zeros_like(since)
    assert float(anticipation_loss(logits, labels, mask, zero, ramp)) == pytest.approx(
        float(clip_cross_entropy(logits, labels, mask)), rel=1e-6
    )


def test_previous_labels_name_the_action_that_just_ended() -> None:
    labels = torch.tensor([[1, 1, 0, 0, 2, 2, 2], [3, 3, 3, 3, 3, 3, 3]])
    expected = [[-1, -1, 1, 1, 0, 0, 0], [-1] * 7]
    assert previous_labels(labels).tolist() == expected


def test_anticipation_loss_forgiving_the_previous_action_against_the_formula() -> None:
    """Only the action that just ended is forgiven by the ramp; a run that starts the clip (no
    previous action in view) forgives every wrong class."""
    g = torch.Generator().manual_seed(5)
    logits = torch.randn(2, 6, 4, generator=g)
    labels = torch.tensor([[0, 0, 2, 2, 2, 1], [3, 3, 3, 0, 0, 0]])
    mask = torch.ones(2, 6, dtype=torch.bool)
    since = torch.tensor([[5.0, 5.1, 0.0, 0.07, 0.13, 0.0], [0.1, 0.2, 0.3, 0.0, 0.3, 0.9]])
    ramp = 0.64
    p = torch.softmax(logits, -1).numpy().astype(np.float64)
    total = 0.0
    for b in range(2):
        previous = -1
        for t in range(6):
            if t > 0 and labels[b, t] != labels[b, t - 1]:
                previous = int(labels[b, t - 1])
            c = int(labels[b, t])
            w = min(1.0, float(since[b, t]) / ramp)
            for k in range(4):
                if k != c:
                    weight = w if previous < 0 or k == previous else 1.0
                    total -= weight * np.log(1 - p[b, t, k])
            total -= np.log(p[b, t, c])
    got = float(anticipation_loss(logits, labels, mask, since, ramp, forgive="previous"))
    assert got == pytest.approx(total / 12, rel=1e-5)
    # it costs more than forgiving all: the classes it no longer forgives weigh in
    assert got > float(anticipation_loss(logits, labels, mask, since, ramp))
    with pytest.raises(ValueError, match="forgive"):
        anticipation_loss(logits, labels, mask, since, ramp, forgive="some")


@pytest.mark.parametrize("loss", ["ce", "anticipation"])
def test_turn_swap_weight_adds_the_opposite_turn_against_the_formula(loss: str) -> None:
    """``swap_weight`` adds ``w · −log(1 − p)`` of the opposite turn on turn windows only, at
    full weight right after a change; 0 leaves the loss as it was."""
    g = torch.Generator().manual_seed(7)
    logits = torch.randn(2, 6, 4, generator=g)
    labels = torch.tensor([[0, 1, 2, 2, 3, 3], [1, 1, 3, 3, 2, 0]])  # 2 = right, 3 = left
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[1, 0] = False
    since = torch.tensor([[5.0, 0.0, 0.0, 0.07, 0.0, 0.13], [0.1, 0.2, 0.0, 0.3, 0.0, 0.0]])
    p = torch.softmax(logits, -1).numpy().astype(np.float64)
    classes, kept = labels.numpy(), mask.numpy()
    turn = kept & np.isin(classes, (2, 3))
    opposite = np.where(turn, 5 - classes, 0)  # right <-> left; 0 where unused
    p_opposite = np.take_along_axis(p, opposite[..., None], axis=-1)[..., 0]
    extra, count = -np.log(1 - p_opposite[turn]).sum(), kept.sum()
    base = float(clip_loss(loss, logits, labels, mask, since))
    got = float(clip_loss(loss, logits, labels, mask, since, swap_weight=2.5))
    assert got == pytest.approx(base + 2.5 * extra / count, rel=1e-5)
    assert float(clip_loss(loss, logits, labels, mask, since, swap_weight=0.0)) == base
    no_turns = torch.zeros_like(labels)  # stop everywhere: nothing to swap
    assert float(clip_loss(loss, logits, no_turns, mask, since, swap_weight=9.0)) == (
        pytest.approx(float(clip_loss(loss, logits, no_turns, mask, since)), rel=1e-6)
    )
    with pytest.raises(ValueError, match="swap_weight"):
        clip_loss(loss, logits, labels, mask, since, swap_weight=-1.0)


FORMATS = ["torchscript", "export"] + (
    ["onnx"]
    if importlib.util.find_spec("onnxscript") and importlib.util.find_spec("onnxruntime")
    else []
)


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
@pytest.mark.parametrize("head", ["tcn", "gru"])
def test_per_step_export_matches_the_eager_clip_forward(tmp_path: Path, head: str) -> None:
    net = _decoder(head)
    contract = {"image_size": SIZE, "model": "resnet18"}
    results = export_step_model(net, tmp_path, contract, formats=FORMATS)
    clip = _clip(9, seed=5)
    with torch.no_grad():
        want = net(clip)[0]
    for fmt in FORMATS:
        info = results[fmt]
        assert info["verified"] and info["max_abs_diff"] <= 1e-4
        path = Path(info["path"])
        contract_in_file = read_contract(path) if path.suffix != ".onnx" else None
        if contract_in_file is not None:
            assert contract_in_file.extra["stateful"] is True
        loaded = load_exported(path)
        assert isinstance(loaded.model, StatefulModel)
        got = torch.cat([loaded.model(clip[:, t]) for t in range(9)])
        assert torch.allclose(got, want, atol=1e-4), fmt
    record = json.loads((tmp_path / "contract.json").read_text())
    assert record["state_shape"] == list(net.head.state_shape(1))
    assert record["contract"]["inputs"] == ["window", "state"]


def test_a_client_without_walkintent_runs_the_torchscript_step(tmp_path: Path) -> None:
    net = _decoder("tcn")
    export_step_model(net, tmp_path, {"image_size": SIZE}, formats=["torchscript"])
    files = {"walkintent.json": ""}
    step = torch.jit.load(str(tmp_path / "model.ts"), _extra_files=files)
    contract = json.loads(files["walkintent.json"])
    state = torch.zeros(contract["state_shape"])
    clip = _clip(5, seed=7)
    outs = []
    for t in range(5):
        logits, state = step(clip[:, t], state)
        outs.append(logits)
    with torch.no_grad():
        assert torch.allclose(torch.cat(outs), net(clip)[0], atol=1e-4)


def test_encoder_init_from_a_checkpoint_and_a_mismatch(tmp_path: Path) -> None:
    source = get_model("resnet18", num_classes=4)
    ckpt = tmp_path / "best.ckpt"
    torch.save({"state_dict": {f"net.{k}": v for k, v in source.state_dict().items()}}, ckpt)
    net = _decoder("tcn")
    assert load_encoder(net, ckpt) == ckpt
    for key, value in source.state_dict().items():
        assert torch.equal(net.encoder.state_dict()[key], value)
    other = tmp_path / "other.ckpt"
    wrong = get_model("resnet18_ca", num_classes=4)
    torch.save({"state_dict": {f"net.{k}": v for k, v in wrong.state_dict().items()}}, other)
    with pytest.raises(ConfigError, match="does not match"):
        load_encoder(net, other)
    with pytest.raises(ConfigError, match="not a run folder or a checkpoint"):
        init_from_checkpoint(tmp_path / "missing.ckpt")


def test_unknown_head_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="unknown temporal head"):
        get_model("temporal_decoder", backbone="resnet18", head="lstm")


def test_stateful_contract_without_a_state_shape_is_refused(tmp_path: Path) -> None:
    from walkintent.export import PreprocessingContract, wrap_stateful

    with pytest.raises(WalkIntentError, match="state_shape"):
        wrap_stateful(lambda w, s: (w, s), PreprocessingContract(extra={"stateful": True}))


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_bench_latency_times_approach4_beside_its_backbone() -> None:
    from walkintent.bench import bench_latency

    report = bench_latency(
        model="resnet18", image_size=SIZE, temporal="tcn", decisions=3, warmup=1, threads=1
    )
    names = [row.runtime for row in report.rows]
    assert {"eager", "torchscript", "eager+tcn", "torchscript+tcn"} <= set(names)
    assert all(row.decisions == 3 and row.median_ms > 0 for row in report.rows)
    with pytest.raises(ConfigError, match="--temporal"):
        bench_latency(model="resnet18", image_size=SIZE, temporal="lstm")
