"""The whole app served on localhost, called like a user's script would: `gradio_client` and plain HTTP."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
import torch

gr = pytest.importorskip("gradio")
gradio_client = pytest.importorskip("gradio_client")
httpx = pytest.importorskip("httpx")

from app_support import classic_context, texture, upload  # noqa: E402

import app as chord_app  # noqa: E402
from chord_pipeline.io.images import load_image  # noqa: E402
from demo.app_shell import launch_kwargs  # noqa: E402

CONTROLS = (135.0, 45.0, "directional", "sphere", "gltf", "8-bit")
# A served app and its clients (a server on a port, as the load and browser tests have): `make test`, not test-fast.
pytestmark = pytest.mark.slow
REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    root = tmp_path_factory.mktemp("served")
    context = classic_context(root, max_resolution=256)
    demo = chord_app.create_app(context)
    demo.launch(prevent_thread_lock=True, quiet=True, **launch_kwargs(context))
    client = gradio_client.Client(demo.local_url, verbose=False)
    yield demo, client, context, root
    demo.close()


def test_every_tab_has_its_endpoint(served):
    _, client, _, _ = served
    endpoints = set(client.view_api(return_format="dict")["named_endpoints"])
    assert endpoints == {
        "/text_to_material",
        "/image_to_material",
        "/control_map",
        "/structure_to_material",
        "/edit",
        "/estimate",
    }


def test_estimate_endpoint(served, tmp_path):
    _, client, _, _ = served
    image = texture(64, seed=3)
    path = upload(tmp_path, "brick.png", image)
    note, shown, gallery, tiled, relit, model3d, archive, files = client.predict(
        gradio_client.handle_file(path),
        0,
        False,
        *CONTROLS,
        api_name="/estimate",  # resolution, make tileable
    )
    assert "Classic estimator, the offline default" in note
    assert len(gallery) == 6 and all(Path(item["image"]).is_file() for item in gallery)  # five maps and the AO
    torch.testing.assert_close(load_image(shown)[0], image, atol=1 / 255, rtol=0)
    assert load_image(gallery[0]["image"]).shape[-2:] == (64, 64)
    assert load_image(tiled).shape[-2:] == (192, 192) and Path(model3d).suffix == ".glb"
    with zipfile.ZipFile(archive) as bundle:
        assert bundle.testzip() is None and len(bundle.namelist()) >= 4
    assert {Path(name).suffix for name in files} == {".png", ".glb"}


def test_bad_input_gets_a_clear_message_and_the_app_keeps_serving(served, tmp_path):
    _, client, _, _ = served
    fake = tmp_path / "holiday.png"
    fake.write_text("this is not an image")
    with pytest.raises(gradio_client.exceptions.AppError, match="Texture: this file is not an image"):
        client.predict(gradio_client.handle_file(str(fake)), 0, False, *CONTROLS, api_name="/estimate")
    # Estimate downscales an image over the largest side shown (256 here), up to 4x as large; above, it refuses.
    big = upload(tmp_path, "big.png", torch.rand(3, 64, 1100))
    with pytest.raises(gradio_client.exceptions.AppError, match="largest side allowed here is 1024 px"):
        client.predict(gradio_client.handle_file(big), 0, False, *CONTROLS, api_name="/estimate")
    with pytest.raises(gradio_client.exceptions.AppError, match="CHORD_SDXL_MODEL"):
        client.predict("oak", "SDXL + Chord", "", -1, 2, 5.0, *CONTROLS, api_name="/text_to_material")
    note = client.predict("oak", "Procedural (offline)", "", 3, 2, 5.0, *CONTROLS, api_name="/text_to_material")[0]
    assert "Offline fallback" in note and "wood_planks" in note


def test_no_file_outside_the_app_folders_can_be_read(served, tmp_path):
    demo, client, context, _ = served
    secret = tmp_path / "secret.txt"
    secret.write_text("private")
    base = demo.local_url.rstrip("/")
    for path in ("/etc/passwd", str(REPO_ROOT / "README.md"), str(secret), str(Path(__file__))):
        response = httpx.get(f"{base}/gradio_api/file={path}")
        assert response.status_code in (403, 404), (path, response.status_code)
        assert "private" not in response.text and "root:" not in response.text
    # Sanity: the check is not refusing everything; an example file the app serves is readable.
    example = next(context.settings.examples_dir.glob("*.png"))
    assert httpx.get(f"{base}/gradio_api/file={example}").status_code == 200


def served_files(value) -> list[Path]:
    """The server-side paths of the files in an undownloaded `gradio_client` result (nested lists, tuples, dicts)."""
    if isinstance(value, dict):
        if isinstance(value.get("path"), str) and Path(value["path"]).is_absolute():
            return [Path(value["path"])]
        return [path for item in value.values() for path in served_files(item)]
    if isinstance(value, (list, tuple)):
        return [path for item in value for path in served_files(item)]
    return []


def test_expired_results_leave_no_files(tmp_path):
    """After the TTL, a result's folder and Gradio's copies of its files are deleted (no temporary files pile up)."""
    import time

    context = classic_context(tmp_path, result_ttl=2)
    demo = chord_app.create_app(context)
    demo.launch(prevent_thread_lock=True, quiet=True, **launch_kwargs(context))
    try:
        # No downloads by the client: under load they could come after the 2 s TTL and find the files gone. Nor is
        # their existence checked before the wait: that too would race the TTL. What is checked is that Gradio
        # tracked the result's copies, and that every one of them is gone once the TTL has passed.
        client = gradio_client.Client(demo.local_url, verbose=False, download_files=False)
        outputs = client.predict("oak", "Procedural (offline)", "", 3, 2, 5.0, *CONTROLS, api_name="/text_to_material")
        assert "Offline fallback" in outputs[0]
        cached = served_files(outputs)  # Gradio's copies of the result's files, as the response names them
        assert len(cached) >= 5 and all(str(path).startswith(demo.GRADIO_CACHE) for path in cached)
        assert context.workspace.result_folders()
        deadline = time.time() + 30
        while time.time() < deadline and any(path.exists() for path in cached):
            time.sleep(0.5)
        assert not any(path.exists() for path in cached), "Gradio's copies were not deleted after the TTL"
        context.workspace.prune()
        assert context.workspace.result_folders() == []
    finally:
        demo.close()
