"""Tests of `LegoUNet2DConditionModel`: the LEGO-conditioned UNet of Chord (paper section 4.2.1, eq. 2).

The model is built from the tiny UNet config of the reference vectors (`official_tiny/unet/config.json`) with random,
seeded weights. The per-target LEGO blocks start as copies of one block, so they are perturbed per target to make
the targets genuinely different networks.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from diffusers import UNet2DConditionModel
from safetensors import safe_open

from chord_pipeline.models.lego_unet import INPUT_KINDS, TARGETS, LegoUNet2DConditionModel

TIMESTEP = 999
# Our forward re-implements the stock UNet's: the same operations in the same order.
STOCK_TOL = 1e-5


def _numel(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.fixture(scope="module")
def unet_config(golden_dir: Path) -> dict:
    config = json.loads((golden_dir / "official_tiny" / "unet" / "config.json").read_text())
    return {key: value for key, value in config.items() if not key.startswith("_")}


@pytest.fixture(scope="module")
def model(unet_config: dict) -> LegoUNet2DConditionModel:
    torch.manual_seed(0)
    model = LegoUNet2DConditionModel(unet_config).eval()
    generator = torch.Generator().manual_seed(1)
    with torch.no_grad():
        # Make every target's blocks (initially deep copies of the same block) distinct.
        for target in model.targets:
            for block in (model.first_down_blocks[target], model.last_up_blocks[target]):
                for parameter in block.parameters():
                    parameter.add_(0.05 * torch.randn(parameter.shape, generator=generator))
        embeddings = {
            target: torch.randn(model.prompt_embeds.shape[1:], generator=generator) for target in model.targets
        }
    model.set_prompt_embeddings(embeddings)
    return model


@pytest.fixture(scope="module")
def latent() -> torch.Tensor:
    return torch.randn(1, 4, 8, 8, generator=torch.Generator().manual_seed(2))


def _run(model, target, conditions, **kwargs) -> torch.Tensor:
    with torch.no_grad():
        return model(target, conditions, TIMESTEP, **kwargs).sample


def _stock_unet(model: LegoUNet2DConditionModel, unet_config: dict, target: str) -> UNet2DConditionModel:
    """A stock diffusers UNet holding the LEGO model's body, the target's blocks, `conv_ins['render']` and the
    target's output conv."""
    stock = UNet2DConditionModel.from_config(unet_config).eval()
    last = len(stock.up_blocks) - 1
    state = dict(model.unet.state_dict())  # the body: its replaced slots are Identity and hold no keys
    parts = {
        "down_blocks.0.": model.first_down_blocks[target],
        f"up_blocks.{last}.": model.last_up_blocks[target],
        "conv_in.": model.conv_ins["render"],
        "conv_out.": model.conv_outs[target],
    }
    for prefix, module in parts.items():
        assert not any(key.startswith(prefix) for key in state), f"the body still holds {prefix}*"
        state.update({prefix + key: value for key, value in module.state_dict().items()})
    stock.load_state_dict(state, strict=True)
    return stock


# ---------------------------------------------------------------------------------------------------------------------
# Shapes and structure


@pytest.mark.parametrize("size", [(8, 8), (7, 5)])
def test_forward_shapes(model, size):
    z = torch.randn(2, 4, *size)
    for target in TARGETS:
        out = _run(model, target, {"render": z})
        assert out.shape == (2, 4, *size)
        assert torch.isfinite(out).all()
    # Two conditions, and an explicit prompt embedding.
    hidden = torch.randn(2, 77, model.config.unet_config["cross_attention_dim"])
    out = _run(model, "normal", {"render": z, "approxIrr": z}, encoder_hidden_states=hidden)
    assert out.shape == (2, 4, *size)


def test_layout_and_parameter_count(model, unet_config):
    assert model.targets == TARGETS and model.input_kinds == INPUT_KINDS
    body = model.unet
    # The slots the LEGO blocks replace hold nothing.
    for module in (body.conv_in, body.conv_out, body.down_blocks[0], body.up_blocks[-1]):
        assert isinstance(module, torch.nn.Identity)
    lego_parts = [model.conv_ins, model.conv_outs, model.first_down_blocks, model.last_up_blocks]
    assert _numel(model) == _numel(body) + sum(_numel(part) for part in lego_parts)

    # Against a stock UNet: its first down / last up block and conv in/out replaced by one copy per target/kind.
    stock = UNet2DConditionModel.from_config(unet_config)
    replaced = _numel(stock.down_blocks[0]) + _numel(stock.up_blocks[-1])
    expected = (
        _numel(stock)
        - replaced
        - _numel(stock.conv_in)
        - _numel(stock.conv_out)
        + len(INPUT_KINDS) * _numel(stock.conv_in)
        + len(TARGETS) * (_numel(stock.conv_out) + replaced)
    )
    assert _numel(model) == expected

    # Every parameter has its own storage: no target shares (or aliases) another's weights.
    pointers = [p.data_ptr() for p in model.parameters()]
    assert len(set(pointers)) == len(pointers) == len(list(model.named_parameters(remove_duplicate=False)))


def test_selecting_a_target_copies_no_weights(model, latent):
    def snapshot():
        return {name: (p.data_ptr(), p.detach().clone()) for name, p in model.named_parameters()}

    before = snapshot()
    for target in TARGETS + TARGETS[::-1]:
        _run(model, target, {"render": latent})
    after = snapshot()
    assert before.keys() == after.keys()
    for name, (pointer, value) in before.items():
        assert after[name][0] == pointer, f"{name} was reallocated"
        assert torch.equal(after[name][1], value), f"{name} changed"
    body = model.unet
    assert isinstance(body.down_blocks[0], torch.nn.Identity) and isinstance(body.up_blocks[-1], torch.nn.Identity)


def test_targets_give_different_outputs(model, latent):
    outputs = {target: _run(model, target, {"render": latent}) for target in TARGETS}
    for index, first in enumerate(TARGETS):
        for second in TARGETS[index + 1 :]:
            difference = (outputs[first] - outputs[second]).abs().max().item()
            assert difference > 1e-2, f"{first} vs {second}: max abs difference {difference:.3g}"


def test_conditions_are_averaged(model, latent):
    """Paper eq. 2: with `conv_ins['approxIrr']` equal to `conv_ins['render']` (an affine map, zero padded),
    `{render: z1, approxIrr: z2}` must equal `{render: (z1 + z2) / 2}` (a sum would give twice the features), and
    `{render: z, approxIrr: z}` must equal `{render: z}`."""
    z1 = latent
    z2 = torch.randn(latent.shape, generator=torch.Generator().manual_seed(3))
    saved = {key: value.clone() for key, value in model.conv_ins["approxIrr"].state_dict().items()}
    try:
        model.conv_ins["approxIrr"].load_state_dict(model.conv_ins["render"].state_dict())
        for target in ("normal",):
            pair = _run(model, target, {"render": z1, "approxIrr": z2})
            mean = _run(model, target, {"render": (z1 + z2) / 2})
            difference = (pair - mean).abs().max().item()
            assert difference < 1e-5, f"{target}: two conditions vs their mean: {difference:.3g}"
            same = _run(model, target, {"render": z1, "approxIrr": z1})
            single = _run(model, target, {"render": z1})
            assert (same - single).abs().max().item() < 1e-5
            summed = _run(model, target, {"render": z1 + z2})  # what a sum of the features would look like
            assert (pair - summed).abs().max().item() > 1e-3
    finally:
        model.conv_ins["approxIrr"].load_state_dict(saved)
    assert torch.equal(model.conv_ins["approxIrr"].weight, saved["weight"])


# ---------------------------------------------------------------------------------------------------------------------
# Equivalence with the stock diffusers UNet


@pytest.mark.parametrize(
    ("target", "size"),
    [("basecolor", (8, 8)), ("normal", (8, 8)), ("rou_met", (8, 8)), ("normal", (7, 5))],
    ids=["basecolor", "normal", "rou_met", "normal-odd-size"],
)
def test_matches_stock_unet(model, unet_config, target, size):
    """Our forward re-implements the stock `UNet2DConditionModel` exactly (odd sizes: the forward_upsample_size
    path)."""
    stock = _stock_unet(model, unet_config, target)
    z = torch.randn(1, 4, *size, generator=torch.Generator().manual_seed(4))
    hidden = model.prompt_embedding(target, 1)
    with torch.no_grad():
        expected = stock(z, TIMESTEP, encoder_hidden_states=hidden).sample
    ours = _run(model, target, {"render": z})
    difference = (ours - expected).abs().max().item()
    scale = expected.abs().max().item()
    assert scale > 1e-2, "degenerate test: the stock output is ~0"
    assert difference < STOCK_TOL, f"{target} {size}: LEGO vs stock UNet max abs {difference:.3g} (scale {scale:.3g})"


# ---------------------------------------------------------------------------------------------------------------------
# Serialisation


def test_save_and_load_round_trip(model, latent, tmp_path):
    """The weights and the `prompt_embeds` buffer come back bit for bit. The outputs agree to float rounding only
    (measured: ~6e-7 max abs): `from_pretrained` leaves the tensors 8-byte aligned inside the loaded buffer, and the
    CPU BLAS takes another code path for unaligned operands (a 64-byte aligned copy of the same weights gives
    bit-identical outputs)."""
    model.save_pretrained(tmp_path)
    weights = tmp_path / "diffusion_pytorch_model.safetensors"
    assert weights.is_file()
    with safe_open(str(weights), "pt") as file:
        assert "prompt_embeds" in file.keys()
        assert torch.equal(file.get_tensor("prompt_embeds"), model.prompt_embeds)
    loaded = LegoUNet2DConditionModel.from_pretrained(tmp_path).eval()
    assert loaded.targets == model.targets and loaded.input_kinds == model.input_kinds
    assert loaded.config.unet_config == model.config.unet_config
    assert torch.equal(loaded.prompt_embeds, model.prompt_embeds)
    assert model.prompt_embeds.abs().sum() > 0  # the stored embeddings, not the zero initial buffer
    original, restored = model.state_dict(), loaded.state_dict()
    assert original.keys() == restored.keys()
    for key, value in original.items():
        assert torch.equal(restored[key], value), key
    for target in TARGETS:
        difference = (_run(loaded, target, {"render": latent}) - _run(model, target, {"render": latent})).abs().max()
        assert difference.item() < 1e-5, f"{target}: outputs after the round trip differ by {difference.item():.3g}"


# ---------------------------------------------------------------------------------------------------------------------
# Errors


def test_bad_target(model, latent):
    with pytest.raises(ValueError, match="`target`"):
        _run(model, "height", {"render": latent})
    with pytest.raises(ValueError, match="`target`"):
        model.prompt_embedding("albedo")


def test_unknown_condition_kind(model, latent):
    with pytest.raises(ValueError, match="`conditions`.*depth"):
        _run(model, "basecolor", {"render": latent, "depth": latent})


def test_empty_conditions(model):
    with pytest.raises(ValueError, match="`conditions`"):
        _run(model, "basecolor", {})


def test_bad_constructor_arguments(unet_config):
    with pytest.raises(ValueError, match="`unet_config`"):
        LegoUNet2DConditionModel({**unet_config, "class_embed_type": "timestep"})
    with pytest.raises(ValueError, match="`input_kinds`"):
        LegoUNet2DConditionModel(unet_config, input_kinds=())


def test_set_prompt_embeddings_needs_every_target(model):
    with pytest.raises(ValueError, match="`embeddings`"):
        model.set_prompt_embeddings({"basecolor": model.prompt_embeds[0]})
