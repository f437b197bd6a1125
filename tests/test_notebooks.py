"""The tutorial notebooks (`notebooks/*.ipynb`): executed top to bottom, and committed executed.

Execution goes through `notebooks/execute.py`: a fresh kernel of this interpreter (checked inside the kernel), a
temporary working folder, `HF_HUB_OFFLINE=1`, an empty Hugging Face cache and none of the variables that name local
weights, so the notebooks look for weights as a reader's would, find none and run on their embedded defaults. Any
failing cell fails the test with the cell's source and error. The structural tests read the committed files only
(plain JSON), so they also run where the `notebooks` extra (nbclient, ipykernel) is not installed.
"""

from __future__ import annotations

import base64
import importlib.util
import io
import json
import re
import sys
from pathlib import Path

import pytest
from PIL import Image

# A subprocess, a browser, a notebook kernel, a load or a whole session: `make test` and CI run it, `make test-fast`
# does not.
pytestmark = pytest.mark.slow

REPO_ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = REPO_ROOT / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
# The tutorials of issue 6; 05_training comes with the training work and is picked up by the glob.
TUTORIALS = (
    "01_estimate_and_export",
    "02_text_to_material",
    "03_control_signals",
    "04_procedural_and_evaluation",
)
# What each tutorial must say in its outputs when it runs without weights: which fallback it is on.
FALLBACK_LABELS = {
    "01_estimate_and_export": ("classic estimator (embedded default",),
    "02_text_to_material": ("classic estimator (embedded default", "random-weight plumbing demo"),
    "03_control_signals": ("classic estimator (embedded default", "random-weight plumbing demo"),
    "04_procedural_and_evaluation": ("classic (embedded default",),
}
REAL_WEIGHTS_LABEL = "Chord v1 (published weights)"
MAX_NOTEBOOK_BYTES = 1_500_000
MAX_IMAGE_SIDE, MAX_IMAGE_HEIGHT = 1100, 320
CELL_TIMEOUT = 300  # seconds, generous: the test machine is shared
REAL_WEIGHTS_CELL_TIMEOUT = 3600  # the real models may run on a CPU
LINK = re.compile(r"\]\(([^)#\s]+\.ipynb)\)")


def _read(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def _source(cell: dict) -> str:
    source = cell.get("source", "")
    return "".join(source) if isinstance(source, list) else source


def _text_outputs(notebook: dict) -> str:
    """Everything the code cells printed or displayed as text, joined."""
    parts = []
    for cell in notebook["cells"]:
        for output in cell.get("outputs", []):
            if output.get("output_type") == "stream":
                parts.append(_source({"source": output.get("text", "")}))
            for key in ("text/plain", "text/markdown"):
                value = output.get("data", {}).get(key)
                if value is not None:
                    parts.append(_source({"source": value}))
    return "\n".join(parts)


def _images(notebook: dict) -> list[Image.Image]:
    images = []
    for cell in notebook["cells"]:
        for output in cell.get("outputs", []):
            data = output.get("data", {}).get("image/png")
            if data is not None:
                images.append(Image.open(io.BytesIO(base64.b64decode(_source({"source": data})))))
    return images


def _code_cells(notebook: dict) -> list[dict]:
    return [cell for cell in notebook["cells"] if cell["cell_type"] == "code"]


def _problems(name: str, notebook: dict) -> list[str]:
    """What is wrong with an executed notebook: error outputs, tracebacks, missing or out-of-order execution."""
    problems = []
    for index, cell in enumerate(notebook["cells"]):
        for output in cell.get("outputs", []):
            if output.get("output_type") == "error":
                problems.append(f"cell {index} holds an error output ({output.get('ename')}: {output.get('evalue')})")
            if output.get("output_type") == "stream" and "Traceback" in _source({"source": output.get("text", "")}):
                problems.append(f"cell {index} printed a traceback")
    counts = [cell.get("execution_count") for cell in _code_cells(notebook)]
    if counts != list(range(1, len(counts) + 1)):
        problems.append(f"execution counts are {counts}, not 1..{len(counts)} in order (run notebooks/execute.py)")
    if not any(cell.get("outputs") for cell in _code_cells(notebook)):
        problems.append("no cell has an output")
    return [f"{name}: {problem}" for problem in problems]


# --- The committed notebooks ----------------------------------------------------------------------------------------


def test_the_tutorials_are_there():
    assert [path.stem for path in NOTEBOOKS if path.stem in TUTORIALS] == list(TUTORIALS)
    assert all(re.fullmatch(r"\d\d_[a-z0-9_]+", path.stem) for path in NOTEBOOKS), [p.name for p in NOTEBOOKS]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda path: path.stem)
def test_notebook_is_a_tutorial(path):
    notebook = _read(path)
    cells = notebook["cells"]
    first, last = cells[0], cells[-1]
    assert first["cell_type"] == "markdown" and _source(first).startswith("# "), "the first cell is the title"
    overview = _source(first).lower()
    assert "## overview" in overview and "what you will learn" in overview and "prerequisites" in overview
    assert last["cell_type"] == "markdown" and _source(last).lstrip().lower().startswith("## see also")
    assert any(cell["cell_type"] == "markdown" and _source(cell).startswith("## Setup") for cell in cells)
    for target in LINK.findall("\n".join(_source(cell) for cell in cells if cell["cell_type"] == "markdown")):
        assert (path.parent / target).is_file(), f"{path.name} links to {target}, which does not exist"
    sources = "\n".join(_source(cell) for cell in cells)
    assert "shared/" not in sources, "notebooks must not depend on the project's shared folder"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda path: path.stem)
def test_notebook_is_stored_executed_and_small(path):
    notebook = _read(path)
    assert not _problems(path.name, notebook)
    assert path.stat().st_size < MAX_NOTEBOOK_BYTES, f"{path.name} is {path.stat().st_size / 1e6:.2f} MB"
    images = _images(notebook)
    if path.stem in TUTORIALS:
        assert images, f"{path.name} shows no image"
    for image in images:
        assert image.format == "PNG"
        assert max(image.size) <= MAX_IMAGE_SIDE and image.height <= MAX_IMAGE_HEIGHT, image.size
    text = _text_outputs(notebook)
    # Outputs come from a temporary folder: no path of the machine that ran them belongs in the repository.
    for leak in (str(REPO_ROOT), "/tmp/", str(Path.home()) + "/"):
        assert leak not in text, f"{path.name} outputs contain {leak!r}"
    for label in FALLBACK_LABELS.get(path.stem, ()):
        assert label in text, f"{path.name}'s stored outputs do not say {label!r}"


# --- Running them ---------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def runner():
    """`notebooks/execute.py` as a module (needs the `notebooks` extra, absent from the transformers-4 venv)."""
    pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    spec = importlib.util.spec_from_file_location("chord_notebooks_execute", NOTEBOOK_DIR / "execute.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is made
    spec.loader.exec_module(module)
    return module


def _listing() -> set[str]:
    return {path.name for path in REPO_ROOT.iterdir()} | {f"notebooks/{path.name}" for path in NOTEBOOK_DIR.iterdir()}


def _run(runner, path: Path, workdir: Path, cell_timeout: int = CELL_TIMEOUT, **kwargs) -> dict:
    before = _listing()
    try:
        result = runner.execute_notebook(path, cell_timeout=cell_timeout, workdir=workdir, **kwargs)
    except runner.NotebookExecutionError as error:
        pytest.fail(str(error), pytrace=False)
    assert _listing() == before, "running a notebook wrote next to it or into the repository"
    return json.loads(runner.nbformat.writes(result.notebook))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda path: path.stem)
def test_notebook_runs_top_to_bottom(path, runner, tmp_path):
    notebook = _run(runner, path, tmp_path)
    assert not _problems(path.name, notebook)
    assert all(cell.get("execution_count") for cell in _code_cells(notebook)), "a code cell did not run"
    text = _text_outputs(notebook)
    for label in FALLBACK_LABELS.get(path.stem, ()):
        assert label in text, f"{path.name} does not say {label!r} when it runs without weights"
    assert REAL_WEIGHTS_LABEL not in text


def test_a_failing_cell_fails_with_its_source(runner, tmp_path):
    notebook = runner.nbformat.v4.new_notebook(
        cells=[
            runner.nbformat.v4.new_markdown_cell("# A broken notebook"),
            runner.nbformat.v4.new_code_cell("import sys\nprint(sys.executable)"),
            runner.nbformat.v4.new_code_cell("value = 1\nraise RuntimeError(f'broken on purpose {value}')"),
            runner.nbformat.v4.new_code_cell("print('never runs')"),
        ]
    )
    path = tmp_path / "broken.ipynb"
    runner.nbformat.write(notebook, path)
    with pytest.raises(runner.NotebookExecutionError) as error:
        runner.execute_notebook(path, cell_timeout=60, workdir=tmp_path)
    message = str(error.value)
    assert "broken.ipynb: cell 2" in message
    assert "raise RuntimeError(f'broken on purpose {value}')" in message  # the cell's source
    assert "RuntimeError: broken on purpose 1" in message  # and its error


def _chord_weights_here() -> bool:
    import os

    from chord_pipeline.models.configs import CHORD_CHECKPOINT_FILENAME, CHORD_HUB_REPO

    named = os.environ.get("CHORD_CHECKPOINT")
    if named:
        return Path(named).expanduser().is_file()
    from huggingface_hub import try_to_load_from_cache

    return isinstance(try_to_load_from_cache(CHORD_HUB_REPO, CHORD_CHECKPOINT_FILENAME), str)


@pytest.mark.weights
@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if p.stem in TUTORIALS], ids=lambda path: path.stem)
def test_notebook_uses_the_real_weights_when_present(path, runner, tmp_path):
    if not _chord_weights_here():
        pytest.skip("the Chord v1 weights are not on this machine (hub cache or CHORD_CHECKPOINT)")
    notebook = _run(runner, path, tmp_path, cell_timeout=REAL_WEIGHTS_CELL_TIMEOUT, local_weights=True)
    assert not _problems(path.name, notebook)
    assert REAL_WEIGHTS_LABEL in _text_outputs(notebook)
