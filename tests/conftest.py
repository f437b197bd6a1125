"""Shared fixtures: the reference vectors of the official Chord v1 implementation, read in place; threads per worker.

The vectors ship with the project's shared folder (`<repo>/../shared/golden`), not with the package, so a user's
clone skips the tests that need them. On CI (`CI` set) a missing folder is a failure, never a silent skip.
"""

from __future__ import annotations

import os
from pathlib import Path

import huggingface_hub.constants
import pytest
import torch
from concurrency import closed_port_url

REPO_ROOT = Path(__file__).resolve().parents[1]
GOLDEN_ENV = "CHORD_GOLDEN_DIR"
GOLDEN_CASES_FILE = "official_tiny_cases.safetensors"


def pytest_configure(config):
    """Under pytest-xdist (`make test` runs on every core), each worker gets its share of the cores, and so do the
    processes it starts (the app, the CLI, notebook kernels) unless `OMP_NUM_THREADS` is set: more threads than
    cores make every call of the contending processes many times slower."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if workers > 1:
        threads = max(1, (os.cpu_count() or 1) // workers)
        torch.set_num_threads(threads)
        os.environ.setdefault("OMP_NUM_THREADS", str(threads))


def pytest_collection_modifyitems(config, items):
    """The files with tests marked slow run first (each file keeps its order): with whole files per xdist worker,
    the long ones then overlap each other and the quick ones fill in at the end, instead of one long file starting
    last on one worker while the other waits."""
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow_files)


def _on_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def _missing(path: Path) -> None:
    message = (
        f"reference vectors not found at {path}: they ship with the project's shared folder, not with the package; "
        f"set {GOLDEN_ENV}"
    )
    if _on_ci():
        pytest.fail(message + " (CI is set, so missing reference vectors are an error, not a skip)")
    pytest.skip(message)


@pytest.fixture(scope="session")
def golden_dir() -> Path:
    """The folder of the reference vectors: `$CHORD_GOLDEN_DIR`, else `<repo root>/../shared/golden`."""
    override = os.environ.get(GOLDEN_ENV)
    path = Path(override).expanduser() if override else REPO_ROOT.parent / "shared" / "golden"
    if not path.is_dir():
        _missing(path)
    return path


@pytest.fixture(scope="session")
def shared_images() -> Path:
    """The example textures of the project's shared folder (`<repo root>/../shared/images`: fabric, stone and wood
    tile; metal and wild_1 do not). Missing, they skip the tests that need them, except on CI (a failure)."""
    path = REPO_ROOT.parent / "shared" / "images"
    if not path.is_dir():
        message = f"example textures not found at {path}: they ship with the project's shared folder"
        if _on_ci():
            pytest.fail(message + " (CI is set, so missing example textures are an error, not a skip)")
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def golden_cases(golden_dir: Path) -> dict[str, torch.Tensor]:
    """The tensors of `official_tiny_cases.safetensors` (`case{i}.*`, `render.*`), float32."""
    from safetensors.torch import load_file

    path = golden_dir / GOLDEN_CASES_FILE
    if not path.is_file():
        _missing(path)
    return {key: value.float() for key, value in load_file(str(path)).items()}


@pytest.fixture(scope="module")
def one_thread():
    """One intra-op thread for a module (`pytestmark = pytest.mark.usefixtures("one_thread")`): tiny networks gain
    nothing from more, and on a busy machine the threads of several processes contend for the same cores, which
    makes each call many times slower than on one thread."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="session", autouse=True)
def isolated_cache(tmp_path_factory):
    """The prompt-embedding cache (`chord_pipeline.models.prompt_cache`) in a folder of the test session's own, so
    tests never read or write the user's cache; subprocesses (the CLI, the app) inherit it."""
    previous = os.environ.get("CHORD_CACHE_DIR")
    os.environ["CHORD_CACHE_DIR"] = str(tmp_path_factory.mktemp("chord_cache"))
    yield
    if previous is None:
        os.environ.pop("CHORD_CACHE_DIR", None)
    else:
        os.environ["CHORD_CACHE_DIR"] = previous


# --- The Hugging Face hub, never the real one ------------------------------------------------------------------------


@pytest.fixture
def offline_hub(monkeypatch, tmp_path) -> Path:
    """`HF_HUB_OFFLINE` set (the variable and `huggingface_hub`'s constant) and an empty hub cache of the test's own
    (returned): nothing is downloaded, nothing cached on this machine is found."""
    cache = tmp_path / "hub-cache"
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(cache))
    return cache


@pytest.fixture
def online_hub(monkeypatch, tmp_path) -> Path:
    """No `HF_HUB_OFFLINE`, and an empty hub cache of the test's own (returned)."""
    cache = tmp_path / "hub-cache"
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(cache))
    return cache


@pytest.fixture
def closed_hub(online_hub: Path, monkeypatch) -> str:
    """A firewall that blocks the hub: `online_hub` with the endpoint at a closed local port (returned; a fresh one per
    test, so no remembered answer carries over)."""
    url = closed_port_url()
    monkeypatch.setattr(huggingface_hub.constants, "ENDPOINT", url)
    return url
