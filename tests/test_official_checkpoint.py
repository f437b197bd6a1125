"""Tests of reading the published Chord v1 checkpoint (`chord_pipeline.models.official_checkpoint`).

- The full-size layout (`official_v1_layout.json`, 1,882 tensors) is checked against the package's built-in SD 2.1
  configs on the meta device: nothing of the 1.38 B parameters is allocated.
- The tiny golden weights (official key layout) load with both text-encoder namings (transformers 4.x and 5.x).
- Files that are not Chord checkpoints, and missing weights, give errors that say what is wrong and what to do.
"""

from __future__ import annotations

import json
import math
import os
import types
from pathlib import Path

import huggingface_hub
import huggingface_hub.constants
import pytest
import torch
from accelerate import init_empty_weights
from diffusers import AutoencoderKL
from huggingface_hub.errors import GatedRepoError, LocalEntryNotFoundError
from safetensors.torch import load_file, save_file
from transformers import CLIPTextConfig, CLIPTextModel

from chord_pipeline.models.configs import (
    CHORD_CHECKPOINT_FILENAME,
    CHORD_HUB_REPO,
    SD21_BASE_TEXT_ENCODER_CONFIG,
    SD21_BASE_UNET_CONFIG,
    SD21_BASE_VAE_CONFIG,
)
from chord_pipeline.models.lego_unet import LegoUNet2DConditionModel
from chord_pipeline.models.loading_official import (
    assign_text_encoder,
    build_official_modules,
    compute_prompt_embeddings,
    convert_weights,
    load_official_checkpoint,
)
from chord_pipeline.models.official_checkpoint import (
    ChordCheckpointError,
    ChordWeightsNotFoundError,
    check_keys,
    match_text_encoder_keys,
    official_layout,
    resolve_checkpoint,
    split_official_state_dict,
)
from chord_pipeline.pipelines.chord import ChordPipeline

LAYOUT_FILE = "official_v1_layout.json"
WEIGHTS_FILE = "official_tiny_weights.safetensors"
NUM_TENSORS = 1882
NUM_PARAMETERS = 1_380_473_721
TEXT_PREFIX_4X = "model.sd.text_encoder.text_model."
TEXT_PREFIX_5X = "model.sd.text_encoder."
PARTS = ("unet", "vae", "text_encoder")


def _numel(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


# ---------------------------------------------------------------------------------------------------------------------
# The full-size layout, on the meta device


@pytest.fixture(scope="module")
def layout(golden_dir: Path) -> dict:
    return json.loads((golden_dir / LAYOUT_FILE).read_text())


def test_full_size_layout_matches_the_builtin_configs(layout):
    """The real `chord_v1.safetensors` loads into exactly this layout, so accepting it with the built-in configs
    (`base_config=None`) means the real file converts. Meta tensors only: no real memory for 1.38 B parameters."""
    entries = layout["keys"]
    assert len(entries) == NUM_TENSORS == layout["num_tensors"]
    state = {
        key: torch.empty(entry["shape"], dtype=getattr(torch, entry["dtype"]), device="meta")
        for key, entry in entries.items()
    }
    total = sum(math.prod(entry["shape"]) for entry in entries.values())
    assert total == NUM_PARAMETERS == layout["num_parameters"]

    num_up_blocks = len(SD21_BASE_UNET_CONFIG["up_block_types"])
    assert num_up_blocks == 4
    lego, vae_state, text_state, light = split_official_state_dict(state, num_up_blocks=num_up_blocks)
    assert all(value.is_meta for part in (lego, vae_state, text_state) for value in part.values())

    with init_empty_weights():
        unet = LegoUNet2DConditionModel(SD21_BASE_UNET_CONFIG)
        vae = AutoencoderKL.from_config(SD21_BASE_VAE_CONFIG)
        text_encoder = CLIPTextModel(CLIPTextConfig(**SD21_BASE_TEXT_ENCODER_CONFIG))
    for module in (unet, vae, text_encoder):
        assert all(p.is_meta for p in module.parameters()), "a parameter was allocated for real"

    text_state = match_text_encoder_keys(text_state, set(text_encoder.state_dict()))
    # Each raises ChordCheckpointError listing any missing, unexpected or differently shaped key.
    check_keys("text encoder", text_state, text_encoder)
    check_keys("VAE", vae_state, vae)
    check_keys("UNet", {**lego, "prompt_embeds": unet.prompt_embeds}, unet)  # the prompt embeddings are computed

    # The plain first down / last up block keys are dropped: at inference a target's copy always replaces them.
    dropped = NUM_TENSORS - len(lego) - len(vae_state) - len(text_state) - len(light)
    plain = [
        key
        for key in entries
        if key.startswith(("model.sd.unet.down_blocks.0.", f"model.sd.unet.up_blocks.{num_up_blocks - 1}."))
    ]
    per_target = len(unet.first_down_blocks["basecolor"].state_dict()) + len(
        unet.last_up_blocks["basecolor"].state_dict()
    )
    assert dropped == len(plain) == per_target == 74 + 114
    assert sorted(light) == ["color", "direction"]
    assert all(tuple(value.shape) == (3,) for value in light.values())

    # Every kept tensor is a parameter of the built modules: the parameter counts add up to the layout's.
    dropped_numel = sum(math.prod(entries[key]["shape"]) for key in plain)
    light_numel = sum(value.numel() for value in light.values())
    assert _numel(unet) + _numel(vae) + _numel(text_encoder) + dropped_numel + light_numel == NUM_PARAMETERS


def test_official_layout_of_the_builtin_configs(layout):
    """`official_layout` (what benchmarks/bench_loading.py writes) is the published layout, every key and shape; the
    modules are built on the meta device without initialisation, the text encoder's position ids still real."""
    unet, vae, text_encoder = build_official_modules(
        SD21_BASE_UNET_CONFIG, SD21_BASE_VAE_CONFIG, SD21_BASE_TEXT_ENCODER_CONFIG
    )
    assert all(p.is_meta for module in (unet, vae, text_encoder) for p in module.parameters())
    position_ids = [value for name, value in text_encoder.named_buffers() if name.endswith("position_ids")]
    assert len(position_ids) == 1 and torch.equal(position_ids[0].flatten(), torch.arange(77))
    expected = {key: tuple(entry["shape"]) for key, entry in layout["keys"].items()}
    assert official_layout(unet, vae, text_encoder) == expected


def test_split_renames_the_lego_parts():
    state = {
        "model.sd.unet.ConvIns.render.weight": torch.zeros(1),
        "model.sd.unet.ConvOuts.normal.bias": torch.zeros(1),
        "model.sd.unet.FirstDownBlocks.rou_met.resnets.0.conv1.weight": torch.zeros(1),
        "model.sd.unet.LastUpBlocks.basecolor.resnets.0.conv1.weight": torch.zeros(1),
        "model.sd.unet.down_blocks.0.resnets.0.conv1.weight": torch.zeros(1),
        "model.sd.unet.up_blocks.1.resnets.0.conv1.weight": torch.zeros(1),
        "model.sd.unet.up_blocks.0.resnets.0.conv1.weight": torch.zeros(1),
        "model.sd.unet.mid_block.resnets.0.conv1.weight": torch.zeros(1),
        "model.sd.vae.encoder.conv_in.weight": torch.zeros(1),
        "model.sd.text_encoder.text_model.final_layer_norm.weight": torch.zeros(1),
        "model.prior_light.color": torch.zeros(3),
    }
    lego, vae, text, light = split_official_state_dict(state, num_up_blocks=2)
    assert sorted(lego) == [
        "conv_ins.render.weight",
        "conv_outs.normal.bias",
        "first_down_blocks.rou_met.resnets.0.conv1.weight",
        "last_up_blocks.basecolor.resnets.0.conv1.weight",
        "unet.mid_block.resnets.0.conv1.weight",
        "unet.up_blocks.0.resnets.0.conv1.weight",
    ]
    assert list(vae) == ["encoder.conv_in.weight"]
    assert list(text) == ["text_model.final_layer_norm.weight"]
    assert list(light) == ["color"]


@pytest.mark.parametrize("prefixed_file", [True, False], ids=["file-4.x", "file-5.x"])
@pytest.mark.parametrize("prefixed_model", [True, False], ids=["model-4.x", "model-5.x"])
def test_match_text_encoder_keys(prefixed_file, prefixed_model):
    bare = ["embeddings.token_embedding.weight", "encoder.layers.0.mlp.fc1.weight", "final_layer_norm.bias"]
    file_keys = [("text_model." if prefixed_file else "") + key for key in bare]
    expected = {("text_model." if prefixed_model else "") + key for key in bare}
    state = {key: torch.full((1,), float(index)) for index, key in enumerate(file_keys)}
    state[("text_model." if prefixed_file else "") + "embeddings.position_ids"] = torch.zeros(1)  # a stale buffer
    renamed = match_text_encoder_keys(state, expected)
    assert set(renamed) == expected
    for index, key in enumerate(bare):
        assert renamed[("text_model." if prefixed_model else "") + key].item() == index


# ---------------------------------------------------------------------------------------------------------------------
# The tiny golden weights: both text-encoder namings


@pytest.fixture(scope="module")
def official_state(golden_dir: Path) -> dict[str, torch.Tensor]:
    path = golden_dir / WEIGHTS_FILE
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    return load_file(str(path))


@pytest.fixture(scope="module")
def reference_pipe(golden_dir: Path) -> ChordPipeline:
    pipe = ChordPipeline.from_official_checkpoint(
        golden_dir / WEIGHTS_FILE, base_config=golden_dir / "official_tiny", padding="zeros"
    )
    pipe.set_progress_bar_config(disable=True)
    return pipe


def _save(state: dict[str, torch.Tensor], path: Path) -> Path:
    save_file({key: value.contiguous() for key, value in state.items()}, str(path))
    return path


def _load(golden_dir: Path, checkpoint: Path) -> ChordPipeline:
    return ChordPipeline.from_official_checkpoint(
        checkpoint, base_config=golden_dir / "official_tiny", padding="zeros"
    )


def test_golden_file_uses_transformers_4_naming(official_state):
    text_keys = [key for key in official_state if key.startswith(TEXT_PREFIX_5X)]
    assert text_keys and all(key.startswith(TEXT_PREFIX_4X) for key in text_keys)


def test_transformers_5_naming_loads_identically(golden_dir, official_state, reference_pipe, tmp_path):
    """The same tensors with the flat text-encoder naming of transformers 5 (`text_model.` stripped) give the same
    pipeline, whatever transformers is installed."""
    flat = {
        (TEXT_PREFIX_5X + key[len(TEXT_PREFIX_4X) :] if key.startswith(TEXT_PREFIX_4X) else key): value
        for key, value in official_state.items()
    }
    assert len(flat) == len(official_state)
    assert not any(key.startswith(TEXT_PREFIX_4X) for key in flat)
    pipe = _load(golden_dir, _save(flat, tmp_path / "flat.safetensors"))
    pipe.set_progress_bar_config(disable=True)
    assert reference_pipe.unet.prompt_embeds.abs().sum() > 0
    assert torch.equal(pipe.unet.prompt_embeds, reference_pipe.unet.prompt_embeds)
    image = torch.rand(1, 3, 16, 16, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        for target in ("basecolor", "normal"):
            latent = reference_pipe.encode(image)
            assert torch.equal(pipe.encode(image), latent)
            assert torch.equal(
                pipe.predict(target, {"render": latent}), reference_pipe.predict(target, {"render": latent})
            )


@pytest.fixture(scope="module")
def tiny_configs(golden_dir: Path) -> list[dict]:
    """The UNet, VAE and text-encoder configs of the tiny golden weights."""
    configs = [json.loads((golden_dir / "official_tiny" / part / "config.json").read_text()) for part in PARTS]
    return [{key: value for key, value in config.items() if not key.startswith("_")} for config in configs]


def test_text_encoder_keeps_its_token_table_and_computes_the_same(golden_dir, tiny_configs, official_state):
    """`assign_text_encoder` leaves the token table in the file's dtype (float16) and converts what a lookup
    returns: the prompt embeddings equal, bit for bit, those of a text encoder converted to float32 entirely."""
    text_state = {
        key[len(TEXT_PREFIX_5X) :]: value for key, value in official_state.items() if key.startswith(TEXT_PREFIX_5X)
    }
    tokenizer = golden_dir / "official_tiny" / "tokenizer"
    _, _, text_encoder = build_official_modules(*tiny_configs)
    text_state = match_text_encoder_keys(text_state, set(text_encoder.state_dict()))
    partly = assign_text_encoder(text_encoder, text_state)
    assert partly.get_input_embeddings().weight.dtype == torch.float16
    assert {value.dtype for name, value in partly.named_parameters() if "token_embedding" not in name} == {
        torch.float32
    }
    _, _, whole = build_official_modules(*tiny_configs)
    whole.load_state_dict({key: value.float() for key, value in text_state.items()}, strict=True, assign=True)
    expected = compute_prompt_embeddings(whole.eval(), tokenizer)
    got = compute_prompt_embeddings(partly, tokenizer)
    assert expected.keys() == got.keys() and all(torch.equal(got[name], expected[name]) for name in expected)


def test_convert_weights_converts_once_and_only_what_differs():
    state = {
        "conv": torch.arange(2 * 3 * 3 * 3, dtype=torch.bfloat16).reshape(2, 3, 3, 3),
        "linear": torch.arange(6, dtype=torch.bfloat16).reshape(2, 3),
    }
    same = convert_weights(state, torch.bfloat16, torch.preserve_format)
    assert all(same[key] is state[key] for key in state)  # nothing to do: the very tensors
    laid_out = convert_weights(state, torch.bfloat16, torch.channels_last)
    assert laid_out["conv"].is_contiguous(memory_format=torch.channels_last) and laid_out["linear"] is state["linear"]
    converted = convert_weights(state, torch.float32, torch.channels_last)
    assert converted["conv"].dtype == torch.float32 and converted["conv"].is_contiguous(
        memory_format=torch.channels_last
    )
    assert converted["linear"].dtype == torch.float32 and converted["linear"].is_contiguous()
    for key in state:
        assert torch.equal(converted[key], state[key].float()) and torch.equal(laid_out[key], state[key])


def _file_mappings(path: Path) -> list[tuple[int, int]]:
    """The address ranges where this process maps `path` (Linux's /proc/self/maps)."""
    ranges = []
    for line in Path("/proc/self/maps").read_text().splitlines():
        if line.endswith(" " + str(path.resolve())):
            start, end = line.split()[0].split("-")
            ranges.append((int(start, 16), int(end, 16)))
    return ranges


@pytest.mark.skipif(not Path("/proc/self/maps").is_file(), reason="reads Linux's /proc/self/maps")
def test_weights_in_the_file_dtype_are_the_mapped_file(golden_dir, tiny_configs):
    """In the file's dtype (float16 here), every UNet and VAE weight is a view of one memory mapping of the file:
    nothing was copied or converted; only the computed prompt embeddings are new."""
    path = golden_dir / WEIGHTS_FILE
    tokenizer = golden_dir / "official_tiny" / "tokenizer"
    unet, vae = load_official_checkpoint(
        path,
        *tiny_configs,
        torch_dtype=torch.float16,
        prompt_embeddings=lambda te: compute_prompt_embeddings(te, tokenizer),
    )
    ranges = _file_mappings(path)
    hosts = set()
    for name, weight in [*unet.named_parameters(), *vae.named_parameters()]:
        assert weight.dtype == torch.float16, name
        host = [span for span in ranges if span[0] <= weight.data_ptr() < span[1]]
        assert host, f"{name} is not in the file's mapping: it was copied"
        hosts.add(host[0])
    assert len(hosts) == 1
    assert unet.prompt_embeds.dtype == torch.float16 and unet.prompt_embeds.abs().sum() > 0
    assert not any(span[0] <= unet.prompt_embeds.data_ptr() < span[1] for span in ranges)


# ---------------------------------------------------------------------------------------------------------------------
# Not a Chord checkpoint


def test_foreign_keys(golden_dir, tmp_path):
    path = _save(
        {"encoder.layer.0.weight": torch.zeros(2, 2), "lm_head.bias": torch.zeros(2)}, tmp_path / "other.safetensors"
    )
    with pytest.raises(ChordCheckpointError, match="not an official Chord checkpoint") as info:
        _load(golden_dir, path)
    assert isinstance(info.value, ValueError)
    assert "encoder.layer.0.weight" in str(info.value) and "lm_head.bias" in str(info.value)


def test_missing_unet_tensor(golden_dir, official_state, tmp_path):
    removed = "model.sd.unet.ConvOuts.normal.weight"
    state = {key: value for key, value in official_state.items() if key != removed}
    with pytest.raises(ChordCheckpointError, match="missing") as info:
        _load(golden_dir, _save(state, tmp_path / "missing.safetensors"))
    message = str(info.value)
    assert "UNet" in message and "conv_outs.normal.weight" in message
    assert "unexpected" not in message


def test_wrong_shape(golden_dir, official_state, tmp_path):
    key = "model.sd.unet.ConvIns.render.bias"
    assert tuple(official_state[key].shape) == (320,)
    state = {**official_state, key: torch.zeros(321, dtype=official_state[key].dtype)}
    with pytest.raises(ChordCheckpointError) as info:
        _load(golden_dir, _save(state, tmp_path / "shape.safetensors"))
    message = str(info.value)
    assert "conv_ins.render.bias" in message and "(321,)" in message and "(320,)" in message


def test_not_a_safetensors_file(golden_dir, tmp_path):
    path = tmp_path / "noise.safetensors"
    path.write_bytes(
        torch.randint(0, 256, (4096,), generator=torch.Generator().manual_seed(0)).byte().numpy().tobytes()
    )
    with pytest.raises(ValueError, match="`checkpoint`"):
        _load(golden_dir, path)


def test_check_keys_reports_every_kind_of_mismatch():
    module = torch.nn.Linear(3, 2)
    with pytest.raises(ChordCheckpointError) as info:
        check_keys("head", {"weight": torch.zeros(2, 4), "extra": torch.zeros(1)}, module)
    message = str(info.value)
    assert "head" in message and "missing" in message and "['bias']" in message
    assert "unexpected" in message and "extra" in message
    assert "weight: file (2, 4) vs model (2, 3)" in message
    check_keys("head", dict(module.state_dict()), module)  # a matching state dict passes


# ---------------------------------------------------------------------------------------------------------------------
# Missing weights give instructions, not a traceback


def _assert_instructions(message: str) -> None:
    assert CHORD_HUB_REPO in message
    assert "accept" in message and "terms" in message
    assert "hf auth login" in message


@pytest.mark.parametrize("reference", ["does/not/exist.safetensors", None], ids=["hub-path", "default"])
def test_offline_and_not_cached(offline_hub, reference):
    with pytest.raises(ChordWeightsNotFoundError) as info:
        resolve_checkpoint(reference)
    message = str(info.value)
    _assert_instructions(message)
    assert "HF_HUB_OFFLINE" in message
    assert isinstance(info.value.__cause__, LocalEntryNotFoundError)


def test_not_reachable(monkeypatch):
    """A failed download that is not offline mode (no network, no cache) gives the same instructions."""
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)

    def fail(**kwargs):
        raise LocalEntryNotFoundError("cannot reach the hub")

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", fail)
    with pytest.raises(ChordWeightsNotFoundError) as info:
        resolve_checkpoint()
    _assert_instructions(str(info.value))
    assert "could not be reached" in str(info.value)


def test_gated(monkeypatch):
    def gated(**kwargs):
        response = types.SimpleNamespace(status_code=403, headers={}, request=None)
        raise GatedRepoError("gated", response=response)

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", gated)
    with pytest.raises(ChordWeightsNotFoundError) as info:
        resolve_checkpoint()
    message = str(info.value)
    assert "gated" in message
    _assert_instructions(message)  # how to get access: accept the terms on the repo page, log in


@pytest.mark.parametrize("relative", [False, True], ids=["absolute", "relative"])
def test_missing_local_path(tmp_path, monkeypatch, relative):
    def unexpected_download(**kwargs):
        raise AssertionError(f"a local path must not go to the hub: {kwargs}")

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", unexpected_download)
    if relative:
        monkeypatch.chdir(tmp_path)
        reference = "./weights/chord_v1.safetensors"
    else:
        reference = str(tmp_path / "nowhere" / "chord_v1.safetensors")
    with pytest.raises(ChordWeightsNotFoundError) as info:
        resolve_checkpoint(reference)
    assert "chord_v1.safetensors" in str(info.value)
    assert ("weights/chord_v1.safetensors" if relative else reference) in str(info.value)
    _assert_instructions(str(info.value))


def test_existing_local_file_is_returned(tmp_path):
    path = _save({"x": torch.zeros(1)}, tmp_path / "mine.safetensors")
    assert resolve_checkpoint(path) == path
    assert resolve_checkpoint(str(path)) == path


@pytest.mark.parametrize(
    ("reference", "repo_id", "filename"),
    [
        (None, CHORD_HUB_REPO, CHORD_CHECKPOINT_FILENAME),
        ("owner/repo", "owner/repo", CHORD_CHECKPOINT_FILENAME),
        ("owner/repo/sub/file.safetensors", "owner/repo", "sub/file.safetensors"),
    ],
)
def test_hub_reference(monkeypatch, tmp_path, reference, repo_id, filename):
    monkeypatch.setattr("chord_pipeline.utils.hub.hub_reachable", lambda *args, **kwargs: True)  # the hub answers
    calls = []

    def download(**kwargs):
        calls.append(kwargs)
        return str(tmp_path / "cached.safetensors")

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", download)
    assert resolve_checkpoint(reference) == tmp_path / "cached.safetensors"
    assert calls == [{"repo_id": repo_id, "filename": filename}]


@pytest.mark.parametrize("reference", ["justaname", "owner//file.safetensors"])
def test_malformed_reference(monkeypatch, reference):
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", lambda **kwargs: pytest.fail("no download expected"))
    with pytest.raises(ChordWeightsNotFoundError, match="`checkpoint`"):
        resolve_checkpoint(reference)


# ---------------------------------------------------------------------------------------------------------------------
# The prompt-embedding cache


def _count_text_encoder_runs(monkeypatch) -> list[int]:
    from chord_pipeline.models import loading_official

    runs = []
    original = loading_official.assign_text_encoder

    def counting(text_encoder, state):
        runs.append(1)
        return original(text_encoder, state)

    monkeypatch.setattr(loading_official, "assign_text_encoder", counting)
    return runs


def test_the_second_load_reads_the_prompt_embeddings_from_the_cache(golden_dir, tmp_path, monkeypatch):
    import shutil

    from chord_pipeline.models import prompt_cache

    monkeypatch.setenv("CHORD_CACHE_DIR", str(tmp_path / "cache"))
    checkpoint = Path(shutil.copy(golden_dir / WEIGHTS_FILE, tmp_path / "chord.safetensors"))
    runs = _count_text_encoder_runs(monkeypatch)
    first = _load(golden_dir, checkpoint)
    assert len(runs) == 1 and len(list((tmp_path / "cache").glob("prompt_embeddings-*.safetensors"))) == 1
    second = _load(golden_dir, checkpoint)
    assert len(runs) == 1  # the text encoder was neither converted nor run
    assert torch.equal(second.unet.prompt_embeds, first.unet.prompt_embeds)
    # A changed file is a new key: computed again.
    stat = checkpoint.stat()
    os.utime(checkpoint, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    _load(golden_dir, checkpoint)
    assert len(runs) == 2
    # A hub blob is keyed by its content hash, wherever the snapshot link that reaches it lives.
    blob = tmp_path / "hub" / "blobs" / ("ab" * 32)
    blob.parent.mkdir(parents=True)
    shutil.copy(checkpoint, blob)
    config = dict(SD21_BASE_TEXT_ENCODER_CONFIG)
    link_a, link_b = tmp_path / "a.safetensors", tmp_path / "b.safetensors"
    link_a.symlink_to(blob)
    link_b.symlink_to(blob)
    assert prompt_cache.embeddings_key(link_a, None, config) == prompt_cache.embeddings_key(link_b, None, config)
    assert prompt_cache.embeddings_key(link_a, None, config) != prompt_cache.embeddings_key(checkpoint, None, config)


def test_a_bad_or_unwritable_cache_is_passed_over(golden_dir, tmp_path, monkeypatch):
    import shutil

    from chord_pipeline.models import prompt_cache

    warnings: list[str] = []
    monkeypatch.setattr(prompt_cache.logger, "warning", warnings.append)
    cache = tmp_path / "cache"
    monkeypatch.setenv("CHORD_CACHE_DIR", str(cache))
    checkpoint = Path(shutil.copy(golden_dir / WEIGHTS_FILE, tmp_path / "chord.safetensors"))
    runs = _count_text_encoder_runs(monkeypatch)
    reference = _load(golden_dir, checkpoint).unet.prompt_embeds
    (cached,) = cache.glob("prompt_embeddings-*.safetensors")
    # Truncated: a warning, computed again, and the file rewritten whole.
    cached.write_bytes(cached.read_bytes()[:100])
    assert torch.equal(_load(golden_dir, checkpoint).unet.prompt_embeds, reference)
    assert len(runs) == 2 and "Ignoring the prompt-embedding cache" in warnings[-1]
    assert torch.equal(_load(golden_dir, checkpoint).unet.prompt_embeds, reference) and len(runs) == 2
    # Valid safetensors with the wrong tensors: the same.
    save_file({"basecolor": torch.zeros(3, 3)}, str(cached))
    assert torch.equal(_load(golden_dir, checkpoint).unet.prompt_embeds, reference) and len(runs) == 3
    assert "not the expected tensors" in warnings[-1]
    # Turned off: nothing is read or written.
    monkeypatch.setenv("CHORD_CACHE_DIR", "")
    shutil.rmtree(cache)
    _load(golden_dir, checkpoint)
    assert len(runs) == 4 and not cache.exists()
    # A folder that cannot be made (a file is in the way): computed, with a warning, never an error.
    blocker = tmp_path / "blocker"
    blocker.write_text("not a folder")
    monkeypatch.setenv("CHORD_CACHE_DIR", str(blocker / "cache"))
    assert torch.equal(_load(golden_dir, checkpoint).unet.prompt_embeds, reference)
    assert "Could not write the prompt-embedding cache" in warnings[-1]
