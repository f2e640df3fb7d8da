"""int8 exports (walkintent.export.int8): calibration, quantisation, verification against fp32, the
refusal path, the contract inside the file, and the per-step (approach 4) model."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from typer.testing import CliRunner
from walkintent_cli.main import app

import walkintent.export.int8 as int8_export
from walkintent.config import load_config, with_overrides
from walkintent.errors import ConfigError
from walkintent.export import INT8_FILE, load_exported, ort_session, read_contract
from walkintent.export.int8 import balanced_indices, compare_decisions
from walkintent.run.export import calibration_datamodule, export_run_formats
from walkintent.run.fit import fit

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

runner = CliRunner()
TINY = {
    "seed": 2,
    "split.val": [2],
    "split.test": [3],
    "data.image_size": 32,
    "data.batch_size": 4,
    "data.num_workers": 0,
    "trainer.max_epochs": 1,
    "trainer.limit_train_batches": 1,
    "trainer.limit_val_batches": 1,
    "trainer.accelerator": "cpu",
    "trainer.devices": 1,
    "trainer.log_every_n_steps": 1,
    "callbacks.precise_bn_batches": 1,
    "model.name": "resnet18",
    "export.formats": ["onnx"],
}
TINY4 = {
    **TINY,
    "temporal.inputs": "frames",  # the window encoder (the default decodes kinematics)
    "data.batch_size": 2,
    "temporal.hidden": 16,
    "temporal.layers": 2,
    "temporal.clip_len": 12,
    "temporal.eval_clip_len": 24,
}


def _fit(approach: int, overrides: dict[str, Any], tiny: Path, out: Path) -> Path:
    config = with_overrides(load_config(f"approach{approach}"), overrides)
    fit(config, data_dir=tiny, out=out, progress=False)
    return out


@pytest.fixture(scope="module")
def run2(tiny_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _fit(2, TINY, tiny_synthetic, tmp_path_factory.mktemp("runs") / "a2")


def test_balanced_indices_take_classes_in_turn() -> None:
    labels = np.array([0] * 50 + [1] * 5 + [2] * 30 + [3] * 2)
    picked = balanced_indices(labels, 20, seed=1)
    counts = np.bincount(labels[picked], minlength=4)
    assert len(picked) == len(set(picked.tolist())) == 20
    assert counts[1] == 5 and counts[3] == 2  # the rare classes are all taken
    assert abs(int(counts[0]) - int(counts[2])) <= 1  # the rest split evenly
    assert balanced_indices(labels, 500).size == labels.size  # never more than there are
    with pytest.raises(ConfigError):
        balanced_indices(labels, 0)


def test_compare_decisions_against_sklearn() -> None:
    from sklearn.metrics import accuracy_score

    rng = np.random.default_rng(0)
    labels = rng.integers(0, 4, 200)
    fp32 = np.where(rng.random(200) < 0.8, labels, rng.integers(0, 4, 200))
    int8 = fp32.copy()
    int8[:10] = (int8[:10] + 1) % 4
    check = compare_decisions(fp32, int8, labels, 4, tolerance_points=0.5)
    assert check.acc_fp32 == pytest.approx(accuracy_score(labels, fp32))
    assert check.acc_int8 == pytest.approx(accuracy_score(labels, int8))
    assert check.agreement == pytest.approx(0.95)
    assert check.delta_acc_points == pytest.approx((check.acc_int8 - check.acc_fp32) * 100)
    drop = -check.delta_acc_points
    assert check.passed is (drop <= 0.5 and -check.delta_f1_points <= 0.5)
    assert compare_decisions(fp32, fp32, labels, 4, 0.0).passed  # identical: passes at 0
    loose = compare_decisions(fp32, int8, labels, 4, tolerance_points=max(drop, 0) + 100)
    assert loose.passed and loose.failure() == ""
    if not check.passed:
        assert "points" in check.failure() and "agreement" in check.failure()


@pytest.mark.slow  # the run2 fixture trains a tiny run (about 15 s on a quiet 2-core machine)
def test_int8_export_writes_verifies_and_carries_the_contract(run2: Path, tmp_path: Path) -> None:
    results = export_run_formats(run2, ["onnx-int8"], calibration=24, tolerance_points=100.0)
    record = results["onnx-int8"]
    path = Path(record["path"])
    assert path == run2 / INT8_FILE and path.is_file()
    assert record["verified"] is True and record["windows"] > 0
    assert 0.0 <= record["agreement"] <= 1.0
    assert record["quantization"]["format"] == "QDQ"
    assert record["quantization"]["calibration_windows"] == 24
    saved = json.loads((run2 / "contract.json").read_text())
    assert saved["exports"]["onnx-int8"]["path"] == INT8_FILE
    # integer arithmetic in the graph: QuantizeLinear / DequantizeLinear pairs
    import onnx

    ops = {n.op_type for n in onnx.load(str(path)).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops

    # the contract travels inside both ONNX files: a lone copy still has it
    for name in ("model.onnx", INT8_FILE):
        alone = tmp_path / name.replace(".", "-") / name
        alone.parent.mkdir()
        shutil.copyfile(run2 / name, alone)
        contract = read_contract(alone)
        assert contract.image_size == 32 and contract.classes == read_contract(path).classes
        assert ("quantization" in contract.extra) is (name == INT8_FILE)
        loaded = load_exported(alone, threads=1)
        assert loaded.format == ("onnx-int8" if name == INT8_FILE else "onnx")
        logits = loaded(torch.rand(3, 3, 32, 32))
        assert logits.shape == (3, len(contract.classes))
    meta = ort_session(path).get_modelmeta().custom_metadata_map
    assert json.loads(meta["walkintent.json"])["image_size"] == 32

    # re-exporting another format keeps the verified int8 file's record; a record whose file
    # is gone is dropped
    from walkintent.run.export import export_run

    export_run(run2, formats=["torchscript"])
    exports = json.loads((run2 / "contract.json").read_text())["exports"]
    assert exports["onnx-int8"] == saved["exports"]["onnx-int8"]
    assert set(exports) >= {"torchscript", "onnx", "onnx-int8"}
    (run2 / "model.pt2").unlink(missing_ok=True)
    export_run(run2, formats=["torchscript"])
    assert "export" not in json.loads((run2 / "contract.json").read_text())["exports"]


def _constant(label: int) -> Any:
    """A broken "quantiser": the fp32 graph whose logits always choose ``label``."""

    def write(fp32: Path, out: Path, feeds: Any, contract: Any = None, **_: Any) -> dict:
        import onnx
        from onnx import helper, numpy_helper

        model = onnx.load(str(fp32))
        graph = model.graph
        old = graph.output[0].name
        for node in graph.node:
            node.output[:] = [f"{o}_pre" if o == old else o for o in node.output]
        onehot = np.zeros((1, 4), np.float32)
        onehot[0, label] = 1e3
        graph.initializer.extend(
            [numpy_helper.from_array(np.zeros(1, np.float32), "zero"),
             numpy_helper.from_array(onehot, "onehot")]
        )  # fmt: skip
        graph.node.extend(
            [helper.make_node("Mul", [f"{old}_pre", "zero"], ["zeroed"]),
             helper.make_node("Add", ["zeroed", "onehot"], [old])]
        )  # fmt: skip
        onnx.save(model, str(out))
        return {"format": "QDQ", "calibration_windows": 0}

    return write


@pytest.mark.slow
def test_a_failed_check_keeps_fp32_and_says_by_how_much(
    run2: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from walkintent.run.folder import RunFolder

    # always the rarest test class: its F1 (macro recall 1/4, precision f/4) is below any
    # other constant's, and below an untrained network's unless that network is this constant
    loader = calibration_datamodule(RunFolder(run2), None).unaugmented().test_dataloader()
    labels = np.concatenate([batch[1].numpy() for batch in loader])
    rarest = int(np.argmin(np.bincount(labels, minlength=4)))
    (run2 / INT8_FILE).unlink(missing_ok=True)
    before = (run2 / "model.onnx").read_bytes()
    monkeypatch.setattr(int8_export, "quantize_onnx", _constant(rarest))
    args = ["export", str(run2), "--formats", "onnx-int8", "--calibration", "4"]
    result = runner.invoke(app, [*args, "--int8-tolerance", "0"])
    assert result.exit_code != 0, result.output
    lines = result.output.strip().splitlines()
    assert lines[-1].startswith("error:") and "not kept" in lines[-1] and "points" in lines[-1]
    assert not (run2 / INT8_FILE).exists()
    assert (run2 / "model.onnx").read_bytes() == before
    assert not [p for p in run2.iterdir() if ".tmp" in p.name]
    saved = json.loads((run2 / "contract.json").read_text())["exports"]["onnx-int8"]
    assert "refused" in saved and saved["passed"] is False and saved["delta_f1_points"] < 0


class _Small(torch.nn.Module):
    """A network small enough that a whole trial's replay costs little."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = torch.nn.Conv2d(3, 8, 3, stride=2)
        self.fc = torch.nn.Linear(8, 4)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(torch.relu(self.conv(x)).mean(dim=(2, 3)))


def test_simulate_trials_runs_an_int8_file(tiny_synthetic: Path, tmp_path: Path) -> None:
    from walkintent.export import export_model
    from walkintent.export.int8 import quantize_onnx

    contract = {"input_form": "dif", "image_size": 16, "model": "small"}
    export_model(_Small(), torch.rand(2, 3, 16, 16), tmp_path, contract, ("onnx",))
    feeds = [{"input": torch.rand(4, 3, 16, 16).numpy()}]
    quantize_onnx(tmp_path / "model.onnx", tmp_path / INT8_FILE, feeds)
    alone = tmp_path / "alone" / INT8_FILE  # the file alone: its contract is inside
    alone.parent.mkdir()
    shutil.copyfile(tmp_path / INT8_FILE, alone)
    out = tmp_path / "sim-int8"
    args = ["simulate-trials", str(alone), "--data", str(tiny_synthetic), "--test", "3"]
    args += ["--no-ceiling"]
    result = runner.invoke(app, [*args, "--out", str(out), "--no-plots", "--threads", "1"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] > 0


@pytest.mark.slow
def test_per_step_model_exports_and_quantises_with_its_state(
    tiny_synthetic: Path, tmp_path: Path
) -> None:
    run4 = _fit(4, {**TINY4, "export.formats": ["onnx", "onnx-int8"],
                    "export.int8_calibration": 16, "export.int8_tolerance": 100.0},
                tiny_synthetic, tmp_path / "a4")  # fmt: skip
    saved = json.loads((run4 / "contract.json").read_text())
    record = saved["exports"]["onnx-int8"]
    assert record["per_step"] is True and record["verified"] is True
    assert 0.0 <= record["agreement"] <= 1.0
    int8 = run4 / INT8_FILE
    session = ort_session(int8)
    assert [i.name for i in session.get_inputs()] == ["window", "state"]
    assert [o.name for o in session.get_outputs()] == ["logits", "state_out"]
    contract = read_contract(int8)
    assert contract.extra["stateful"] is True and "quantization" in contract.extra
    loaded = load_exported(int8)  # window → logits, the state carried inside
    first = loaded(torch.rand(1, 3, 32, 32))
    assert first.shape == (1, 4)
    state_after = loaded.model.state.clone()
    assert state_after.abs().sum() > 0  # the state moved on
    loaded.model.reset()
    assert loaded.model.state.abs().sum() == 0
