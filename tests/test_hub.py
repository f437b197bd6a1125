"""`chord_pipeline.utils.hub`: whether the hub answers (one bounded probe, remembered, `refresh` to ask again,
nothing under `HF_HUB_OFFLINE`), where each model stands (local / downloadable / unavailable) and what the loaders
do with that. No real network: the hub is a closed local port, or a local HTTP server that answers."""

from __future__ import annotations

import http.server
import threading
from collections.abc import Iterator
from pathlib import Path

import huggingface_hub.constants
import pytest

from chord_pipeline.utils import hub
from chord_pipeline.utils.hub import (
    Availability,
    ModelLoadError,
    hub_load_kwargs,
    hub_reachable,
    model_availability,
)


@pytest.fixture
def probes(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The URLs the probe sends its HEAD to, recorded (the real request still goes out)."""
    seen: list[str] = []
    answers = hub.endpoint_answers

    def counting(url: str, timeout: float) -> bool:
        seen.append(url)
        return answers(url, timeout)

    monkeypatch.setattr(hub, "endpoint_answers", counting)
    return seen


def serve(status: int) -> tuple[http.server.ThreadingHTTPServer, str]:
    """A local HTTP server that answers every HEAD with `status`, in a daemon thread; returns it and its URL."""

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_HEAD(self) -> None:  # noqa: N802 (the name http.server calls)
            self.send_response(status)
            self.end_headers()

        def log_message(self, *args: object) -> None:  # quiet
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True).start()
    return server, f"http://127.0.0.1:{server.server_address[1]}"


@pytest.fixture
def answering_hub(online_hub: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """The hub endpoint at a local server that answers 404 (as the hub does for an unknown path)."""
    server, url = serve(404)
    monkeypatch.setattr(huggingface_hub.constants, "ENDPOINT", url)
    yield url
    server.shutdown()
    server.server_close()


def cache_file(cache: Path, repo_id: str, filename: str) -> Path:
    """Puts `filename` of `repo_id` into the hub cache at `cache`, laid out as `huggingface_hub` writes it."""
    repo = cache / ("models--" + repo_id.replace("/", "--"))
    commit = "0" * 40
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text(commit)
    path = repo / "snapshots" / commit / filename
    path.parent.mkdir(parents=True)
    path.write_bytes(b"weights")
    return path


# --------------------------------------------------------------------------------------------------- the probe


def test_an_unreachable_hub_is_probed_once_and_remembered(closed_hub: str, probes: list[str]) -> None:
    assert hub_reachable() is False
    assert probes == [closed_hub + "/api/models?limit=1"]
    assert hub_reachable() is False
    assert len(probes) == 1  # remembered: no second request
    assert hub_reachable(refresh=True) is False
    assert len(probes) == 2  # asked again


def test_the_answer_is_remembered_per_endpoint(closed_hub: str, probes: list[str], monkeypatch) -> None:
    assert hub_reachable() is False
    server, url = serve(200)
    try:
        monkeypatch.setattr(huggingface_hub.constants, "ENDPOINT", url)
        assert hub_reachable() is True  # another endpoint: probed, not the first one's answer
        monkeypatch.setattr(huggingface_hub.constants, "ENDPOINT", closed_hub)
        assert hub_reachable() is False
    finally:
        server.shutdown()
        server.server_close()
    assert probes == [closed_hub + "/api/models?limit=1", url + "/api/models?limit=1"]


def test_offline_mode_is_unreachable_without_a_request(closed_hub: str, monkeypatch: pytest.MonkeyPatch) -> None:
    def no_request(url: str, timeout: float) -> bool:
        raise AssertionError(f"HF_HUB_OFFLINE must not probe {url}")

    monkeypatch.setattr(hub, "endpoint_answers", no_request)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    assert hub_reachable() is False
    assert hub_reachable(refresh=True) is False


@pytest.mark.parametrize(("status", "reachable"), [(200, True), (401, True), (404, True), (502, False)])
def test_an_answer_is_reachable_unless_a_proxy_says_it_could_not_reach(
    online_hub: Path, monkeypatch: pytest.MonkeyPatch, status: int, reachable: bool
) -> None:
    """Any answer means the hub is there (a 401 or 404 refuses this request only); a 5xx is a proxy that failed."""
    server, url = serve(status)
    try:
        monkeypatch.setattr(huggingface_hub.constants, "ENDPOINT", url)
        assert hub_reachable(refresh=True) is reachable
    finally:
        server.shutdown()
        server.server_close()


def test_the_timeout_is_checked(closed_hub: str) -> None:
    for timeout in (0, -1, True, "1"):
        with pytest.raises(ValueError, match="`timeout`"):
            hub_reachable(timeout=timeout)


# ------------------------------------------------------------------------------------------ where a model stands


def test_model_availability_states(closed_hub: str, online_hub: Path, tmp_path: Path, monkeypatch) -> None:
    cache_file(online_hub, "owner/cached", "model_index.json")
    folder = tmp_path / "my_model"
    folder.mkdir()
    assert model_availability("owner/cached", "model_index.json") == Availability("local", "found locally")
    assert model_availability(str(folder), "model_index.json").state == "local"
    missing = model_availability(str(tmp_path / "nowhere"), "model_index.json")
    assert missing.state == "unavailable" and "no file or folder" in missing.reason and not missing.usable
    closed = model_availability("owner/elsewhere", "model_index.json")
    assert closed.state == "unavailable" and closed_hub in closed.reason and "did not answer" in closed.reason
    assert "HF_HUB_OFFLINE" in closed.hint
    off = model_availability("owner/elsewhere", "model_index.json", allow_downloads=False)
    assert off.state == "unavailable" and "downloads are off" in off.reason and "CHORD_ALLOW_DOWNLOADS" in off.hint
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    offline = model_availability("owner/elsewhere", "model_index.json")
    assert offline.state == "unavailable" and "HF_HUB_OFFLINE is set" in offline.reason
    assert model_availability("owner/cached", "model_index.json").state == "local"  # the cache needs no network


def test_a_model_the_hub_can_send_is_downloadable(answering_hub: str) -> None:
    found = model_availability("owner/elsewhere", "model_index.json")
    assert found.state == "downloadable" and found.usable
    assert model_availability("owner/elsewhere", "model_index.json", allow_downloads=False).state == "unavailable"


def test_hub_load_kwargs(closed_hub: str, online_hub: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cache_file(online_hub, "owner/cached", "config.json")
    # Cached while the hub does not answer: read from the cache only, never waiting on the hub.
    assert hub_load_kwargs("the ControlNet", "owner/cached", "config.json", "controlnet") == {"local_files_only": True}
    with pytest.raises(ModelLoadError) as info:
        hub_load_kwargs("the ControlNet", "owner/elsewhere", "config.json", "controlnet")
    message = str(info.value)
    assert "the ControlNet 'owner/elsewhere'" in message and "did not answer" in message and "GB" in message
    assert "HF_HUB_OFFLINE=1" in message
    server, url = serve(404)
    try:
        monkeypatch.setattr(huggingface_hub.constants, "ENDPOINT", url)
        # The hub answers: loads as usual (the cached copy checked for updates, a missing one downloaded).
        assert hub_load_kwargs("the ControlNet", "owner/cached", "config.json", "controlnet") == {}
        assert hub_load_kwargs("the ControlNet", "owner/elsewhere", "config.json", "controlnet") == {}
    finally:
        server.shutdown()
        server.server_close()


def test_loaders_fail_fast_naming_the_model(closed_hub: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """With the hub closed, a model that is not cached fails before diffusers is asked to load anything."""
    from diffusers import ControlNetModel

    from chord_pipeline.loading import load_generator
    from chord_pipeline.pipelines.generation import ChordMaterialGenerator
    from chord_pipeline.pipelines.generation.loaders import load_controlnet, load_ip_adapter

    def no_load(*args: object, **kwargs: object) -> None:
        raise AssertionError("nothing may be loaded when the model is unavailable")

    monkeypatch.setattr(ControlNetModel, "from_pretrained", no_load)
    monkeypatch.setattr(ChordMaterialGenerator, "from_pretrained", no_load)
    with pytest.raises(ModelLoadError, match="the ControlNet 'owner/controlnet'.*did not answer"):
        load_controlnet("owner/controlnet")

    class Pipeline:
        image_encoder = None
        load_ip_adapter = no_load

    with pytest.raises(ModelLoadError, match="the IP-Adapter 'owner/ip-adapter'.*did not answer"):
        load_ip_adapter(Pipeline(), "owner/ip-adapter")
    with pytest.raises(ModelLoadError, match="the SDXL model 'owner/sdxl'.*did not answer"):
        load_generator("owner/sdxl", device="cpu", dtype="float32")


def test_a_cached_checkpoint_resolves_with_the_hub_closed(closed_hub: str, online_hub: Path, monkeypatch) -> None:
    """The cache keeps working with no network: the cached file comes back without a request to the hub."""
    from huggingface_hub import file_download

    from chord_pipeline.models.configs import CHORD_CHECKPOINT_FILENAME, CHORD_HUB_REPO
    from chord_pipeline.models.official_checkpoint import ChordWeightsNotFoundError, resolve_checkpoint

    def no_request(*args: object, **kwargs: object) -> None:
        raise AssertionError("the hub may not be asked for a cached file when it does not answer")

    monkeypatch.setattr(file_download, "get_hf_file_metadata", no_request)
    cached = cache_file(online_hub, CHORD_HUB_REPO, CHORD_CHECKPOINT_FILENAME)
    assert resolve_checkpoint(None) == cached
    with pytest.raises(ChordWeightsNotFoundError, match="could not be reached.*did not answer.*HF_HUB_OFFLINE=1"):
        resolve_checkpoint("owner/elsewhere")
