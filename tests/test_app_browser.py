"""The app as a user starts it (`python app.py`, what `make run` runs) on a machine whose firewall blocks the hub
(`HF_ENDPOINT` at a closed local port, no `HF_HUB_OFFLINE`, every setting at its default): called through
`gradio_client` as a user's script would, and in a real browser (Debian's headless Chromium, driven by Playwright's
Python package). How long the first estimate takes there is a figure of `benchmarks/bench_app_server.py`.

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

from app_support import firewalled_app, rendered_texture  # noqa: E402

from chord_pipeline.io.images import save_image  # noqa: E402

# A subprocess, a browser, a notebook kernel, a load or a whole session: `make test` and CI run it, `make test-fast`
# does not.
pytestmark = pytest.mark.slow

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
    process = firewalled_app(tmp_path_factory.mktemp("browser"))
    yield process
    process.stop()


def test_every_tab_answers_with_the_hub_unreachable(app, tmp_path):
    """Only the inputs a user gives (an image, a prompt), every other parameter at its default: each endpoint
    returns a material, from the backend the app preselected because the hub does not answer."""
    gradio_client = pytest.importorskip("gradio_client")
    client = gradio_client.Client(app.url, verbose=False)
    image = gradio_client.handle_file(str(rendered_texture(tmp_path / "cobblestones.png", "cobblestones", 512)))
    note = client.predict(image=image, api_name="/estimate")[0]
    assert "Classic estimator, the offline default" in note and "did not answer" in note
    note, _, gallery = client.predict(prompt="mossy cobblestones", api_name="/text_to_material")[:3]
    assert "procedural" in note.lower() and len(gallery) >= 5
    note, _, gallery = client.predict(reference=image, api_name="/image_to_material")[:3]
    assert note.startswith("**Offline: the reference as a material**") and len(gallery) >= 5
    note, _, gallery = client.predict(source=image, prompt="carved stone", api_name="/structure_to_material")[:3]
    assert note.startswith("**Offline: a material from the edges map**") and len(gallery) >= 5
    log = "".join(app.lines)
    assert "Retrying" not in log and "Traceback" not in log, log[-3000:]


def preview_seam(page, element: str) -> float:
    """The worst inner-border seam score of the 3x3 tiled preview image shown in `element`."""
    import io

    import numpy as np
    import torch
    from PIL import Image

    from chord_pipeline.materials.preview import inner_seam_score

    source = page.locator(f"{element} img").get_attribute("src")
    image = np.asarray(Image.open(io.BytesIO(page.request.get(source).body())).convert("RGB"), dtype=np.float32)
    return inner_seam_score(torch.from_numpy(image / 255).permute(2, 0, 1)[None], repeats=3).item()


def wait_for_new_src(page, element: str, before: str | None) -> str:
    page.wait_for_function(
        "([element, before]) => document.querySelector(element + ' img')?.getAttribute('src') !== before",
        arg=[element, before],
        timeout=60_000,
    )
    return page.locator(f"{element} img").get_attribute("src")


def test_estimate_tab_in_a_browser(app, tmp_path):
    import torch

    executable = _chromium()
    texture = rendered_texture(tmp_path / "cobblestones.png", "cobblestones", 256)
    one_pixel = save_image(tmp_path / "one_pixel.png", torch.rand(3, 1, 1))
    large = torch.nn.functional.interpolate(torch.rand(1, 3, 64, 64), size=(2048, 2048), mode="bilinear")[0]
    large = save_image(tmp_path / "large.png", large)  # takes the classic estimator seconds: time to cancel it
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
            upload = page.locator("#estimate-input input[type=file]")
            # An upload the app cannot use is refused at once, by its name, without the server's upload path.
            upload.set_input_files(str(one_pixel))
            toast = page.get_by_text("the image is 1x1 pixels").first
            toast.wait_for(timeout=60_000)
            message = toast.inner_text()
            assert "Texture" in message and "one_pixel" not in message and str(app.gradio_dir) not in message
            assert "/" not in message.replace("a side", "")
            upload.set_input_files(str(texture))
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
            # The tiled preview of a material that tiles shows no seam between its tiles.
            assert preview_seam(page, "#estimate-tiled") < 1.5
            # Typing a light azimuth and pressing Enter relights (an event the page calls, not the public API).
            before = page.locator("#estimate-relit img").get_attribute("src")
            azimuth = page.locator("#estimate-azimuth input[type=number]")
            azimuth.fill("45")
            azimuth.press("Enter")
            assert "_45_45" in wait_for_new_src(page, "#estimate-relit", before)
            # A point light over the tiled material: one light over the whole floor, still no seam at the borders.
            before = page.locator("#estimate-tiled img").get_attribute("src")
            page.locator("#estimate-light").get_by_text("point").click()
            assert "point" in wait_for_new_src(page, "#estimate-tiled", before)
            assert preview_seam(page, "#estimate-tiled") < 1.5
            # The preview shape makes that mesh's .glb, offered with the single maps.
            page.locator("#estimate-shape").get_by_text("plane").click()
            page.wait_for_function(
                "() => document.querySelector('#estimate-files').innerText.includes('plane')", timeout=60_000
            )
            # Cancel during a running job says what it stopped.
            upload.set_input_files(str(large))
            page.wait_for_function(
                "() => document.querySelector('#estimate-input img')?.src.includes('large')", timeout=60_000
            )
            page.locator("#estimate-run").click()
            page.get_by_text("Estimating the material").first.wait_for(timeout=60_000)
            page.locator("#estimate-cancel").click()
            page.get_by_text("Cancelled the estimate after").first.wait_for(timeout=60_000)
            # The message stays once the stopped run has ended (the failure handler of a cancelled event shows what
            # Cancel said, not "the last run failed"), and the earlier result stays on screen.
            page.wait_for_function(
                "() => !document.querySelector('#estimate-cancel')?.closest('.gradio-container')"
                "?.querySelector('.progress-text')",
                timeout=120_000,
            )
            page.wait_for_timeout(3_000)  # time for a late handler to overwrite it (none may)
            body = page.locator("body").inner_text()
            assert "Cancelled the estimate after" in body and "The last run failed" not in body
            assert page.locator("#estimate-maps img").count() >= 5
        finally:
            browser.close()
    assert Path(tmp_path / "estimate.png").is_file()


def _zip_entries(path: Path) -> dict[str, int]:
    import zipfile

    with zipfile.ZipFile(path) as bundle:
        return {info.filename: info.CRC for info in bundle.infolist()}


def _download(page, element: str, target: Path) -> Path:
    link = page.locator(f"{element} a[href*='.zip']").first
    link.wait_for(timeout=60_000)
    with page.expect_download() as event:
        link.click()
    event.value.save_as(target)
    return target


def test_steering_a_material_and_honest_runs_in_a_browser(app, tmp_path):
    """Issue 22 in the page: the adjust panel changes the relit preview and the downloaded zip; a failed run keeps
    the earlier result with its message and no error on the outputs; Text and Edit offline say what they cannot
    paint; Edit refuses a text file, a 1x1 image and a file over the upload limit at once, with a message."""
    import torch

    executable = _chromium()
    texture = rendered_texture(tmp_path / "planks.png", "wood_planks", 256)
    one_pixel = save_image(tmp_path / "dot.png", torch.rand(3, 1, 1))
    text_file = tmp_path / "notes.png"
    text_file.write_text("these are notes, not an image")
    oversized = tmp_path / "huge.png"
    with oversized.open("wb") as file:  # over the 64 MB default limit: the page refuses it before any upload
        file.truncate(65 * 1024 * 1024)
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=executable, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000}, accept_downloads=True)
            page.goto(app.url, wait_until="domcontentloaded", timeout=120_000)
            page.get_by_role("tab", name="Estimate").click()
            page.locator("#estimate-input input[type=file]").set_input_files(str(texture))
            page.locator("#estimate-input img").first.wait_for(timeout=60_000)
            page.locator("#estimate-run").click()
            page.locator("#estimate-maps img").nth(4).wait_for(timeout=180_000)
            before_zip = _zip_entries(_download(page, "#estimate-zip", tmp_path / "before.zip"))
            relit_before = page.locator("#estimate-relit img").get_attribute("src")
            # Adjust: all metal. The previews change first, then the downloads.
            page.locator("#estimate-adjust-metalness").get_by_text("all metal").click()
            wait_for_new_src(page, "#estimate-relit", relit_before)
            page.get_by_text("the maps and the downloads are up to date").first.wait_for(timeout=120_000)
            page.locator("#estimate-adjust-compare img").first.wait_for(timeout=60_000)  # the before/after
            page.screenshot(path=str(tmp_path / "adjusted.png"), full_page=True)
            after_zip = _zip_entries(_download(page, "#estimate-zip", tmp_path / "after.zip"))
            assert set(after_zip) == set(before_zip)
            changed = [name for name, crc in after_zip.items() if before_zip[name] != crc]
            assert changed and all("BaseColor" not in name for name in changed)  # metal and roughness, not colour

            # Text to Material offline: a result, then a prompt no family matches.
            page.get_by_role("tab", name="Text to Material").click()
            prompt = page.locator("#text-prompt textarea")
            prompt.fill("mossy cobblestones")
            page.locator("#text-run").click()
            page.locator("#text-maps img").nth(4).wait_for(timeout=180_000)
            prompt.fill("moss")
            page.locator("#text-run").click()
            page.get_by_text("cannot paint 'moss'").first.wait_for(timeout=60_000)
            body = page.locator("body").inner_text()
            assert "It can paint" in body and "cobblestones (mossy" in body
            assert page.locator("#text-maps img").count() >= 5  # the earlier result is still shown
            for output in ("#text-maps", "#text-tiled", "#text-relit", "#text-zip"):
                assert "Error" not in page.locator(output).inner_text(), output  # no error pill on the outputs
            # Run again: the refusal gives way to a running line at once (it would read as this run's), and the
            # new result's note follows.
            prompt.fill("red bricks")
            page.locator("#text-run").click()
            note = page.locator("#text-note")
            note.get_by_text("Running... this tab's earlier result").wait_for(timeout=10_000)
            note.get_by_text("family 'bricks'").wait_for(timeout=180_000)
            assert "cannot paint" not in note.inner_text()

            # Edit: uploads checked at once.
            page.get_by_role("tab", name="Edit").click()
            editor_upload = page.locator("#edit-editor input[type=file]").first
            editor_upload.set_input_files(str(oversized))
            page.locator("#chord-upload-limit").get_by_text("uploads here are limited to 64 MB").wait_for(
                timeout=30_000
            )
            editor_upload.set_input_files(str(one_pixel))
            page.get_by_text("is 1x1 pixels; it must be at least 8 px on each side").first.wait_for(timeout=60_000)
            editor_upload.set_input_files(str(text_file))
            page.get_by_text("this file is not an image the app can read").first.wait_for(timeout=60_000)
            # Offline, "moss" alone is refused before anything runs, with what can be painted.
            page.locator("#edit-prompt textarea").fill("moss")
            page.locator("#edit-run").click()
            # (The Text tab, hidden now, says it too: only a visible message counts.)
            page.get_by_text("cannot paint 'moss'").locator("visible=true").first.wait_for(timeout=60_000)
            page.screenshot(path=str(tmp_path / "edit.png"), full_page=True)
        finally:
            browser.close()
