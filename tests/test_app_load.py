"""The app as a user starts it (`python app.py`, what `make run` runs), then a burst of 20 concurrent Estimate requests
at 512x512 against that one app: every response the estimate of its own input, and the server's memory back where it
was. How long the burst takes is a figure of `benchmarks/bench_app_server.py`."""

from __future__ import annotations

import gc
import time
from pathlib import Path

import pytest
import torch

gr = pytest.importorskip("gradio")
gradio_client = pytest.importorskip("gradio_client")
psutil = pytest.importorskip("psutil")
httpx = pytest.importorskip("httpx")

from app_support import AppProcess, at_once, estimate_call, rendered_texture  # noqa: E402

from chord_pipeline.io.images import load_image  # noqa: E402
from chord_pipeline.loading import classic_estimator  # noqa: E402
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
    server = psutil.Process(app.process.pid)

    def estimate(index: int):
        return estimate_call(client, inputs[index % len(inputs)], SIZE)

    for index in range(3):  # warm-up: first use loads the estimator and fills the allocator's pools
        estimate(index)
    gc.collect()
    time.sleep(1)
    memory_before = server.memory_info().rss

    results, _ = at_once(estimate, BURST)

    for index, (note, _, gallery, *_previews, archive, _) in enumerate(results):
        assert "Classic" in note
        basecolor = load_image(gallery[0]["image"])[0]
        assert basecolor.shape[-2:] == (SIZE, SIZE)
        # The response is the estimate of its own input (8-bit PNG round trip).
        torch.testing.assert_close(basecolor, expected[index % len(inputs)], atol=1.01 / 255, rtol=0)
        assert Path(archive).is_file()

    # Still answering, and memory back to where it was (no tensors kept per request).
    assert estimate(0)[0].startswith("**Estimated material**")
    time.sleep(1)
    memory_after = server.memory_info().rss
    grown = (memory_after - memory_before) / 2**20
    assert grown < 100, f"server memory grew by {grown:.0f} MiB over the burst"

    # Temporary files: the app keeps at most MAX_RESULTS result folders (Gradio's copies expire with them after the
    # TTL: see test_app_server.py::test_expired_results_leave_no_files).
    assert len(list((app.workdir / "results").iterdir())) == MAX_RESULTS
