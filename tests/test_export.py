"""Model export: TorchScript + torch.export files, their verification, contract, callback."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path
from types import SimpleNamespace

import lightning.pytorch as L
import pytest
import torch
from conftest import quiet_trainer
from torch import Tensor, nn
from torch.utils.data import DataLoader, TensorDataset

import walkintent.export.window as window_export
from walkintent.callbacks import ExportCallback, load_net_state_dict
from walkintent.errors import ConfigError, WalkIntentError
from walkintent.export import (
    PreprocessingContract,
    export_model,
    load_exported,
    read_contract,
    silence_torchscript_deprecation,
)
from walkintent.models import get_model

SIZE = 32
# model.onnx needs onnx + onnxscript, its verification onnxruntime: the onnx extra, which dev
# includes. CI installs dev, so there a missing ONNX stack fails the ONNX tests instead of skipping.
HAS_ONNX_EXPORT = all(importlib.util.find_spec(m) for m in ("onnx", "onnxscript"))
HAS_ONNX = HAS_ONNX_EXPORT and importlib.util.find_spec("onnxruntime") is not None
requires_onnx = pytest.mark.skipif(
    not HAS_ONNX and not os.environ.get("CI"),
    reason="the onnx extra is not installed (pip install -e '.[onnx]')",
)
CONTRACT = {
    "input_form": "add",
    "crop": True,
    "crop_roi": [8, 0, 16, 32],
    "image_size": SIZE,
    "window": 4,
    "fps": 15.0,
    "classes": ["stop", "walk", "turn_right", "turn_left"],
    "model": "resnet18_ca",
    "site": "lab-2",  # an unknown key: kept verbatim
}


def _ts_deprecations(records: list[warnings.WarningMessage]) -> list[str]:
    return [
        str(r.message)
        for r in records
        if issubclass(r.category, FutureWarning) and "torch.jit" in str(r.message)
    ]


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """resnet18_ca at 32×32 exported once, with the eager logits saved beside it."""
    torch.manual_seed(0)
    net = get_model("resnet18_ca", num_classes=4).eval()
    out = tmp_path_factory.mktemp("export")
    example = torch.rand(2, 3, SIZE, SIZE)
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        results = export_model(net, example, out, CONTRACT)
    x = torch.rand(3, 3, SIZE, SIZE)
    with torch.no_grad():
        logits = net(x)
    torch.save(x, out / "x.pt")
    torch.save(logits, out / "logits.pt")
    return SimpleNamespace(net=net, out=out, results=results, x=x, logits=logits, warnings=records)


def test_export_writes_and_verifies_both_formats(exported: SimpleNamespace) -> None:
    res, out = exported.results, exported.out
    assert set(res) == {"torchscript", "export", "onnx"}
    if HAS_ONNX_EXPORT:
        assert res["onnx"]["path"] == str(out / "model.onnx") and (out / "model.onnx").is_file()
    else:
        assert res["onnx"] == {"skipped": "onnx and onnxscript not installed"}
    for fmt, name in (("torchscript", "model.ts"), ("export", "model.pt2")):
        assert res[fmt]["path"] == str(out / name) and (out / name).is_file()
        assert res[fmt]["max_abs_diff"] <= 1e-4
        assert res[fmt]["batch_sizes"] == [2, 3]  # example + a random batch of another size
    assert res["torchscript"]["method"] == "trace"
    assert res["export"]["dynamic_batch"] is True
    record = json.loads((out / "contract.json").read_text())
    assert record["contract"]["input_form"] == "add"
    assert record["exports"]["torchscript"]["path"] == "model.ts"
    assert record["input_shape"] == ["batch", 3, SIZE, SIZE]
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp file left


def test_no_torchscript_deprecation_warning_escapes(exported: SimpleNamespace) -> None:
    assert _ts_deprecations(exported.warnings) == []


def test_only_the_torchscript_deprecation_is_silenced() -> None:
    with pytest.warns(FutureWarning, match="something else"):
        with silence_torchscript_deprecation():
            warnings.warn(
                "`torch.jit.trace` is deprecated. Please switch", FutureWarning, stacklevel=1
            )
            warnings.warn("something else is deprecated", FutureWarning, stacklevel=1)


def test_contract_round_trip(exported: SimpleNamespace) -> None:
    contract = PreprocessingContract.from_dict(CONTRACT)
    assert contract.extra == {"site": "lab-2"}
    assert PreprocessingContract.from_json(contract.to_json()) == contract
    assert contract.to_dict()["site"] == "lab-2"  # extra keys go back to the top level
    for name in ("model.ts", "model.pt2", "contract.json"):
        assert read_contract(exported.out / name) == contract
    with pytest.raises(ConfigError, match="input_form"):
        PreprocessingContract(input_form="sum")
    with pytest.raises(ConfigError, match="crop_roi"):
        PreprocessingContract(crop_roi=[0, 0, 0, 4])
    with pytest.warns(UserWarning, match="crop_roi is missing"):
        PreprocessingContract(crop=True)


def test_export_rejects_bad_requests(tmp_path: Path) -> None:
    net = nn.Conv2d(3, 4, 1)
    with pytest.raises(ConfigError, match="image_size"):
        export_model(net, torch.rand(2, 3, 16, 16), tmp_path, {"image_size": 32})
    with pytest.raises(ConfigError, match="format"):
        export_model(net, torch.rand(2, 3, 16, 16), tmp_path, {"image_size": 16}, ["tflite"])


_FRESH = r"""
import json, sys
sys.modules["walkintent"] = None  # any import of walkintent would now fail
import torch
ts, pt2, xp, yp = sys.argv[1:5]
x, ref = torch.load(xp), torch.load(yp)
files = {"walkintent.json": ""}
model = torch.jit.load(ts, _extra_files=files)
program = torch.export.load(pt2).module()
with torch.no_grad():
    out = {
        "ts": (model(x) - ref).abs().max().item(),
        "ts_batch1": (model(x[:1]) - ref[:1]).abs().max().item(),
        "pt2": (program(x) - ref).abs().max().item(),
        "pt2_batch1": (program(x[:1]) - ref[:1]).abs().max().item(),
    }
out["contract"] = json.loads(files["walkintent.json"])
out["walkintent_modules"] = [k for k, v in sys.modules.items() if k.startswith("walkintent") and v]
print(json.dumps(out))
"""


def _run_fresh_python(out: Path, script: str, files: tuple[str, ...]) -> dict:
    """Run ``script`` in a new Python (no PYTHONPATH, so no walkintent) on ``files`` in ``out``;
    its last stdout line is JSON."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, "-c", script, *(str(out / n) for n in files)],
        cwd=out,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_fresh_python_without_walkintent_reproduces_logits(exported: SimpleNamespace) -> None:
    got = _run_fresh_python(exported.out, _FRESH, ("model.ts", "model.pt2", "x.pt", "logits.pt"))
    assert got["walkintent_modules"] == []
    for key in ("ts", "ts_batch1", "pt2", "pt2_batch1"):
        assert got[key] <= 1e-5, (key, got[key])
    assert got["contract"]["crop_roi"] == [8, 0, 16, 32]
    assert got["contract"]["classes"] == CONTRACT["classes"]


_FRESH_ONNX = r"""
import json, sys
sys.modules["walkintent"] = None  # any import of walkintent would now fail
import numpy as np
import onnxruntime as ort
import torch
onnx_path, xp, yp = sys.argv[1:4]
x, ref = torch.load(xp).numpy(), torch.load(yp).numpy()
session = ort.InferenceSession(onnx_path, providers=["CPUExecutionProvider"])
name = session.get_inputs()[0].name
out = {
    "onnx": float(np.abs(session.run(None, {name: x})[0] - ref).max()),
    "onnx_batch1": float(np.abs(session.run(None, {name: x[:1]})[0] - ref[:1]).max()),
    "input": [d if isinstance(d, int) else "dynamic" for d in session.get_inputs()[0].shape],
}
out["walkintent_modules"] = [k for k, v in sys.modules.items() if k.startswith("walkintent") and v]
print(json.dumps(out))
"""


@requires_onnx
def test_onnx_export_is_verified_in_onnx_runtime(exported: SimpleNamespace) -> None:
    res, out = exported.results["onnx"], exported.out
    assert res["verified"] is True and res["max_abs_diff"] <= 1e-4
    record = json.loads((out / "contract.json").read_text())["exports"]["onnx"]
    assert record["path"] == "model.onnx" and record["verified"] is True
    loaded = load_exported(out / "model.onnx")
    assert loaded.format == "onnx" and loaded.contract == read_contract(out / "model.ts")
    for x, ref in ((exported.x, exported.logits), (exported.x[:1], exported.logits[:1])):
        assert (loaded(x) - ref).abs().max().item() <= 1e-4  # batch 3 and 1: dynamic batch


@requires_onnx
def test_fresh_python_without_walkintent_runs_the_onnx_model(exported: SimpleNamespace) -> None:
    got = _run_fresh_python(exported.out, _FRESH_ONNX, ("model.onnx", "x.pt", "logits.pt"))
    assert got["walkintent_modules"] == []
    assert got["input"] == ["dynamic", 3, SIZE, SIZE]
    for key in ("onnx", "onnx_batch1"):
        assert got[key] <= 1e-4, (key, got[key])


def test_torch_export_load_in_process(exported: SimpleNamespace) -> None:
    program = torch.export.load(str(exported.out / "model.pt2")).module()
    with torch.no_grad():
        assert (program(exported.x) - exported.logits).abs().max().item() <= 1e-5


def test_load_exported(exported: SimpleNamespace) -> None:
    for path, fmt in ((exported.out, "export"), (exported.out / "model.ts", "torchscript")):
        loaded = load_exported(path)
        assert loaded.format == fmt
        model, contract = loaded
        assert contract.input_form == "add"
        assert (loaded(exported.x) - exported.logits).abs().max().item() <= 1e-5


@pytest.mark.parametrize("loader", ["load_torchscript", "load_program"])
def test_broken_export_raises_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, loader: str
) -> None:
    real = getattr(window_export, loader)

    def broken(path: Path):  # noqa: ANN202
        model = real(path)
        return lambda x: model(x) + 0.01

    monkeypatch.setattr(window_export, loader, broken)
    (tmp_path / "model.ts").write_bytes(b"previous export")
    net = nn.Sequential(nn.Conv2d(3, 4, 3), nn.AdaptiveAvgPool2d(1), nn.Flatten())
    with pytest.raises(WalkIntentError, match=r"differs from the eager model by 0\.01"):
        export_model(net, torch.rand(2, 3, 16, 16), tmp_path, {"image_size": 16})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.ts"]  # no temp, no new file
    assert (tmp_path / "model.ts").read_bytes() == b"previous export"


class _BatchDependent(nn.Module):
    """Batch-size control flow: tracing freezes it and torch.export specialises the batch."""

    def __init__(self) -> None:
        super().__init__()
        self.fc = nn.Linear(3, 2)

    def forward(self, x: Tensor) -> Tensor:
        y = self.fc(x.mean(dim=(2, 3)))
        if x.shape[0] == 2:
            return y * 2.0
        return y


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")  # the trace is wrong: expected
def test_fallbacks_script_and_static_shapes(tmp_path: Path) -> None:
    formats = ("torchscript", "export")  # ONNX: test_onnx_static_batch_fallback
    res = export_model(
        _BatchDependent(), torch.rand(2, 3, 16, 16), tmp_path, {"image_size": 16}, formats
    )
    assert res["torchscript"]["method"] == "script"
    assert "trace: max abs diff" in res["torchscript"]["fallback_reason"]
    assert res["export"]["dynamic_batch"] is False
    assert res["export"]["static_reason"]
    assert res["export"]["max_abs_diff"] == 0.0


@requires_onnx
def test_onnx_static_batch_fallback(tmp_path: Path) -> None:
    res = export_model(
        _BatchDependent(), torch.rand(2, 3, 16, 16), tmp_path, {"image_size": 16}, ("onnx",)
    )
    assert res["onnx"]["max_abs_diff"] <= 1e-4
    assert res["onnx"]["dynamic_batch"] is False and res["onnx"]["batch_sizes"] == [2]


# ---------------------------------------------------------------------------------------------
# The callback
# ---------------------------------------------------------------------------------------------


class _TinyNet(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(3, 8, 3, padding=1)
        self.bn = nn.BatchNorm2d(8)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Linear(8, 4)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc(self.pool(torch.relu(self.bn(self.conv(x)))).flatten(1))


class _TinyModule(L.LightningModule):
    def __init__(self, image_size: int = 16, input_form: str = "add") -> None:
        super().__init__()
        self.save_hyperparameters()
        self.net = _TinyNet()

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)

    def training_step(self, batch: tuple[Tensor, Tensor], _: int) -> Tensor:
        x, y = batch
        return nn.functional.cross_entropy(self(x), y)

    def validation_step(self, batch: tuple[Tensor, Tensor], _: int) -> None:
        # epoch 0 scores best: the best checkpoint is not the last one
        self.log("val/score", -float(self.current_epoch), on_epoch=True)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.SGD(self.parameters(), lr=0.5)

    def preprocessing_contract(self) -> dict:
        return {"window": 6, "model": "tiny"}


def _loader() -> DataLoader:
    g = torch.Generator().manual_seed(0)
    data = TensorDataset(
        torch.rand(8, 3, 16, 16, generator=g), torch.randint(0, 4, (8,), generator=g)
    )
    return DataLoader(data, batch_size=4)


def _fit(tmp_path: Path, callbacks: list, max_epochs: int = 2, **kwargs) -> _TinyModule:
    torch.manual_seed(0)
    module = _TinyModule()
    trainer = quiet_trainer(
        max_epochs=max_epochs,
        limit_train_batches=2,
        limit_val_batches=1,
        default_root_dir=tmp_path,
        callbacks=callbacks,
        **kwargs,
    )
    trainer.fit(module, _loader(), _loader())
    return module


def test_callback_exports_the_best_checkpoint(
    tmp_path: Path, recwarn: pytest.WarningsRecorder
) -> None:
    checkpoint = L.callbacks.ModelCheckpoint(
        dirpath=tmp_path / "ckpt", monitor="val/score", mode="max", save_top_k=1
    )
    export = ExportCallback(
        out_dir=tmp_path / "export", formats=("torchscript", "export"), contract={"fps": 10.0}
    )
    module = _fit(tmp_path, [checkpoint, export])

    assert "epoch=0" in Path(checkpoint.best_model_path).name
    assert export.source == checkpoint.best_model_path
    best = load_net_state_dict(checkpoint.best_model_path)
    with silence_torchscript_deprecation():
        scripted = torch.jit.load(str(tmp_path / "export" / "model.ts"))
    exported_state = scripted.state_dict()
    for key, value in best.items():
        assert torch.equal(exported_state[key], value), key
    last = module.net.state_dict()
    assert not torch.equal(last["fc.weight"], best["fc.weight"])  # training moved on after it

    program = torch.export.load(str(tmp_path / "export" / "model.pt2")).module()
    reference = _TinyNet()
    reference.load_state_dict(best)
    x = torch.rand(3, 3, 16, 16)
    with torch.no_grad():
        assert (program(x) - reference.eval()(x)).abs().max().item() <= 1e-5

    contract = read_contract(tmp_path / "export" / "model.ts")
    # hparams (image_size, input_form) < preprocessing_contract() < the callback's contract
    assert (contract.image_size, contract.input_form) == (16, "add")
    assert (contract.window, contract.model, contract.fps) == (6, "tiny", 10.0)
    assert set(export.results) == {"torchscript", "export"}
    assert _ts_deprecations(recwarn.list) == []


def test_callback_without_checkpoint_exports_current_weights(tmp_path: Path) -> None:
    export = ExportCallback(formats=("torchscript",))
    module = _fit(tmp_path, [export], max_epochs=1, enable_checkpointing=False)
    assert export.source == "current weights"
    assert export.dirpath == tmp_path / "export"  # default_root_dir without a logger
    with silence_torchscript_deprecation():
        state = torch.jit.load(str(tmp_path / "export" / "model.ts")).state_dict()
    assert torch.equal(state["fc.weight"], module.net.state_dict()["fc.weight"])


def test_contract_lookup_order() -> None:
    module = _TinyModule(image_size=24, input_form="dif")
    trainer = SimpleNamespace(datamodule=SimpleNamespace(hparams={"target_fps": 30.0, "window": 2}))
    contract, example = ExportCallback(contract={"crop": False}).resolve_contract(trainer, module)
    assert contract.fps == 30.0  # datamodule (alias target_fps)
    assert (contract.image_size, contract.input_form) == (24, "dif")  # module hparams
    assert contract.window == 6  # preprocessing_contract() overrides the datamodule
    assert example.shape == (2, 3, 24, 24)


def test_contract_method_may_return_none(monkeypatch: pytest.MonkeyPatch) -> None:
    module = _TinyModule(image_size=16)
    monkeypatch.setattr(module, "preprocessing_contract", lambda: None)
    contract, example = ExportCallback().resolve_contract(SimpleNamespace(), module)
    assert (contract.image_size, contract.window, contract.model) == (16, 4, "_TinyNet")
    assert example.shape == (2, 3, 16, 16)


@requires_onnx
@pytest.mark.parametrize("name", ["model.ts", "model.pt2", "model.onnx"])
def test_the_contract_travels_inside_each_model_file(
    exported: SimpleNamespace, tmp_path: Path, name: str
) -> None:
    """A model file copied alone into an empty folder (no contract.json) still says how to
    prepare its input, and loads with it."""
    alone = tmp_path / name
    alone.write_bytes((exported.out / name).read_bytes())
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]
    contract = read_contract(alone)
    assert contract == PreprocessingContract.from_dict(CONTRACT)
    assert contract.crop_roi == [8, 0, 16, 32] and contract.extra["site"] == "lab-2"
    loaded = load_exported(alone)
    assert loaded.contract == contract
    assert (loaded(exported.x) - exported.logits).abs().max().item() <= 1e-4


@requires_onnx
def test_onnx_metadata_holds_the_contract_for_onnx_runtime_alone(
    exported: SimpleNamespace,
) -> None:
    """What a walker with only onnxruntime reads: the model's custom metadata."""
    from walkintent.export import ort_session

    session = ort_session(exported.out / "model.onnx", threads=1)
    meta = session.get_modelmeta().custom_metadata_map
    assert json.loads(meta["walkintent.json"])["crop_roi"] == [8, 0, 16, 32]
    options = session.get_session_options()
    assert options.intra_op_num_threads == 1 and options.inter_op_num_threads == 1
    default = ort_session(exported.out / "model.onnx").get_session_options()
    assert default.intra_op_num_threads == torch.get_num_threads()  # --threads governs both


def test_int8_is_not_an_export_model_format(tmp_path: Path) -> None:
    net = nn.Sequential(nn.Conv2d(3, 4, 3), nn.Flatten())
    with pytest.raises(ConfigError, match="calibration"):
        export_model(net, torch.rand(2, 3, 16, 16), tmp_path, {"image_size": 16}, ("onnx-int8",))


def test_the_export_tolerance_is_relative_to_the_output_scale() -> None:
    """atol holds for outputs up to 1 and grows with the largest output beyond it (float32
    rounding does), never below atol itself."""
    import torch

    from walkintent.export.window import output_scale

    assert output_scale([torch.tensor([0.5, -0.2])]) == 1.0
    assert output_scale([torch.tensor([[3.0, -20.0]]), torch.tensor([4.0])]) == 20.0
    assert output_scale([torch.tensor([float("nan")])]) == 1.0
