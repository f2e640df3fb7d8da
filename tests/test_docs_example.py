"""The code of the user guides runs exactly as written.

The code is taken from the Markdown itself (every ```python block right after a
``<!-- tested -->`` line, in order), so a guide cannot drift from the library:

* ``docs/lightning-modules.md``: the worked example (a new backbone registered and trained with
  ``IntentClassifier`` and a Lightning ``Trainer``), run in a fresh interpreter in an empty
  folder — it registers models, which a name can do only once per process, and writes
  relative paths;
* ``docs/deployment.md``: the walker-side preparation written with NumPy, OpenCV and torch only,
  which must give the training pipeline's ``make_input`` images and the ``StreamingDecoder``'s
  decisions.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TinyCNN

DOCS = Path(__file__).resolve().parents[1] / "docs"
GUIDE = DOCS / "lightning-modules.md"
DEPLOYMENT = DOCS / "deployment.md"
TESTED_BLOCK = re.compile(r"^<!-- tested -->\n```python\n(.*?)^```$", re.S | re.M)


def guide_code(path: Path) -> str:
    return "\n\n".join(TESTED_BLOCK.findall(path.read_text(encoding="utf-8")))


def test_the_guide_has_the_example() -> None:
    assert len(TESTED_BLOCK.findall(GUIDE.read_text(encoding="utf-8"))) >= 3
    code = guide_code(GUIDE)
    for needle in ("@register_model(", "IntentClassifier(", "L.Trainer(", "trainer.fit("):
        assert needle in code, needle
    compile(code, str(GUIDE), "exec")  # a syntax error points at the guide


@pytest.mark.slow
def test_the_worked_example_runs(tmp_path: Path) -> None:
    script = tmp_path / "example.py"
    script.write_text(guide_code(GUIDE), encoding="utf-8")
    env = dict(os.environ, WALKINTENT_HOME=str(tmp_path / "home"))
    env.pop("WALKINTENT_CACHE", None)
    done = subprocess.run(
        [sys.executable, str(script)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-5000:]
    assert "test acc" in done.stdout
    assert (tmp_path / "runs" / "tiny_cnn" / "export" / "model.ts").is_file()


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:FutureWarning")
def test_the_walker_side_preparation_matches_training(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from walkintent.data.inputs import make_input
    from walkintent.export import export_model
    from walkintent.online import PostProcessor, StreamingDecoder

    roi = [4, 2, 20, 28]
    contract = {"input_form": "add", "crop": True, "crop_roi": roi, "image_size": 24}
    net = TinyCNN(8, stride=2, scale=10.0)
    export_model(net, torch.rand(2, 3, 24, 24), tmp_path, contract, ("torchscript",))
    monkeypatch.chdir(tmp_path)  # the guide loads "model.ts"
    guide: dict = {}
    exec(compile(guide_code(DEPLOYMENT), str(DEPLOYMENT), "exec"), guide)

    rng = np.random.default_rng(0)
    for form in ("dif", "add"):
        for crop in (None, roi):
            for size in (16, 24, 56):  # shrink, about equal, enlarge
                window = rng.integers(0, 256, (4, 32, 40, 3), dtype=np.uint8)  # not square
                spec = {"input_form": form, "crop": crop is not None, "crop_roi": crop,
                        "image_size": size}  # fmt: skip
                got = guide["prepare"](window, spec)
                assert got.shape == (1, 3, size, size) and got.dtype == torch.float32
                want = make_input(window, form, size, crop)
                np.testing.assert_allclose(got[0].permute(1, 2, 0).numpy(), want, atol=1e-6)

    decoder = StreamingDecoder.from_exported(tmp_path / "model.ts", PostProcessor(0.0, ()))
    frames = rng.integers(0, 256, (4, 32, 32, 3), dtype=np.uint8)
    decision = None
    for k, frame in enumerate(frames):
        decision = decoder.push(frame, k / 15.0)
    label, probabilities = guide["decide"](frames)
    assert decision is not None and label == decoder.classes[decision.raw_class]
    np.testing.assert_allclose(probabilities, decision.probabilities, atol=1e-6)
