"""`chord_pipeline.loading.LoadedEstimator` across threads: an input that does not tile is estimated with another
padding for that call only (a per-call argument, nothing switched on the shared Chord pipeline), so calls from two
threads (the app with `CHORD_CONCURRENCY` > 1) each run with their own padding, at once. A tiny random Chord
pipeline on the CPU."""

from __future__ import annotations

import ast
import dataclasses
import threading
import time
from pathlib import Path

import pytest
import torch
from chord_support import tiny_chord

from chord_pipeline.loading import LoadedEstimator, estimation_options
from chord_pipeline.models.seamless import get_conv_padding
from chord_pipeline.pipelines.chord import ChordPipeline

pytestmark = pytest.mark.usefixtures("one_thread")
SIZE = 16
REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def estimator() -> LoadedEstimator:
    """A seamless tiny Chord pipeline (random weights, total stride 4) as `load_estimator` would wrap it."""
    pipe = tiny_chord("seamless")
    settings = {
        "processing_resolution": SIZE,
        "padding": "seamless",
        "tiled": False,
        "dtype": "float32",
        "device": "cpu",
        "grid_search_view": "perspective",
    }
    return LoadedEstimator(
        pipe=pipe,
        name="chord",
        why=None,
        model={"name": "chord"},
        settings=settings,
        size_multiple=pipe.size_multiple,
        tileable=True,
        options=estimation_options(ambient_occlusion_strength=0.0),
    )


def maps_of(material) -> torch.Tensor:
    return torch.cat([material.basecolor, material.normal, material.roughness, material.metalness])


def test_a_periodic_and_a_non_periodic_call_on_two_threads_each_keep_their_padding(
    estimator: LoadedEstimator, monkeypatch: pytest.MonkeyPatch
) -> None:
    image = torch.rand(1, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(0))
    alone_periodic = maps_of(estimator.estimate(image, {}, tileable=True))
    alone_flat = maps_of(estimator.estimate(image, {}, tileable=False))
    assert (alone_periodic - alone_flat).abs().max() > 1e-3  # the two paddings give different maps
    # The app's per-request copy: `dataclasses.replace` keeps the pipe.
    periodic_copy = dataclasses.replace(estimator, settings={**estimator.settings})
    assert periodic_copy.pipe is estimator.pipe
    modules_before = {name: get_conv_padding(getattr(estimator.pipe, name)) for name in ("unet", "vae")}

    # Force the overlap: the non-periodic call, inside its padding, waits until the periodic thread has started its
    # own call and then dawdles, so the two chains run at the same time on the same networks.
    flat_inside, periodic_started = threading.Event(), threading.Event()
    real_run = ChordPipeline._run_whole

    def overlapping_run(self, *args, **kwargs):
        if not args[-1]:  # `periodic`
            flat_inside.set()
            periodic_started.wait(10)
            time.sleep(0.2)
        return real_run(self, *args, **kwargs)

    monkeypatch.setattr(ChordPipeline, "_run_whole", overlapping_run)
    results: dict[str, torch.Tensor] = {}
    errors: list[BaseException] = []

    def run(name: str, job) -> None:
        try:
            results[name] = maps_of(job())
        except BaseException as error:  # reported by the main thread
            errors.append(error)

    def periodic_job():
        flat_inside.wait(10)
        periodic_started.set()
        return periodic_copy.estimate(image, {}, tileable=True)

    threads = [
        threading.Thread(target=run, args=("flat", lambda: estimator.estimate(image, {}, tileable=False))),
        threading.Thread(target=run, args=("periodic", periodic_job)),
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(60)
    assert not errors and flat_inside.is_set() and periodic_started.is_set()
    torch.testing.assert_close(results["periodic"], alone_periodic, atol=1e-5, rtol=0)
    torch.testing.assert_close(results["flat"], alone_flat, atol=1e-5, rtol=0)
    assert estimator.pipe.config.padding == "seamless"  # restored
    # Nothing was switched on the shared networks.
    assert {name: get_conv_padding(getattr(estimator.pipe, name)) for name in ("unet", "vae")} == modules_before


# ------------------------------------------------------------------------------------------ what an estimate imports


def module_level_imports(path: Path, module: str) -> set[str]:
    """The modules `module` (the file at `path`) imports when it is imported: its top-level imports, those in class
    bodies, `try` and `if` blocks included; not those inside functions or under `if TYPE_CHECKING:`."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()

    def visit(nodes: list[ast.stmt]) -> None:
        for node in nodes:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                visit(node.orelse)
                continue
            if isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                found.add(target)
                found.update(f"{target}.{alias.name}" for alias in node.names)  # kept below when a module
            for field in ("body", "orelse", "finalbody", "handlers"):
                visit(getattr(node, field, []))

    visit(ast.parse(path.read_text(encoding="utf-8")).body)
    return found


def package_file(module: str) -> Path | None:
    path = REPO_ROOT.joinpath(*module.split("."))
    for candidate in (path / "__init__.py", path.with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


@pytest.mark.parametrize(
    ("root", "reached"),
    [
        ("chord_pipeline.loading", "chord_pipeline.pipelines.classic.estimator"),
        ("chord_pipeline.cli", "chord_pipeline.cli.estimate"),
        ("chord_pipeline.cli.writing", "chord_pipeline.materials.export"),
    ],
)
def test_estimating_with_the_classic_estimator_imports_neither_diffusers_nor_transformers(
    root: str, reached: str
) -> None:
    """What `chord estimate --estimator classic` (or `auto` without weights) imports, read from the sources: no
    chain of import-time imports from these modules reaches diffusers or transformers (seconds at start-up), only
    the Chord and SDXL loaders import them, when called."""
    chains: dict[str, list[str]] = {}
    pending = [[root]]
    while pending:
        chain = pending.pop()
        parts = chain[-1].split(".")
        for prefix in (".".join(parts[: index + 1]) for index in range(len(parts))):  # its packages run first
            path = package_file(prefix)
            if path is None or prefix in chains:
                continue
            chains[prefix] = chain
            for target in module_level_imports(path, prefix):
                if target.split(".")[0] in ("diffusers", "transformers"):
                    raise AssertionError(f"{' -> '.join(chain)} ({prefix}) imports {target} at import time")
                if target.startswith("chord_pipeline") and package_file(target) is not None:
                    pending.append([*chain, target])
    assert reached in chains  # the walk followed the imports


def test_the_apps_cancel_stops_a_running_chord_estimate(estimator: LoadedEstimator) -> None:
    """The app passes its cancellation token's chain callback: Cancel during the chain stops the estimate after the
    current step (without the callback it could only stop between jobs)."""
    pytest.importorskip("gradio")
    from demo.context import Cancelled, CancelToken

    token, steps = CancelToken(), []

    def cancel_during_the_first_step(pipe, step, target, tensors):
        steps.append(target)
        token.cancel()
        return token.chain_callback()(pipe, step, target, tensors)

    image = torch.rand(1, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(1))
    with pytest.raises(Cancelled):
        estimator.estimate(image, {}, callback_on_step_end=cancel_during_the_first_step)
    assert steps == ["basecolor"]
    assert not estimator.pipe.interrupt and estimator.estimate(image, {}).size == (SIZE, SIZE)
