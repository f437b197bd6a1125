"""A real browser on the app: Debian's headless Chromium, driven by Playwright's Python package.

The set-up (`.ci/run`, or `make browser-deps`) installs the system `chromium` package; Playwright's own browser
download is never used (`executable_path` points at the system browser). Without Chromium the test skips with the
reason on a user's machine, and fails on CI (`CI` set).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

pytest.importorskip("gradio")
sync_api = pytest.importorskip("playwright.sync_api")

from app_support import AppProcess  # noqa: E402

from chord_pipeline.data.rendering import render_training_image  # noqa: E402
from chord_pipeline.io.images import save_image  # noqa: E402
from chord_pipeline.physics.render import Lights  # noqa: E402
from chord_pipeline.procedural import generate_material  # noqa: E402

CHROMIUM_CANDIDATES = ("chromium", "chromium-browser")
# As root, and on a machine whose network is closed: no sandbox, no GPU, no background connections.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _chromium() -> str:
    for name in (os.environ.get("CHROMIUM_PATH"), *CHROMIUM_CANDIDATES):
        path = name and shutil.which(name)
        if path:
            return path
    message = "Debian's chromium is not installed (run `make browser-deps`, or set CHROMIUM_PATH)"
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        pytest.fail(message + " - CI is set, so this is an error, not a skip")
    pytest.skip(message)


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    process = AppProcess(tmp_path_factory.mktemp("browser"), CHORD_PROCESSING_RESOLUTION="256")
    yield process
    process.stop()


def test_estimate_tab_in_a_browser(app, tmp_path):
    executable = _chromium()
    material = generate_material("cobblestones", 256, seed=3)
    texture = save_image(tmp_path / "cobblestones.png", render_training_image(material, Lights.directional())[0][0])
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=executable,
            headless=True,
            args=CHROMIUM_ARGS,  # a fresh, empty profile
        )
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(app.url, wait_until="domcontentloaded", timeout=120_000)
            page.get_by_role("tab", name="Estimate").click()
            page.locator("#estimate-input input[type=file]").set_input_files(str(texture))
            page.locator("#estimate-input img").first.wait_for(timeout=60_000)  # the upload is shown
            page.locator("#estimate-run").click()
            maps = page.locator("#estimate-maps img")
            maps.nth(4).wait_for(timeout=180_000)
            page.screenshot(path=str(tmp_path / "estimate.png"), full_page=True)
            assert maps.count() >= 5
            captions = page.locator("#estimate-maps").inner_text()
            for caption in ("Base colour", "Normal", "Height", "Roughness", "Metalness"):
                assert caption in captions
            download = page.locator("#estimate-zip a[href*='.zip']").first
            download.wait_for(timeout=60_000)
            with page.expect_download() as event:
                download.click()
            saved = tmp_path / "download.zip"
            event.value.save_as(saved)
            assert saved.read_bytes()[:2] == b"PK"  # a zip archive
            assert "Classic estimator, the offline default" in page.locator("body").inner_text()
            # The relight control re-renders the previews (an event the page calls, not the public API).
            relit = page.locator("#estimate-relit img")
            before = relit.get_attribute("src")
            page.locator("#estimate-light").get_by_text("point").click()
            page.wait_for_function(
                "before => document.querySelector('#estimate-relit img').getAttribute('src') !== before",
                arg=before,
                timeout=60_000,
            )
            assert "point" in relit.get_attribute("src")
            # The preview shape makes that mesh's .glb, offered with the single maps.
            page.locator("#estimate-shape").get_by_text("plane").click()
            page.wait_for_function(
                "() => document.querySelector('#estimate-files').innerText.includes('plane')", timeout=60_000
            )
        finally:
            browser.close()
    assert Path(tmp_path / "estimate.png").is_file()
