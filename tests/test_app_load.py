"""The app as a user starts it (`python app.py`, what `make run` runs), then a burst of 20 concurrent Estimate requests
at 512x512 against that one app: every response the estimate of its own input, and at most the configured number of
result folders kept. A burst against an app served in this process then checks that no request leaves a tensor
behind, counted in the server's own heap: the resident size of a process does not show that (after a burst it moves
by tens of MiB, either way, with the allocator's arenas and the machine's load). How long the burst takes and the
resident size around it are figures of `benchmarks/bench_app_server.py`."""

from __future__ import annotations

import gc
from pathlib import Path

import pytest
import torch

gr = pytest.importorskip("gradio")
gradio_client = pytest.importorskip("gradio_client")
httpx = pytest.importorskip("httpx")

from app_support import AppProcess, at_once, classic_context, estimate_call, rendered_texture  # noqa: E402

import app as chord_app  # noqa: E402
from chord_pipeline.io.images import load_image  # noqa: E402
from chord_pipeline.loading import classic_estimator  # noqa: E402
from demo.app_shell import launch_kwargs  # noqa: E402
from demo.examples import EXAMPLE_MATERIALS  # noqa: E402

# A subprocess, a browser, a notebook kernel, a load or a whole session: `make test` and CI run it, `make test-fast`
# does not.
pytestmark = pytest.mark.slow

BURST = 20
SIZE = 512
TTL = 900  # nothing expires during the test: the burst must not lose uploads waiting in the queue
MAX_RESULTS = 8


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    process = AppProcess(
        tmp_path_factory.mktemp("load"),
        CHORD_PROCESSING_RESOLUTION="512",
        CHORD_MAX_RESULTS=str(MAX_RESULTS),
        CHORD_RESULT_TTL=str(TTL),
        CHORD_QUEUE_SIZE="32",
    )
    yield process
    process.stop()


def test_the_app_script_starts_the_app_and_prints_its_url(app):
    assert app.url.startswith("http://127.0.0.1:")
    page = httpx.get(app.url, timeout=30)
    assert page.status_code == 200 and "Chord" in page.text


def test_burst_of_concurrent_estimates(app, tmp_path):
    # Five different 512x512 textures, so a mixed-up response would show.
    inputs, expected = [], []
    # What the app runs: the classic estimator through `LoadedEstimator.estimate`, which judges each input's tiling.
    estimator = classic_estimator("the load test", processing_resolution=SIZE)
    for family, seed in EXAMPLE_MATERIALS:
        path = rendered_texture(tmp_path / f"{family}.png", family, SIZE, seed=seed + 10)
        inputs.append(path)
        expected.append(estimator.estimate(load_image(path), {}).basecolor)

    client = gradio_client.Client(app.url, verbose=False)

    def estimate(index: int):
        return estimate_call(client, inputs[index % len(inputs)], SIZE)

    results, _ = at_once(estimate, BURST)

    for index, (note, _, gallery, *_previews, archive, _) in enumerate(results):
        assert "Classic" in note
        basecolor = load_image(gallery[0]["image"])[0]
        assert basecolor.shape[-2:] == (SIZE, SIZE)
        # The response is the estimate of its own input (8-bit PNG round trip).
        torch.testing.assert_close(basecolor, expected[index % len(inputs)], atol=1.01 / 255, rtol=0)
        assert Path(archive).is_file()

    assert estimate(0)[0].startswith("**Estimated material**")  # still answering

    # Temporary files: the app keeps at most MAX_RESULTS result folders (Gradio's copies expire with them after the
    # TTL: see test_app_server.py::test_expired_results_leave_no_files).
    assert len(list((app.workdir / "results").iterdir())) == MAX_RESULTS


def live_tensor_bytes() -> int:
    """The bytes of every tensor storage alive in this process (after a collection), each storage counted once.

    Only plain tensors and parameters with memory: what a request's maps are. Tensors that other tests in this
    worker may leave behind without memory of their own (a compile test's fake or functional tensors, a transform's
    wrappers) have no data pointer to read, and are skipped."""
    gc.collect()
    storages = {}
    for item in gc.get_objects():
        if type(item) not in (torch.Tensor, torch.nn.Parameter) or item.layout != torch.strided or item.is_meta:
            continue
        try:
            storage = item.untyped_storage()
            storages[storage.data_ptr()] = storage.nbytes()
        except (RuntimeError, NotImplementedError):
            continue
    return sum(storages.values())


def test_a_burst_leaves_no_tensor_behind(tmp_path):
    size, burst = 128, 6
    context = classic_context(tmp_path, processing_resolution=size, max_results=MAX_RESULTS, queue_size=32)
    demo = chord_app.create_app(context)
    demo.launch(prevent_thread_lock=True, quiet=True, **launch_kwargs(context))
    try:
        inputs = [
            rendered_texture(tmp_path / f"{family}.png", family, size, seed=seed) for family, seed in EXAMPLE_MATERIALS
        ]
        client = gradio_client.Client(demo.local_url, verbose=False)

        def estimate(index: int):
            return estimate_call(client, inputs[index % len(inputs)], size)

        for index in range(2):  # first use loads the estimator and builds what the app keeps for every request
            estimate(index)
        before = live_tensor_bytes()
        results, _ = at_once(estimate, burst)
        assert all(note.startswith("**Estimated material**") for note, *_ in results)
        grown = live_tensor_bytes() - before
    finally:
        demo.close()
    # One material's five maps at this size are 9 x 128 x 128 float32 values (576 KiB); a request that kept its
    # material, its texture or its previews would leave at least that much, six times over.
    one_material = 9 * size * size * 4
    assert grown < one_material, f"{grown / 2**10:.0f} KiB of tensors stayed alive after {burst} requests"
