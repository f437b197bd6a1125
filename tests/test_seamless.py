"""Tests of `chord_pipeline.models.seamless`: circular padding makes tiny diffusers models tile, reversibly.

The models are tiny, randomly initialised (seeded) diffusers `AutoencoderKL` / `UNet2DConditionModel` instances built
in code. Equivariance under circular shifts (by multiples of the total stride) is exactly what tiling needs: each
check is also run with the switch off, or with only part of it on, to show that it can fail.
"""

from __future__ import annotations

import contextlib
import copy
import threading
from collections.abc import Callable
from types import SimpleNamespace

import pytest
import torch
import torch.nn.functional as F
from chord_support import tiny_vae
from diffusers import AutoencoderKL, DDPMScheduler, DiffusionPipeline, UNet2DConditionModel
from diffusers.models.downsampling import Downsample2D
from torch import nn

from chord_pipeline.models.seamless import (
    get_conv_padding,
    make_seamless,
    padding_scope,
    seamless_scope,
    set_conv_padding,
)

EQUIVARIANT_TOL = 1e-5
# A broken equivariance shows up as O(1) differences at the borders of these randomly initialised models.
BROKEN_MIN = 1e-3

VAE_BLOCKS = (8, 16)
UNET_BLOCKS = (8, 16)
# Every encoder block but the last halves the resolution; so does every UNet down block but the last.
VAE_STRIDE = 2 ** (len(VAE_BLOCKS) - 1)
UNET_STRIDE = 2 ** (len(UNET_BLOCKS) - 1)
IMAGE_SIZE = 32
LATENT_SIZE = IMAGE_SIZE // VAE_STRIDE
# Different shifts per axis, so a transposed roll would be caught too.
LATENT_SHIFT = (3, 5)
IMAGE_SHIFT = (LATENT_SHIFT[0] * VAE_STRIDE, LATENT_SHIFT[1] * VAE_STRIDE)
UNET_SHIFT = (2 * UNET_STRIDE, 3 * UNET_STRIDE)


def _tiny_unet() -> UNet2DConditionModel:
    torch.manual_seed(1)
    return UNet2DConditionModel(
        sample_size=8,
        in_channels=4,
        out_channels=4,
        block_out_channels=UNET_BLOCKS,
        layers_per_block=1,
        norm_num_groups=4,
        cross_attention_dim=8,
        attention_head_dim=2,
        down_block_types=("DownBlock2D", "CrossAttnDownBlock2D"),
        up_block_types=("CrossAttnUpBlock2D", "UpBlock2D"),
    ).eval()


@pytest.fixture
def vae() -> AutoencoderKL:
    return tiny_vae(VAE_BLOCKS)


@pytest.fixture
def unet() -> UNet2DConditionModel:
    return _tiny_unet()


def _image() -> torch.Tensor:
    generator = torch.Generator().manual_seed(2)
    return torch.rand(1, 3, IMAGE_SIZE, IMAGE_SIZE, generator=generator) * 2 - 1


def _latent() -> torch.Tensor:
    generator = torch.Generator().manual_seed(3)
    return torch.randn(1, 4, LATENT_SIZE, LATENT_SIZE, generator=generator)


def _encode(vae: AutoencoderKL) -> Callable[[torch.Tensor], torch.Tensor]:
    return lambda x: vae.encode(x).latent_dist.mean


def _decode(vae: AutoencoderKL) -> Callable[[torch.Tensor], torch.Tensor]:
    return lambda z: vae.decode(z).sample


def _denoise(unet: UNet2DConditionModel) -> Callable[[torch.Tensor], torch.Tensor]:
    generator = torch.Generator().manual_seed(4)
    context = torch.randn(1, 5, 8, generator=generator)
    return lambda z: unet(z, 10, encoder_hidden_states=context).sample


def _shift_error(
    fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, shift_in: tuple[int, int], shift_out: tuple[int, int]
) -> float:
    """Max |fn(roll(x)) - roll(fn(x))|: zero for a function equivariant to circular shifts."""
    with torch.no_grad():
        shifted_then_mapped = fn(torch.roll(x, shift_in, dims=(-2, -1)))
        mapped_then_shifted = torch.roll(fn(x), shift_out, dims=(-2, -1))
    return (shifted_then_mapped - mapped_then_shifted).abs().max().item()


def _hook_count(module: nn.Module) -> int:
    return sum(len(m._forward_pre_hooks) for m in module.modules())


# --- Shift equivariance ---------------------------------------------------------------------------------------------


def test_vae_encoder_is_shift_equivariant_only_when_seamless(vae):
    encode = _encode(vae)
    assert _shift_error(encode, _image(), IMAGE_SHIFT, LATENT_SHIFT) > BROKEN_MIN
    make_seamless(vae)
    assert _shift_error(encode, _image(), IMAGE_SHIFT, LATENT_SHIFT) < EQUIVARIANT_TOL


def test_vae_decoder_is_shift_equivariant_only_when_seamless(vae):
    decode = _decode(vae)
    assert _shift_error(decode, _latent(), LATENT_SHIFT, IMAGE_SHIFT) > BROKEN_MIN
    make_seamless(vae)
    assert _shift_error(decode, _latent(), LATENT_SHIFT, IMAGE_SHIFT) < EQUIVARIANT_TOL


def test_unet_is_shift_equivariant_only_when_seamless(unet):
    denoise = _denoise(unet)
    latent = _latent()
    assert _shift_error(denoise, latent, UNET_SHIFT, UNET_SHIFT) > BROKEN_MIN
    make_seamless(unet)
    assert _shift_error(denoise, latent, UNET_SHIFT, UNET_SHIFT) < EQUIVARIANT_TOL


def test_circular_convs_without_the_hand_pad_leave_the_encoder_seamed(vae):
    # Setting `padding_mode` alone (what generic "seamless" scripts do) misses `Downsample2D`'s hand-written zero pad:
    # the decoder, which has none, tiles; the encoder does not.
    set_conv_padding(vae, "circular", hand_pad=False)
    assert get_conv_padding(vae)["constant_hand_pads"] == 1
    assert _shift_error(_encode(vae), _image(), IMAGE_SHIFT, LATENT_SHIFT) > BROKEN_MIN
    assert _shift_error(_decode(vae), _latent(), LATENT_SHIFT, IMAGE_SHIFT) < EQUIVARIANT_TOL


def test_hand_pad_hook_is_exactly_circular_padding():
    # Pins the `Downsample2D` behaviour the hook relies on (zero pad by (0, 1, 0, 1), then the stride-2 conv): if
    # diffusers changes it, this fails.
    torch.manual_seed(5)
    down = Downsample2D(4, use_conv=True, padding=0).eval()
    x = torch.randn(2, 4, 6, 10)
    with torch.no_grad():
        assert torch.equal(down(x), down.conv(F.pad(x, (0, 1, 0, 1))))
        set_conv_padding(down, "circular")
        reference = F.conv2d(F.pad(x, (0, 1, 0, 1), mode="circular"), down.conv.weight, down.conv.bias, stride=2)
        assert torch.equal(down(x), reference)
        assert down(x).shape == (2, 4, 3, 5)


def test_reversed_padding_matches_padding_for_circular_mode(vae, unet):
    # Circular mode pads with `_reversed_padding_repeated_twice`, not `padding`: check the two agree on every conv.
    for model in (vae, unet):
        for conv in (m for m in model.modules() if isinstance(m, nn.Conv2d)):
            expected = [p for p in reversed(conv.padding) for _ in range(2)]
            assert list(conv._reversed_padding_repeated_twice) == expected


# --- Reversibility --------------------------------------------------------------------------------------------------


def _vae_outputs(vae: AutoencoderKL) -> tuple[torch.Tensor, torch.Tensor]:
    with torch.no_grad():
        return _encode(vae)(_image()), _decode(vae)(_latent())


def _assert_same_outputs(vae: AutoencoderKL, reference: AutoencoderKL) -> None:
    for got, expected in zip(_vae_outputs(vae), _vae_outputs(reference), strict=True):
        assert torch.equal(got, expected)


def test_context_manager_restores_bit_exactly(vae):
    pristine = copy.deepcopy(vae)
    with make_seamless(vae) as switch:
        assert get_conv_padding(vae)["zeros"] == 0
        seamless_latent = _encode(vae)(_image()).detach()
    assert switch.num_convs_switched == get_conv_padding(vae)["zeros"] > 0
    assert switch.num_hand_pads_switched == 1
    assert not torch.equal(seamless_latent, _vae_outputs(pristine)[0])
    assert get_conv_padding(vae) == get_conv_padding(pristine)
    assert _hook_count(vae) == 0
    _assert_same_outputs(vae, pristine)


def test_plain_calls_switch_on_and_off_bit_exactly(vae):
    pristine = copy.deepcopy(vae)
    make_seamless(vae)
    assert get_conv_padding(vae)["circular_hand_pads"] == 1
    off = make_seamless(vae, enabled=False)
    assert off.num_hand_pads_switched == 1
    assert get_conv_padding(vae) == get_conv_padding(pristine)
    _assert_same_outputs(vae, pristine)


def test_nesting_restores_each_level(vae):
    pristine = copy.deepcopy(vae)
    with make_seamless(vae):
        seamless = copy.deepcopy(get_conv_padding(vae))
        with make_seamless(vae) as inner:
            assert inner.num_convs_switched == inner.num_hand_pads_switched == 0
            with make_seamless(vae, enabled=False):
                assert get_conv_padding(vae) == get_conv_padding(pristine)
            assert get_conv_padding(vae) == seamless
        assert get_conv_padding(vae) == seamless
        assert _hook_count(vae) == 1
    _assert_same_outputs(vae, pristine)


def test_originally_circular_model_stays_circular(vae):
    set_conv_padding(vae, "circular")
    before = get_conv_padding(vae)
    with make_seamless(vae, enabled=False):
        assert get_conv_padding(vae)["circular"] == 0
    assert get_conv_padding(vae) == before
    assert _hook_count(vae) == 1


def test_other_padding_modes_are_restored():
    conv = nn.Conv2d(2, 2, 3, padding=1, padding_mode="reflect")
    with make_seamless(conv):
        assert conv.padding_mode == "circular"
    assert conv.padding_mode == "reflect"
    assert get_conv_padding(conv)["reflect"] == 1


def test_switching_is_idempotent(vae):
    for _ in range(3):
        set_conv_padding(vae, "circular")
        make_seamless(vae)
    down = next(m for m in vae.modules() if isinstance(m, Downsample2D))
    assert len(down.conv._forward_pre_hooks) == 1
    assert _hook_count(vae) == 1
    for _ in range(2):
        set_conv_padding(vae, "zeros")
    assert _hook_count(vae) == 0
    assert down._chord_seamless_hook is None


def test_replaced_downsampler_conv_is_hooked_afresh(vae):
    # A stale handle (the hooked conv was swapped out, as wrapping libraries do) must not count as a circular pad.
    make_seamless(vae)
    down = next(m for m in vae.modules() if isinstance(m, Downsample2D))
    old_conv = down.conv
    down.conv = nn.Conv2d(old_conv.in_channels, old_conv.out_channels, 3, stride=2)
    down.conv.load_state_dict(old_conv.state_dict())
    assert get_conv_padding(vae)["constant_hand_pads"] == 1
    set_conv_padding(vae, "circular")
    assert len(down.conv._forward_pre_hooks) == 1
    assert _shift_error(_encode(vae), _image(), IMAGE_SHIFT, LATENT_SHIFT) < EQUIVARIANT_TOL


def test_deepcopy_of_a_seamless_model_is_seamless_and_independent(vae):
    make_seamless(vae)
    clone = copy.deepcopy(vae)
    assert get_conv_padding(clone) == get_conv_padding(vae)
    assert _shift_error(_encode(clone), _image(), IMAGE_SHIFT, LATENT_SHIFT) < EQUIVARIANT_TOL
    set_conv_padding(clone, "zeros")
    assert get_conv_padding(vae)["circular_hand_pads"] == 1
    assert _shift_error(_encode(vae), _image(), IMAGE_SHIFT, LATENT_SHIFT) < EQUIVARIANT_TOL


# --- Coverage of conv variants --------------------------------------------------------------------------------------


class _LoraLikeConv(nn.Module):
    """Stand-in for a PEFT LoRA wrapper: a padded `base_layer` plus a low-rank conv pair with the same padding."""

    def __init__(self) -> None:
        super().__init__()
        self.base_layer = nn.Conv2d(2, 2, 3, padding=1)
        self.lora_A = nn.Conv2d(2, 1, 3, padding=1, bias=False)
        self.lora_B = nn.Conv2d(1, 2, 1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.base_layer(x) + self.lora_B(self.lora_A(x))


class _Conv2dSubclass(nn.Conv2d):
    pass


def test_wrapped_and_subclassed_convs_are_switched_and_transposed_convs_left_alone():
    torch.manual_seed(6)
    model = nn.Sequential(_LoraLikeConv(), _Conv2dSubclass(2, 2, 3, padding=1), nn.ConvTranspose2d(2, 2, 3, padding=1))
    set_conv_padding(model, "circular")
    assert model[0].base_layer.padding_mode == model[0].lora_A.padding_mode == "circular"
    assert model[1].padding_mode == "circular"
    # Torch only supports zero padding for transposed convolutions.
    assert model[2].padding_mode == "zeros"
    # The 1x1 `lora_B` has no padding: its mode does not matter and is left as is.
    assert model[0].lora_B.padding_mode == "zeros"
    assert get_conv_padding(model) == {
        "circular": 3,
        "zeros": 0,
        "unpadded": 1,
        "circular_hand_pads": 0,
        "constant_hand_pads": 0,
    }
    x = torch.randn(1, 2, 8, 8)
    with torch.no_grad():
        error = (model[:2](torch.roll(x, (3, 5), (-2, -1))) - torch.roll(model[:2](x), (3, 5), (-2, -1))).abs().max()
    assert error < EQUIVARIANT_TOL


def test_gradients_flow_through_the_hand_pad(vae):
    make_seamless(vae)
    image = _image().requires_grad_(True)
    vae.encode(image).latent_dist.mean.square().mean().backward()
    assert image.grad is not None and torch.isfinite(image.grad).all() and image.grad.abs().sum() > 0
    down = next(m for m in vae.modules() if isinstance(m, Downsample2D))
    assert down.conv.weight.grad is not None and torch.isfinite(down.conv.weight.grad).all()

    # The hooked layer's input gradient is that of an explicit circular pad followed by the conv.
    x = torch.randn(1, down.channels, 8, 8, requires_grad=True)
    down(x).sum().backward()
    x_ref = x.detach().clone().requires_grad_(True)
    F.conv2d(F.pad(x_ref, (0, 1, 0, 1), mode="circular"), down.conv.weight, down.conv.bias, stride=2).sum().backward()
    torch.testing.assert_close(x.grad, x_ref.grad)


# --- Pipelines ------------------------------------------------------------------------------------------------------


def _text_encoder() -> nn.Module:
    return nn.Sequential(nn.Conv2d(1, 1, 3, padding=1))


class _TinyPipeline(DiffusionPipeline):
    def __init__(self, unet, vae, scheduler, text_encoder):
        super().__init__()
        self.register_modules(unet=unet, vae=vae, scheduler=scheduler, text_encoder=text_encoder)


@pytest.fixture(params=["diffusers_pipeline", "components_object"])
def pipe(request, vae, unet):
    if request.param == "diffusers_pipeline":
        return _TinyPipeline(unet=unet, vae=vae, scheduler=DDPMScheduler(), text_encoder=_text_encoder())
    return SimpleNamespace(
        components={"unet": unet, "vae": vae, "scheduler": object(), "text_encoder": _text_encoder()}
    )


def test_pipeline_switches_unet_and_vae_but_not_the_text_encoder(pipe):
    unet, vae, text_encoder = (pipe.components[name] for name in ("unet", "vae", "text_encoder"))
    n_unet, n_vae = get_conv_padding(unet)["zeros"], get_conv_padding(vae)["zeros"]
    with make_seamless(pipe) as switch:
        assert switch.components == ["unet", "vae"]
        assert get_conv_padding(unet)["circular"] == n_unet
        assert get_conv_padding(vae)["circular"] == n_vae
        assert get_conv_padding(text_encoder)["circular"] == 0
        assert switch.num_convs_switched == n_unet + n_vae
        assert "vae.encoder.conv_in" in switch.changed_convs
        assert "vae.encoder.down_blocks.0.downsamplers.0 (hand pad)" in switch.changed
        assert repr(switch) == (
            f"make_seamless(components=['unet', 'vae'], enabled=True, convs_switched={n_unet + n_vae}, "
            "hand_pads_switched=1)"
        )
    assert get_conv_padding(unet)["circular"] == get_conv_padding(vae)["circular"] == 0
    assert "restored" in repr(switch)


def test_pipeline_components_restricts_the_switch(pipe):
    unet, vae, text_encoder = (pipe.components[name] for name in ("unet", "vae", "text_encoder"))
    with make_seamless(pipe, components=["vae"]) as switch:
        assert switch.components == ["vae"]
        assert get_conv_padding(vae)["zeros"] == 0
        assert get_conv_padding(unet)["circular"] == 0
    # An explicitly named component is switched even if it would be skipped by default.
    with make_seamless(pipe, components=["text_encoder"]):
        assert get_conv_padding(text_encoder)["circular"] == 1


# --- Errors ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda m: set_conv_padding(m, "reflect"), "mode"),
        (lambda m: set_conv_padding(m, "circular", hand_pad="yes"), "hand_pad"),
        (lambda m: set_conv_padding("not a module", "circular"), "module"),
        (lambda m: get_conv_padding(None), "module"),
        (lambda m: make_seamless(42), "target"),
        (lambda m: make_seamless(SimpleNamespace(components=[m])), "target"),
        (lambda m: make_seamless(m, enabled="yes"), "enabled"),
        (lambda m: make_seamless(m, components=["vae"]), "components"),
        (lambda m: make_seamless(SimpleNamespace(components={"vae": m}), components=["unet"]), "components"),
        (lambda m: make_seamless(SimpleNamespace(components={"vae": m}), components="vae"), "components"),
        (lambda m: make_seamless(SimpleNamespace(components={"s": object()}), components=["s"]), "components"),
    ],
)
def test_invalid_arguments_raise_value_error_naming_them(call, argument):
    with pytest.raises(ValueError, match=f"`{argument}`"):
        call(nn.Conv2d(1, 1, 3, padding=1))


@pytest.mark.parametrize("pads", [(1, 1, 1, 1), (0, 1, 0, 1), (2, 3, 1, 4), (5, 0, 0, 6)])
@pytest.mark.parametrize("layout", [torch.contiguous_format, torch.channels_last])
def test_periodic_pad_is_circular_padding_in_the_input_layout(pads, layout):
    from chord_pipeline.models.seamless import periodic_pad

    image = torch.randn(2, 3, 6, 7).to(memory_format=layout)
    padded = periodic_pad(image, pads)
    assert torch.equal(padded, F.pad(image, pads, mode="circular"))
    assert padded.is_contiguous(memory_format=layout)  # F.pad's circular mode returns contiguous whatever it gets
    with pytest.raises(ValueError, match="pads"):
        periodic_pad(image, (0, 8, 0, 0))


def test_circular_convs_keep_channels_last_and_switch_back_to_torchs_own_forward():
    conv = nn.Conv2d(3, 4, 3, padding=1)
    image = torch.randn(1, 3, 8, 8)
    reference = F.conv2d(F.pad(image, (1, 1, 1, 1), mode="circular"), conv.weight, conv.bias)
    set_conv_padding(conv, "circular")
    torch.testing.assert_close(conv(image), reference, rtol=0, atol=1e-6)
    conv.to(memory_format=torch.channels_last)
    assert conv(image.to(memory_format=torch.channels_last)).is_contiguous(memory_format=torch.channels_last)
    set_conv_padding(conv, "zeros")
    assert "_conv_forward" not in vars(conv)
    torch.testing.assert_close(conv(image), F.conv2d(image, conv.weight, conv.bias, padding=1), rtol=0, atol=1e-6)


# --- Padding for one call (padding_scope / seamless_scope) -----------------------------------------------------------


def _vae_round_trip(vae: AutoencoderKL) -> torch.Tensor:
    with torch.no_grad():
        return vae.decode(vae.encode(_image()).latent_dist.mean).sample


def test_scope_computes_what_the_in_place_switch_computes_and_switches_nothing(vae):
    plain = _vae_round_trip(vae)
    state = get_conv_padding(vae)
    with seamless_scope(vae):
        scoped = _vae_round_trip(vae)
        assert get_conv_padding(vae) == state  # the modules are not switched
    assert torch.equal(_vae_round_trip(vae), plain)  # after the block: as before, bit for bit
    with make_seamless(vae):
        switched = _vae_round_trip(vae)
    assert torch.equal(scoped, switched)
    encode = _encode(vae)
    with seamless_scope(vae):
        assert _shift_error(encode, _image(), IMAGE_SHIFT, LATENT_SHIFT) < EQUIVARIANT_TOL


def test_scope_overrides_an_in_place_switch_both_ways(vae):
    """A zero-padded call on a model switched to circular in place (hand pad included), and the other way round."""
    zeros = _vae_round_trip(vae)
    make_seamless(vae)
    circular = _vae_round_trip(vae)
    with seamless_scope(vae, enabled=False):
        assert torch.equal(_vae_round_trip(vae), zeros)
    make_seamless(vae, enabled=False)
    with seamless_scope(vae):
        assert torch.equal(_vae_round_trip(vae), circular)
    assert torch.equal(_vae_round_trip(vae), zeros)


def test_scopes_nest_and_restore_after_an_exception(vae):
    zeros, circular = _vae_round_trip(vae), None
    with seamless_scope(vae):
        circular = _vae_round_trip(vae)
        with seamless_scope(vae, enabled=False):
            assert torch.equal(_vae_round_trip(vae), zeros)
        assert torch.equal(_vae_round_trip(vae), circular)
    with pytest.raises(RuntimeError), seamless_scope(vae):
        raise RuntimeError
    assert torch.equal(_vae_round_trip(vae), zeros)


def test_a_scope_is_its_threads_own(vae):
    """Two threads on one model at once, one in a circular scope, one in none: each computes its own padding."""
    zeros = _vae_round_trip(vae)
    with make_seamless(vae):
        circular = _vae_round_trip(vae)
    inside, results = threading.Barrier(2), {}

    def run(name: str, scoped: bool) -> None:
        with seamless_scope(vae, enabled=scoped) if scoped else contextlib.nullcontext():
            inside.wait(10)  # both threads are in their block before either computes
            results[name] = _vae_round_trip(vae)
            inside.wait(10)

    threads = [threading.Thread(target=run, args=(name, name == "scoped")) for name in ("scoped", "plain")]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(60)
    assert torch.equal(results["scoped"], circular) and torch.equal(results["plain"], zeros)


def test_padding_scope_checks_its_arguments(vae):
    with pytest.raises(ValueError, match="`settings`"):
        with padding_scope(vae):
            pass
    with pytest.raises(ValueError, match="`mode`"):
        with padding_scope((vae, "reflect", False)):
            pass
    with pytest.raises(ValueError, match="`hand_pad`"):
        with padding_scope((vae, "circular", "yes")):
            pass
    with pytest.raises(ValueError, match="`enabled`"):
        seamless_scope(vae, enabled=1)
