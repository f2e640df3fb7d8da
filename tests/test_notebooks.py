"""The teaching notebooks: committed without outputs, and each runs top to bottom.

The execution test runs every notebook with CI's sizes (``WALKINTENT_NOTEBOOK_SMALL=1``) in a
kernel started from *this* interpreter: a kernel spec written into a temporary
``JUPYTER_PATH`` names ``sys.executable``, so neither a user-level ``python3`` kernel nor the
``python`` on ``PATH`` can change which environment runs them; a first cell, added to the
in-memory copy only, asserts it. Each notebook writes only under the test's temporary folder.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

NOTEBOOKS_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOKS_DIR.glob("*.ipynb"))
EXPECTED = [
    "01_recordings_and_inputs.ipynb",
    "02_train_evaluate_export.ipynb",
    "03_trial_replay.ipynb",
]
KERNEL_NAME = "walkintent-notebook-test"
CELL_TIMEOUT_S = 600

STRIP_HINT = (
    'strip it before committing: python -c "import nbformat as n, sys; p = sys.argv[1]; '
    "nb = n.read(p, 4); [c.update(outputs=[], execution_count=None) for c in nb.cells "
    "if c.cell_type == 'code']; n.write(nb, p)\" NOTEBOOK"
)


def test_the_notebooks_are_there() -> None:
    assert [p.name for p in NOTEBOOKS] == EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_without_outputs(path: Path) -> None:
    nb = json.loads(path.read_text(encoding="utf-8"))  # plain JSON: no Jupyter package needed
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    for index, cell in enumerate(nb["cells"]):
        if cell["cell_type"] != "code":
            continue
        where = f"{path.name}, cell {index}"
        assert cell.get("outputs") == [], f"{where} holds outputs; {STRIP_HINT}"
        assert cell.get("execution_count") is None, f"{where} has an execution count; {STRIP_HINT}"


def _kernel_spec(root: Path) -> Path:
    """A Jupyter data folder whose only kernel runs ipykernel in this interpreter."""
    folder = root / "kernels" / KERNEL_NAME
    folder.mkdir(parents=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "walkintent tests",
        "language": "python",
    }
    (folder / "kernel.json").write_text(json.dumps(spec), encoding="utf-8")
    return root


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_top_to_bottom(
    path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import nbformat
    from nbclient import NotebookClient

    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.setenv("JUPYTER_PATH", str(_kernel_spec(tmp_path / "jupyter")))
    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path / "runtime"))
    monkeypatch.setenv("IPYTHONDIR", str(tmp_path / "ipython"))
    monkeypatch.setenv("WALKINTENT_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("WALKINTENT_NOTEBOOK_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("WALKINTENT_HOME", str(tmp_path / "home"))
    monkeypatch.delenv("WALKINTENT_CACHE", raising=False)

    nb = nbformat.read(path, as_version=4)
    check = (
        "import sys\n"
        f"assert sys.executable == {sys.executable!r}, sys.executable\n"
        f"assert sys.prefix == {sys.prefix!r}, sys.prefix"
    )
    nb.cells.insert(0, nbformat.v4.new_code_cell(check))
    client = NotebookClient(
        nb,
        kernel_name=KERNEL_NAME,
        timeout=CELL_TIMEOUT_S,
        resources={"metadata": {"path": str(work)}},  # the kernel's working directory
    )
    client.execute()  # raises CellExecutionError, with the cell's traceback, on any error

    errors = [
        output
        for cell in nb.cells
        if cell.cell_type == "code"
        for output in cell.outputs
        if output.output_type == "error"
    ]
    assert not errors
    assert not any(work.iterdir()), "a notebook wrote into its working directory"
    assert (tmp_path / "out").is_dir()
