"""A session of real use on one app process: every tab in turn on the same models, then two clients at once.

The app is served on localhost with a tiny random SDXL stack (UNet, VAE, text encoders, a ControlNet per kind and
an IP-Adapter, all loaded and shared as on a real server) and called through `gradio_client`, in the order a user
would: Style (the IP-Adapter) -> Text -> Structure -> Edit -> Estimate -> Style again, then a Text and a Structure
request from two clients at the same time (`CHORD_CONCURRENCY=2`). Every request must succeed, record its own
prompt, seed and settings, and give the texture the same request gives on a fresh app: nothing one request did (the
IP-Adapter's scale, the ControlNet, the padding) leaks into the next.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pytest
import torch

gr = pytest.importorskip("gradio")
gradio_client = pytest.importorskip("gradio_client")

from app_support import editor_value, texture, tiny_context, upload  # noqa: E402
from concurrency import run_at_once  # noqa: E402

import app as chord_app  # noqa: E402
from chord_pipeline.io.images import load_image, save_image  # noqa: E402
from chord_pipeline.models.tiny_models import SIZE  # noqa: E402
from demo.app_shell import launch_kwargs  # noqa: E402

# A subprocess, a browser, a notebook kernel, a load or a whole session: `make test` and CI run it, `make test-fast`
# does not.
pytestmark = pytest.mark.slow

VIEW = {"azimuth": 135.0, "elevation": 45.0, "light": "directional", "shape": "sphere", "profile": "gltf"}
VIEW |= {"bits": "8-bit"}


class Served:
    """One app process (in this test process) and a client for it."""

    def __init__(self, root: Path):
        self.root = root
        self.context = tiny_context(root, ip_adapter=True, concurrency=2)
        self.demo = chord_app.create_app(self.context)
        self.demo.launch(prevent_thread_lock=True, quiet=True, **launch_kwargs(self.context))

    def client(self):
        return gradio_client.Client(self.demo.local_url, verbose=False)

    def close(self) -> None:
        self.demo.close()


def _inputs(root: Path) -> dict[str, object]:
    """The files the requests upload, written once."""
    root.mkdir(parents=True, exist_ok=True)
    reference = upload(root, "reference.png", texture(SIZE, seed=5))
    layout = upload(root, "layout.png", texture(64, seed=6))
    editor = editor_value(texture(SIZE, seed=7), (8, 20, 8, 20))
    background = save_image(root / "uploads" / "background.png", texture(SIZE, seed=7))
    layer = torch.from_numpy(editor["layers"][0]).permute(2, 0, 1).float() / 255
    layer_path = save_image(root / "uploads" / "layer.png", layer)
    edit_value = {
        "background": gradio_client.handle_file(str(background)),
        "layers": [gradio_client.handle_file(str(layer_path))],
        "composite": gradio_client.handle_file(str(background)),
    }
    return {
        "reference": reference,
        "layout": layout,
        "editor": edit_value,
        "estimate": upload(root, "t.png", texture(48)),
    }


def _requests(files: dict[str, object]) -> dict[str, tuple[str, dict]]:
    """Each request: its endpoint and arguments (every seed given, so a fresh app can repeat it)."""
    handle = gradio_client.handle_file
    style = {"reference": handle(files["reference"]), "prompt": "rusty iron", "backend": "SDXL + Chord"}
    style |= {"mode": "Style (IP-Adapter)", "strength": 0.6, "seed": 11, "steps": 2}
    text = {"prompt": "oak planks", "backend": "SDXL + Chord", "negative": "", "seed": 12, "steps": 2, "guidance": 5.0}
    structure = {"source": handle(files["layout"]), "kind": "lineart", "prompt": "cobblestones"}
    structure |= {"backend": "SDXL + ControlNet + Chord", "scale": 0.8, "seed": 13, "steps": 2}
    edit = {"editor": files["editor"], "prompt": "moss", "backend": "SDXL inpainting + Chord", "feather": 4.0}
    edit |= {"seed": 14, "steps": 2}
    return {
        "style": ("/image_to_material", style),
        "text": ("/text_to_material", text),
        "structure": ("/structure_to_material", structure),
        "edit": ("/edit", edit),
        "estimate": ("/estimate", {"image": handle(files["estimate"]), "resolution": 0}),
        "text, second client": ("/text_to_material", {**text, "prompt": "slate tiles", "seed": 21}),
        "structure, second client": ("/structure_to_material", {**structure, "kind": "depth", "seed": 22}),
    }


def _call(client, request: tuple[str, dict]) -> dict[str, object]:
    """One request: its texture and the metadata its download records."""
    api_name, arguments = request
    note, shown, _gallery, _tiled, _relit, _model, archive, _files = client.predict(
        **arguments, **VIEW, api_name=api_name
    )
    with zipfile.ZipFile(archive) as bundle:
        metadata = json.loads(bundle.read("material.json"))["metadata"]
    return {"texture": load_image(shown)[0], "metadata": metadata, "note": note}


def _assert_records_its_request(name: str, arguments: dict, result: dict) -> None:
    metadata = result["metadata"]
    if name == "edit":  # an edit is recorded as the last entry of the material's edits
        metadata = metadata["edits"][-1]
        assert arguments["prompt"] in metadata["prompt"] and metadata["steps"] == arguments["steps"], metadata
    if "seed" in arguments:
        assert metadata.get("seed") == arguments["seed"], (name, metadata)
    if name.startswith(("text", "style", "structure")):
        assert arguments["prompt"] in metadata.get("prompt", ""), (name, metadata)
        assert metadata["steps"] == arguments["steps"], (name, metadata)
    if name.startswith("style"):
        assert metadata["ip_adapter_scale"] == arguments["strength"], (name, metadata)
    if name.startswith("structure"):
        assert metadata["mode"] == "controlnet", (name, metadata)


def test_a_session_of_every_tab_then_two_clients_at_once(tmp_path):
    files = _inputs(tmp_path / "files")
    requests = _requests(files)
    served = Served(tmp_path / "session")
    try:
        client = served.client()
        results = {}
        for name in ("style", "text", "structure", "edit", "estimate"):
            results[name] = _call(client, requests[name])
        results["style again"] = _call(client, requests["style"])

        # Two clients at once (the app runs two jobs side by side).
        clients = {name: served.client() for name in ("text, second client", "structure, second client")}
        at_once, errors = run_at_once(
            {name: (lambda name=name: _call(clients[name], requests[name])) for name in clients}, timeout=300
        )
        assert not errors, errors
        results.update(at_once)
    finally:
        served.close()

    for name, result in results.items():
        _assert_records_its_request(name, requests[name.replace(" again", "")][1], result)
    torch.testing.assert_close(results["style again"]["texture"], results["style"]["texture"], atol=1 / 255, rtol=0)

    # The same requests, each on a fresh app.
    for name in ("style", "text", "structure", "edit", "estimate", "text, second client", "structure, second client"):
        fresh = Served(tmp_path / f"fresh-{len(name)}-{name.split(',')[0]}")
        try:
            alone = _call(fresh.client(), requests[name])
        finally:
            fresh.close()
        torch.testing.assert_close(results[name]["texture"], alone["texture"], atol=1 / 255, rtol=0, msg=name)
