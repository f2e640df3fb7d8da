"""Grad-CAM: a model whose correct heatmap is known by construction, no-grad contexts, captum."""

from __future__ import annotations

import pytest
import torch
from conftest import quiet_trainer
from torch import Tensor, nn

from walkintent.gradcam import GradCAM, normalize_cam
from walkintent.models import get_model

S = 12


def _region() -> Tensor:
    r = torch.zeros(S, S)
    r[3:8, 2:6] = 1.0
    return r


class RegionNet(nn.Module):
    """``feat`` (1x1 conv): channel 0 = x, channel 1 = 1 - x.

    Logit 0 = sum of channel 0 over the region R, logit 1 = 0.01 * sum of channel 1 outside R.
    For class 0: dy/dA_0 = R, dy/dA_1 = 0, so alpha_0 = |R| / S^2 and CAM = alpha_0 * x;
    with x = R (+ a smaller blob elsewhere) the normalised CAM is x / max(x).
    """

    def __init__(self) -> None:
        super().__init__()
        self.feat = nn.Conv2d(1, 2, 1)
        with torch.no_grad():
            self.feat.weight.copy_(torch.tensor([1.0, -1.0]).view(2, 1, 1, 1))
            self.feat.bias.copy_(torch.tensor([0.0, 1.0]))
        self.register_buffer("region", _region())

    @property
    def cam_layer(self) -> nn.Module:
        return self.feat

    def forward(self, x: Tensor) -> Tensor:
        a = self.feat(x)
        y0 = (a[:, 0] * self.region).sum(dim=(1, 2))
        y1 = 0.01 * (a[:, 1] * (1 - self.region)).sum(dim=(1, 2))
        return torch.stack([y0, y1], dim=1)


def _inputs() -> Tensor:
    x = torch.zeros(2, 1, S, S)
    x[0, 0] = _region()
    x[1, 0] = 0.5 * _region()
    x[1, 0, 9:11, 8:11] = 0.25  # outside the region: no gradient there, but alpha_0 * x > 0
    return x


def test_cam_equals_region_by_construction() -> None:
    model, x = RegionNet().eval(), _inputs()
    heat, logits, cls = GradCAM(model)(x)
    assert heat.shape == (2, 1, S, S)
    assert cls.tolist() == [0, 0]
    torch.testing.assert_close(heat[0, 0], _region())
    torch.testing.assert_close(heat[1, 0], x[1, 0] / x[1, 0].max())
    alpha0 = _region().sum() / S**2
    cam = GradCAM(model)
    cam(x[:1])
    assert cam.raw_cam is not None
    torch.testing.assert_close(cam.raw_cam[0, 0], alpha0 * _region())


def test_true_class_target() -> None:
    model, x = RegionNet().eval(), _inputs()
    heat, _, cls = GradCAM(model)(x, target=torch.tensor([1, 1]))
    assert cls.tolist() == [1, 1]
    # class 1: alpha_1 = 0.01 |not R| / S^2 > 0, CAM = alpha_1 * (1 - x), max 1 where x = 0
    expected = 1 - x[:, 0]
    torch.testing.assert_close(heat[:, 0], expected / expected.flatten(1).amax(1)[:, None, None])


def test_all_zero_cam_stays_zero() -> None:
    cam = torch.zeros(2, 1, 3, 3)
    cam[1, 0, 0, 0] = 4.0
    out = normalize_cam(cam)
    assert out[0].abs().sum() == 0
    assert out[1].max() == 1.0
    model = RegionNet().eval()
    heat, _, _ = GradCAM(model)(torch.zeros(1, 1, S, S), target=torch.tensor([0]))  # A_0 = 0
    assert heat.abs().sum() == 0


@pytest.mark.parametrize("context", ["inference_mode", "no_grad"])
def test_works_without_gradients(context: str) -> None:
    model, x = RegionNet().eval(), _inputs()
    expected, _, _ = GradCAM(model)(x)
    ctx = torch.inference_mode() if context == "inference_mode" else torch.no_grad()
    with ctx:
        inp = x.clone()  # created inside the context (an inference tensor under inference_mode)
        heat, _, _ = GradCAM(model)(inp)
    torch.testing.assert_close(heat, expected)
    assert all(p.grad is None for p in model.parameters())


def test_upsamples_to_input_size_on_a_real_backbone() -> None:
    torch.manual_seed(0)
    model = get_model("resnet18_ca").eval()
    x = torch.rand(3, 3, 32, 32)
    heat, logits, cls = GradCAM(model)(x)
    assert heat.shape == (3, 1, 32, 32)
    assert logits.shape == (3, 4)
    assert float(heat.min()) >= 0 and float(heat.max()) <= 1
    assert torch.equal(cls, logits.argmax(1))


def test_matches_captum_layer_gradcam() -> None:
    captum_attr = pytest.importorskip("captum.attr")
    torch.manual_seed(0)
    model = get_model("resnet18_ca").eval()
    x = torch.rand(4, 3, 32, 32)
    cam = GradCAM(model)
    heat, _, cls = cam(x)
    ref = captum_attr.LayerGradCam(model, model.cam_layer).attribute(
        x, target=cls, relu_attributions=True
    )
    assert cam.raw_cam is not None
    torch.testing.assert_close(cam.raw_cam, ref.detach(), rtol=1e-4, atol=1e-6)
    up = captum_attr.LayerAttribution.interpolate(ref.detach(), (32, 32), "bilinear")
    torch.testing.assert_close(heat, normalize_cam(up), rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_evaluate_focus_on_a_tiny_run(tiny_synthetic, tmp_path) -> None:  # type: ignore[no-untyped-def]
    import json

    from test_training import tiny_config

    from walkintent.focus import evaluate_focus
    from walkintent.run.fit import fit

    run_dir = tmp_path / "run"
    fit(tiny_config(), data_dir=tiny_synthetic, out=run_dir, progress=False)
    result = evaluate_focus(run_dir, split="val", data_dir=tiny_synthetic, max_images=20)
    on_disk = json.loads((run_dir / "focus.json").read_text())
    assert on_disk == result
    assert (run_dir / "focus.png").stat().st_size > 0
    for key in ("dice_mean", "dice_std", "iou_mean", "iou_std", "outside_mean", "motion_dice_mean"):
        assert 0.0 <= result[key] <= 1.0, key
    assert result["n"] == 20 and result["layer"] == "attention" and result["split"] == "val"
    true = evaluate_focus(
        run_dir, split="test", data_dir=tiny_synthetic, target="true", out=tmp_path / "other"
    )
    assert true["target"] == "true" and true["n"] > 0

    import typer
    from typer.testing import CliRunner
    from walkintent_cli.focus import focus

    app = typer.Typer()
    app.command()(focus)
    res = CliRunner().invoke(
        app,
        [
            str(run_dir),
            "--data",
            str(tiny_synthetic),
            "--split",
            "test",
            "--threshold",
            "0.4",
            "--max-images",
            "8",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "dice" in res.output and "n=8" in res.output
    print(res.output)
    bad = CliRunner().invoke(app, [str(run_dir), "--split", "train"])
    assert bad.exit_code != 0 and "split" in bad.output


class _RegionModule(__import__("lightning").LightningModule):
    def __init__(self) -> None:
        super().__init__()
        self.net = RegionNet()

    def training_step(self, batch, batch_idx):  # type: ignore[no-untyped-def]
        return self.net(batch[0]).sum() * 0.0 + self.net.feat.weight.sum() * 0.0

    def validation_step(self, batch, batch_idx):  # type: ignore[no-untyped-def]
        self.log("val/loss", self.net(batch[0]).sum())

    def configure_optimizers(self):  # type: ignore[no-untyped-def]
        return torch.optim.SGD(self.parameters(), lr=0.0)


def test_focus_callback_logs_dice_during_fit(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from walkintent.callbacks.focus import FocusCallback

    x = _inputs()
    mask = _region().expand(2, 1, S, S).clone()
    dataset = torch.utils.data.TensorDataset(x, torch.zeros(2, dtype=torch.long), mask)
    data = torch.utils.data.DataLoader(dataset, batch_size=2)
    callback = FocusCallback(every_n_epochs=1, dataloader=data)
    trainer = quiet_trainer(
        max_epochs=1, enable_checkpointing=False, default_root_dir=tmp_path, callbacks=[callback]
    )
    trainer.fit(_RegionModule(), train_dataloaders=data, val_dataloaders=data)
    # image 0: heatmap = region exactly; image 1: region at 1, the blob at 0.5 (>= 0.5 -> FP)
    d1 = 2 * 20 / (2 * 20 + 6)
    assert trainer.callback_metrics["val/focus_dice"].item() == pytest.approx((1 + d1) / 2)
    assert callback.last is not None and "iou" in callback.last
