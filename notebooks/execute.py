"""Runs the tutorial notebooks top to bottom, and stores them executed in place.

    python notebooks/execute.py                  # every notebooks/*.ipynb, saved with its outputs
    python notebooks/execute.py notebooks/02_text_to_material.ipynb
    python notebooks/execute.py --check          # run them, save nothing
    python notebooks/execute.py --local-weights  # with the weights of this machine (hub cache, CHORD_* paths)

Each notebook runs in a fresh IPython kernel of *this* interpreter (`sys.executable`, checked inside the kernel), in
an empty temporary folder (so nothing is written next to the notebooks), with `HF_HUB_OFFLINE=1`. By default the
kernel also gets an empty Hugging Face cache (`HF_HOME` in the temporary folder) and none of the variables that
name local weights (`CHORD_CHECKPOINT`, `CHORD_SDXL_MODEL`, `CHORD_CONTROLNET`, `CHORD_TEXTURE`): the notebooks
then look for weights as a reader's would (`CHORD_NOTEBOOK_WEIGHTS=auto`), find none, and run on their embedded
defaults (the classic estimator, procedural materials, tiny random SDXL components), the same on every machine.
That is how the stored outputs are made and what `tests/test_notebooks.py` runs. A cell that fails stops the run
with the notebook's name, the cell's number and source, and the error.

Needs the `notebooks` extra (nbclient, nbformat, ipykernel).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import nbformat
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import AsyncKernelManager
from jupyter_core.utils import run_sync
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

NOTEBOOK_DIR = Path(__file__).resolve().parent
KERNEL_NAME = "chord-pipeline-notebooks"
# What a reader's Jupyter should pick when opening a stored notebook (not the temporary spec used to run it).
STORED_KERNELSPEC = {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}
STORED_LANGUAGE_INFO = {
    "name": "python",
    "codemirror_mode": {"name": "ipython", "version": 3},
    "file_extension": ".py",
    "mimetype": "text/x-python",
    "nbconvert_exporter": "python",
    "pygments_lexer": "ipython3",
}
WEIGHT_CHOICES = ("none", "auto", "download")
# Variables through which a reader points the notebooks at local weights or their own texture.
LOCAL_MODEL_VARIABLES = ("CHORD_CHECKPOINT", "CHORD_SDXL_MODEL", "CHORD_CONTROLNET", "CHORD_TEXTURE")
_HUB_CACHE_VARIABLES = ("HF_HOME", "HF_HUB_CACHE", "HUGGINGFACE_HUB_CACHE")
DEFAULT_CELL_TIMEOUT = 300
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
_RULE = "-" * 18


class NotebookExecutionError(RuntimeError):
    """A notebook cell failed (or timed out, or the kernel died); the message names the cell and shows its source."""


@dataclass
class ExecutionResult:
    path: Path
    notebook: nbformat.NotebookNode
    seconds: float


def notebook_paths(folder: Path = NOTEBOOK_DIR) -> list[Path]:
    """The tutorial notebooks of `folder`, in their numeric order."""
    return sorted(folder.glob("*.ipynb"))


def notebook_environment(
    weights: str = "auto", offline: bool = True, empty_hub_home: str | os.PathLike | None = None
) -> dict[str, str]:
    """The kernel's environment: this process's, with the notebooks' weights choice and the hub switches.

    Args:
        weights: `CHORD_NOTEBOOK_WEIGHTS`: `"auto"` (weights already on the machine), `"none"`, `"download"`.
        offline: Set `HF_HUB_OFFLINE=1`.
        empty_hub_home: When given, `HF_HOME` points there (an empty cache) and `LOCAL_MODEL_VARIABLES` are removed,
            so no local weights are found.
    """
    if weights not in WEIGHT_CHOICES:
        raise ValueError(f"`weights` must be one of {WEIGHT_CHOICES}, got {weights!r}.")
    env = dict(os.environ)
    env["CHORD_NOTEBOOK_WEIGHTS"] = weights
    if offline:
        env["HF_HUB_OFFLINE"] = "1"
    if empty_hub_home is not None:
        for name in (*LOCAL_MODEL_VARIABLES, *_HUB_CACHE_VARIABLES):
            env.pop(name, None)
        env["HF_HOME"] = str(empty_hub_home)
    return env


def _kernel_manager(spec_root: Path) -> AsyncKernelManager:
    """A kernel manager whose only kernel spec launches `sys.executable -m ipykernel_launcher`."""
    from ipykernel.kernelspec import write_kernel_spec

    write_kernel_spec(spec_root / KERNEL_NAME, overrides={"display_name": "chord_pipeline notebooks"})
    specs = KernelSpecManager(kernel_dirs=[str(spec_root)], ensure_native_kernel=False)
    if os.name != "posix":  # no IPC sockets on Windows: TCP on localhost
        return AsyncKernelManager(kernel_name=KERNEL_NAME, kernel_spec_manager=specs)
    # IPC sockets in the scratch folder rather than TCP ports on localhost.
    return AsyncKernelManager(
        kernel_name=KERNEL_NAME, kernel_spec_manager=specs, transport="ipc", ip=str(spec_root / "kernel-ipc")
    )


def _plain(text: str) -> str:
    return _ANSI.sub("", text)


def _failure(path: Path, index: int, cell: nbformat.NotebookNode, error: BaseException) -> NotebookExecutionError:
    details = _plain(str(error)).strip()
    # nbclient's message is "An error occurred while executing the following cell:", a rule, the source, a rule,
    # then the traceback: keep the traceback, the source is shown once below.
    if isinstance(error, CellExecutionError) and details.count(_RULE) >= 2:
        details = details.split(_RULE, 2)[2].strip()
    source = "\n".join(f"    {line}" for line in cell.source.splitlines())
    return NotebookExecutionError(
        f"{path.name}: cell {index} ({type(error).__name__}) failed.\n--- cell source ---\n{source}\n--- error ---\n"
        f"{details}"
    )


def execute_notebook(
    path: str | os.PathLike,
    local_weights: bool = False,
    weights: str = "auto",
    offline: bool = True,
    cell_timeout: int = DEFAULT_CELL_TIMEOUT,
    workdir: str | os.PathLike | None = None,
) -> ExecutionResult:
    """Executes one notebook in a fresh kernel of this interpreter; returns it with its outputs (not saved).

    Args:
        path: The `.ipynb` file.
        local_weights: Let the notebook find this machine's weights (its hub cache and `LOCAL_MODEL_VARIABLES`);
            by default it sees an empty cache and runs on its embedded defaults.
        weights: `CHORD_NOTEBOOK_WEIGHTS` for the kernel (see `notebook_environment`).
        offline: Set `HF_HUB_OFFLINE=1` for the kernel.
        cell_timeout: Seconds one cell may take.
        workdir: The kernel's working folder (default: a new temporary folder, removed afterwards).

    Raises:
        NotebookExecutionError: naming the failing cell, with its source and the error.
    """
    path = Path(path)
    notebook = nbformat.read(path, as_version=4)
    with tempfile.TemporaryDirectory(prefix="chord_notebook_") as scratch:
        scratch = Path(scratch)
        env = notebook_environment(weights, offline, empty_hub_home=None if local_weights else scratch / "hf_home")
        cwd = Path(workdir) if workdir is not None else scratch / "work"
        cwd.mkdir(parents=True, exist_ok=True)
        client = NotebookClient(
            notebook,
            km=_kernel_manager(scratch / "kernels"),
            timeout=cell_timeout,
            record_timing=False,
            allow_errors=False,
            resources={"metadata": {"path": str(cwd)}},
        )
        start = time.perf_counter()
        with client.setup_kernel(cwd=str(cwd), env=env, cleanup_kc=True):  # shut the kernel down after
            _check_kernel_interpreter(client, path)
            for index, cell in enumerate(notebook.cells):
                if cell.cell_type != "code":
                    continue
                try:
                    client.execute_cell(cell, index)
                except (CellExecutionError, CellTimeoutError, DeadKernelError) as error:
                    raise _failure(path, index, cell, error) from None
                _merge_streams(cell)
        seconds = time.perf_counter() - start
    notebook.metadata["kernelspec"] = dict(STORED_KERNELSPEC)
    notebook.metadata["language_info"] = dict(STORED_LANGUAGE_INFO)
    return ExecutionResult(path=path, notebook=notebook, seconds=seconds)


def _check_kernel_interpreter(client: NotebookClient, path: Path) -> None:
    """Asks the kernel for its `sys.executable` (outside the history, so execution counts start at 1)."""
    printed: list[str] = []

    def collect(message: dict) -> None:
        if message["msg_type"] == "stream" and message["content"]["name"] == "stdout":
            printed.append(message["content"]["text"])

    code = "import sys\nprint(sys.executable, end='')"
    run_sync(client.kc.execute_interactive)(code, store_history=False, output_hook=collect, timeout=60)
    executable = "".join(printed)
    if os.path.realpath(executable) != os.path.realpath(sys.executable):
        raise NotebookExecutionError(
            f"{path.name}: the kernel runs {executable!r}, not this interpreter {sys.executable!r}."
        )


def _merge_streams(cell: nbformat.NotebookNode) -> None:
    """Joins consecutive stream outputs of the same name (one block of printed text per run of prints)."""
    merged: list[nbformat.NotebookNode] = []
    for output in cell.get("outputs", []):
        previous = merged[-1] if merged else None
        if (
            output.output_type == "stream"
            and previous is not None
            and previous.output_type == "stream"
            and previous.name == output.name
        ):
            previous.text += output.text
        else:
            merged.append(output)
    cell.outputs = merged


def save_executed(result: ExecutionResult) -> None:
    """Writes the executed notebook over its file (atomically)."""
    tmp = result.path.with_name(f".{result.path.name}.tmp")
    nbformat.write(result.notebook, tmp)
    os.replace(tmp, result.path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("notebooks", nargs="*", type=Path, help="notebooks to run (default: notebooks/*.ipynb)")
    parser.add_argument("--check", action="store_true", help="run them without saving")
    parser.add_argument(
        "--local-weights", action="store_true", help="let the notebooks use this machine's weights (hub cache)"
    )
    parser.add_argument("--timeout", type=int, default=DEFAULT_CELL_TIMEOUT, help="seconds per cell (default: 300)")
    args = parser.parse_args(argv)
    paths = args.notebooks or notebook_paths()
    if not paths:
        print(f"no notebooks in {NOTEBOOK_DIR}", file=sys.stderr)
        return 1
    for path in paths:
        try:
            result = execute_notebook(path, local_weights=args.local_weights, cell_timeout=args.timeout)
        except NotebookExecutionError as error:
            print(error, file=sys.stderr)
            return 1
        if not args.check:
            save_executed(result)
        action = "checked" if args.check else f"saved ({path.stat().st_size / 1e6:.2f} MB)"
        print(f"{path.name}: {result.seconds:.1f} s, {action}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
