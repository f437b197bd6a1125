"""Texture generation with the stock SDXL pipelines (`ChordMaterialGenerator`), on tiny random components, offline.

The components are built in code (seeded): a two-level SDXL UNet (`text_time` added embeddings), two tiny CLIP text
encoders, a two-level VAE (scale factor 2) and a CLIP tokenizer written to a temporary folder with a byte-level vocab
and no merges. The key check is seamlessness: with circular padding on, the whole stock pipeline (text encoding,
Euler sampling with classifier-free guidance, VAE decoding; for inpainting also the VAE encoding and the mask
blending) is equivariant to circular shifts of its inputs, so the texture tiles.
"""

from __future__ import annotations

import copy

import numpy as np
import PIL.Image
import pytest
import torch
from concurrency import run_at_once
from diffusers import (
    ControlNetModel,
)

from chord_pipeline.materials import Material
from chord_pipeline.models.seamless import get_conv_padding
from chord_pipeline.models.tiny_models import (
    LATENT,
    SIZE,
    VAE_SCALE,
    attach_tiny_ip_adapter,
    tiny_sdxl,
    write_tiny_tokenizer,
)
from chord_pipeline.pipelines.generation import (
    DEFAULT_NEGATIVE_PROMPT,
    TEXTURE_PROMPT_TEMPLATE,
    ChordMaterialGenerator,
    GenerationOutput,
    build_prompt,
)

LATENT_SHIFT = 2  # a multiple of the UNet's total stride (2: two levels)
IMAGE_SHIFT = LATENT_SHIFT * VAE_SCALE
STEPS = 2


@pytest.fixture(scope="module")
def tokenizer_dir(tmp_path_factory):
    return write_tiny_tokenizer(tmp_path_factory.mktemp("tiny_clip_tokenizer"))


@pytest.fixture
def base(tokenizer_dir):
    return tiny_sdxl(tokenizer_dir)


@pytest.fixture
def generator(base):
    return ChordMaterialGenerator(base)


def _latents(seed: int = 0) -> torch.Tensor:
    return torch.randn(1, 4, LATENT, LATENT, generator=torch.Generator().manual_seed(seed))


def _image(seed: int = 1) -> torch.Tensor:
    return torch.rand(1, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(seed))


def _mask() -> torch.Tensor:
    mask = torch.zeros(SIZE, SIZE)
    mask[4:20, 8:28] = 1.0  # a block, so shifting it does matter
    return mask


SMALL = {"height": SIZE, "width": SIZE, "num_inference_steps": STEPS, "seed": 0}


def _roll(x: torch.Tensor, shift: int) -> torch.Tensor:
    return torch.roll(x, (shift, shift), dims=(-2, -1))


# --- Prompts --------------------------------------------------------------------------------------------------------


def test_build_prompt_fills_the_template():
    prompt = build_prompt("  weathered oak planks ")
    assert prompt == TEXTURE_PROMPT_TEMPLATE.replace("{subject}", "weathered oak planks")
    assert "top-left" in prompt and "top-down" in prompt
    assert build_prompt("moss", "a {subject} texture, {weight:1.2}") == "a moss texture, {weight:1.2}"
    assert "watermark" in DEFAULT_NEGATIVE_PROMPT and "perspective" in DEFAULT_NEGATIVE_PROMPT


@pytest.mark.parametrize(
    ("subject", "template", "name"),
    [
        ("", TEXTURE_PROMPT_TEMPLATE, "prompt"),
        ("   ", TEXTURE_PROMPT_TEMPLATE, "prompt"),
        ("moss", "no slot", "template"),
    ],
)
def test_build_prompt_rejects_bad_inputs(subject, template, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        build_prompt(subject, template)


# --- Seamlessness ---------------------------------------------------------------------------------------------------


def _text_shift_error(generator: ChordMaterialGenerator, seamless: bool) -> float:
    latents = _latents()
    kwargs = {**SMALL, "output_type": "pt", "seamless": seamless}
    image = generator.generate_texture("oak", latents=latents, **kwargs)
    shifted = generator.generate_texture("oak", latents=_roll(latents, LATENT_SHIFT), **kwargs)
    assert image.shape == (1, 3, SIZE, SIZE)
    return (shifted - _roll(image, IMAGE_SHIFT)).abs().max().item()


def test_shifting_the_noise_shifts_the_texture_only_when_seamless(generator):
    assert _text_shift_error(generator, seamless=True) < 1e-4
    assert _text_shift_error(generator, seamless=False) > 1e-3


def _inpaint_shift_error(generator: ChordMaterialGenerator, seamless: bool) -> float:
    latents, image, mask = _latents(), _image(), _mask()
    kwargs = {**SMALL, "output_type": "pt", "seamless": seamless, "strength": 1.0}
    out = generator.generate_texture("oak", init_image=image, mask=mask, latents=latents, **kwargs)
    shifted = generator.generate_texture(
        "oak",
        init_image=_roll(image, IMAGE_SHIFT),
        mask=_roll(mask, IMAGE_SHIFT),
        latents=_roll(latents, LATENT_SHIFT),
        **kwargs,
    )
    return (shifted - _roll(out, IMAGE_SHIFT)).abs().max().item()


def test_inpainting_is_shift_equivariant_only_when_seamless(generator):
    assert _inpaint_shift_error(generator, seamless=True) < 1e-4
    assert _inpaint_shift_error(generator, seamless=False) > 1e-3


def test_the_seamless_switch_is_reversible(base):
    untouched = ChordMaterialGenerator(copy.deepcopy(base))
    generator = ChordMaterialGenerator(base)
    kwargs = {**SMALL, "output_type": "pt", "latents": _latents()}
    circular = generator.generate_texture("oak", seamless=True, **kwargs)
    for module in (base.unet, base.vae):
        counts = get_conv_padding(module)
        assert counts["circular"] == 0 and counts["circular_hand_pads"] == 0
    after = generator.generate_texture("oak", seamless=False, **kwargs)
    reference = untouched.generate_texture("oak", seamless=False, **kwargs)
    assert torch.equal(after, reference)
    assert not torch.equal(circular, reference)


# --- Pipelines ------------------------------------------------------------------------------------------------------


def test_derived_pipelines_share_the_base_weights(generator, base):
    for pipeline in (generator.img2img, generator.inpaint):
        assert pipeline is not base
        assert pipeline.unet is base.unet
        assert pipeline.vae is base.vae
        assert pipeline.text_encoder_2 is base.text_encoder_2
    assert generator.img2img is generator.img2img  # derived once
    assert generator.pipeline_for("text") is base
    assert type(generator.img2img).__name__ == "StableDiffusionXLImg2ImgPipeline"
    assert type(generator.inpaint).__name__ == "StableDiffusionXLInpaintPipeline"


def test_controlnet_pipeline_shares_weights_and_runs(base):
    torch.manual_seed(2)
    controlnet = ControlNetModel.from_unet(base.unet, conditioning_embedding_out_channels=(8, 16)).eval()
    generator = ChordMaterialGenerator(base, controlnet=controlnet)
    pipeline = generator.controlnet_pipeline
    assert pipeline.unet is base.unet and pipeline.controlnet is controlnet
    texture = generator.generate_texture("oak", control_image=_image(), controlnet_conditioning_scale=0.5, **SMALL)
    assert isinstance(texture, PIL.Image.Image) and texture.size == (SIZE, SIZE)
    assert get_conv_padding(controlnet)["circular"] == 0
    with pytest.raises(ValueError, match="`control_image`"):
        generator.generate_texture("oak", control_image=_image()[..., :16, :], **SMALL)


def _controlnet_shift_error(generator: ChordMaterialGenerator, seamless: bool) -> float:
    latents, control = _latents(), _image(3)
    kwargs = {**SMALL, "output_type": "pt", "seamless": seamless, "controlnet_conditioning_scale": 1.0}
    out = generator.generate_texture("oak", control_image=control, latents=latents, **kwargs)
    shifted = generator.generate_texture(
        "oak", control_image=_roll(control, IMAGE_SHIFT), latents=_roll(latents, LATENT_SHIFT), **kwargs
    )
    return (shifted - _roll(out, IMAGE_SHIFT)).abs().max().item()


def test_controlnet_generation_is_shift_equivariant_only_when_seamless(base):
    # Shift the control image and the noise together: with the switch on (ControlNet convolutions included), the
    # texture shifts with them.
    torch.manual_seed(2)
    controlnet = ControlNetModel.from_unet(base.unet, conditioning_embedding_out_channels=(8, 16)).eval()
    generator = ChordMaterialGenerator(base, controlnet=controlnet)
    assert _controlnet_shift_error(generator, seamless=True) < 1e-4
    assert _controlnet_shift_error(generator, seamless=False) > 1e-3
    result = generator("oak", control_image=_image(3), **SMALL)  # the mode runs end to end into a Material
    assert result.mode == "controlnet" and result.material.size == (SIZE, SIZE)
    assert result.material.metadata["mode"] == "controlnet"


@pytest.mark.parametrize("mode", ["text", "img2img", "inpaint"])
def test_each_mode_gives_a_material(generator, mode):
    inputs = {
        "text": {},
        "img2img": {"reference_image": PIL.Image.new("RGB", (48, 40), (120, 90, 60)), "strength": 0.5},
        "inpaint": {"init_image": _image(), "mask": _mask().numpy()},
    }[mode]
    result = generator("oak planks", **SMALL, **inputs)
    assert isinstance(result, GenerationOutput)
    assert result.mode == mode and result.seed == 0
    assert result.prompt == build_prompt("oak planks")
    assert result.negative_prompt == DEFAULT_NEGATIVE_PROMPT
    assert isinstance(result.texture, PIL.Image.Image) and result.texture.size == (SIZE, SIZE)
    material = result.material
    assert isinstance(material, Material) and material.size == (SIZE, SIZE) and material.tileable
    metadata = material.metadata
    assert metadata["mode"] == mode and metadata["seed"] == 0 and metadata["steps"] == STEPS
    assert metadata["prompt"] == result.prompt and metadata["negative_prompt"] == DEFAULT_NEGATIVE_PROMPT
    assert metadata["guidance"] == 5.0 and metadata["estimator"] == "classic (no weights)"
    assert "model" in metadata
    if mode == "img2img":
        assert metadata["strength"] == 0.5


def test_seeds_reproduce_and_are_drawn_when_missing(generator):
    kwargs = {"height": SIZE, "width": SIZE, "num_inference_steps": STEPS, "output_type": "np"}
    first = generator.generate_texture("oak", seed=7, **kwargs)
    assert generator.last_seed == 7
    np.testing.assert_array_equal(first, generator.generate_texture("oak", seed=7, **kwargs))
    drawn_image = generator.generate_texture("oak", seed=None, **kwargs)
    drawn = generator.last_seed
    assert isinstance(drawn, int) and 0 <= drawn < 2**32
    np.testing.assert_array_equal(drawn_image, generator.generate_texture("oak", seed=drawn, **kwargs))


def test_callback_and_custom_estimator(base):
    calls = []

    class Estimator:
        def __init__(self):
            from chord_pipeline.pipelines.classic import ClassicChordEstimator

            self.inner = ClassicChordEstimator()

        def __call__(self, image, output_type="pt", **kwargs):
            assert isinstance(image, torch.Tensor) and image.shape == (1, 3, SIZE, SIZE)
            return self.inner(image, output_type=output_type, **kwargs)

    def callback(pipeline, step, timestep, callback_kwargs):
        calls.append(step)
        return callback_kwargs

    generator = ChordMaterialGenerator(base, estimator=Estimator(), model_id="tiny-sdxl")
    result = generator("oak", callback_on_step_end=callback, template=None, negative_prompt="", **SMALL)
    assert calls == list(range(STEPS))
    assert result.prompt == "oak" and result.negative_prompt is None
    assert result.material.metadata["estimator"] == "Estimator"
    assert result.material.metadata["model"] == "tiny-sdxl"


# --- Validation -----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "name"),
    [
        ({"prompt": ""}, "prompt"),
        ({"prompt": "  "}, "prompt"),
        ({"prompt": " ", "template": None}, "prompt"),
        ({"template": "oak"}, "template"),
        ({"height": 30}, "height"),
        ({"width": 0}, "width"),
        ({"num_inference_steps": 0}, "num_inference_steps"),
        ({"seed": -1}, "seed"),
        ({"reference_image": _image(), "strength": 0.0}, "strength"),
        ({"reference_image": _image(), "strength": 1.5}, "strength"),
        ({"strength": 0.5}, "strength"),
        ({"init_image": _image(), "mask": torch.ones(16, 16)}, "mask"),
        ({"init_image": _image()}, "mask"),
        ({"mask": torch.ones(SIZE, SIZE)}, "init_image"),
        ({"init_image": _image(), "mask": torch.ones(SIZE, SIZE), "reference_image": _image()}, "init_image"),
        ({"control_image": _image()}, "control_image"),
        ({"latents": torch.zeros(1, 4, 8, 8)}, "latents"),
        ({"output_type": "latent"}, "output_type"),
        ({"ip_adapter_scale": 0.5, "ip_adapter_image": _image()}, "ip_adapter_scale"),
    ],
)
def test_bad_inputs_name_the_argument(generator, overrides, name):
    kwargs = {"prompt": "oak", **SMALL, **overrides}
    with pytest.raises(ValueError, match=f"`{name}`"):
        generator.generate_texture(**kwargs)


def test_from_pretrained_loads_a_saved_folder(base, tmp_path):
    base.save_pretrained(tmp_path / "tiny-sdxl")
    generator = ChordMaterialGenerator.from_pretrained(str(tmp_path / "tiny-sdxl"), device="cpu")
    assert generator.model_id == str(tmp_path / "tiny-sdxl")
    generator.set_progress_bar_config(disable=True)
    kwargs = {**SMALL, "output_type": "pt", "latents": _latents()}
    loaded = generator.generate_texture("oak", **kwargs)
    torch.testing.assert_close(loaded, ChordMaterialGenerator(base).generate_texture("oak", **kwargs))


def test_constructor_validates(base):
    with pytest.raises(ValueError, match="`base_pipeline`"):
        ChordMaterialGenerator(object())
    with pytest.raises(ValueError, match="`estimator`"):
        ChordMaterialGenerator(base, estimator=3)


def _attach_random_ip_adapter(base) -> PIL.Image.Image:
    """Loads a random IP-Adapter into `base` (`attach_tiny_ip_adapter`); returns a reference image for it."""
    attach_tiny_ip_adapter(base)
    noise = torch.rand(32, 32, 3, generator=torch.Generator().manual_seed(5))
    return PIL.Image.fromarray((noise * 255).byte().numpy())


def test_ip_adapter_scale_zero_equals_no_adapter(base):
    generator = ChordMaterialGenerator(base)
    kwargs = {**SMALL, "output_type": "pt", "latents": _latents()}
    without = generator.generate_texture("oak", **kwargs)
    reference = _attach_random_ip_adapter(base)
    at_zero = generator.generate_texture("oak", ip_adapter_image=reference, ip_adapter_scale=0.0, **kwargs)
    at_one = generator.generate_texture("oak", ip_adapter_image=reference, ip_adapter_scale=1.0, **kwargs)
    assert (at_zero - without).abs().max().item() < 1e-5
    assert (at_one - without).abs().max().item() > 1e-3


def test_derived_pipelines_follow_the_progress_bar_settings(generator):
    generator.set_progress_bar_config(disable=True)
    assert generator.img2img._progress_bar_config == {"disable": True}
    assert generator.inpaint._progress_bar_config == {"disable": True}


def test_zero_denoising_steps_is_an_argument_error(generator):
    with pytest.raises(ValueError, match="`num_inference_steps` x `strength`"):
        generator.generate_texture(
            "oak", reference_image=_image(), strength=0.3, **{**SMALL, "num_inference_steps": 2}
        )


def _controlnet(base, seed: int) -> ControlNetModel:
    torch.manual_seed(seed)
    return ControlNetModel.from_unet(base.unet, conditioning_embedding_out_channels=(8, 16)).eval()


def _every_mode(generator: ChordMaterialGenerator, controlnet: ControlNetModel) -> dict[str, torch.Tensor]:
    """One plain request of each mode (no reference image for an IP-Adapter), seeded."""
    kwargs = {**SMALL, "output_type": "pt", "seed": 7}
    return {
        "text": generator.generate_texture("oak", latents=_latents(), **kwargs),
        "img2img": generator.generate_texture("oak", reference_image=_image(2), **kwargs),
        "inpaint": generator.generate_texture("oak", init_image=_image(3), mask=_mask(), **kwargs),
        "controlnet": generator.generate_texture("oak", control_image=_image(4), controlnet=controlnet, **kwargs),
    }


def test_a_style_request_leaves_every_later_request_as_if_there_had_been_none(tokenizer_dir):
    """After a request conditioned on a reference image through the IP-Adapter, plain requests of every mode give
    the textures of a generator that never had an adapter (within 1e-5), and the scale of one styled request does
    not carry over to the next (every call sets its own; no scale means 1)."""
    never_styled = _every_mode(
        ChordMaterialGenerator(tiny_sdxl(tokenizer_dir)), _controlnet(tiny_sdxl(tokenizer_dir), 9)
    )
    base = tiny_sdxl(tokenizer_dir)
    generator, controlnet = ChordMaterialGenerator(base), _controlnet(base, 9)
    reference = _attach_random_ip_adapter(base)
    kwargs = {**SMALL, "output_type": "pt", "latents": _latents()}
    styled_half = generator.generate_texture("oak", ip_adapter_image=reference, ip_adapter_scale=0.5, **kwargs)
    after = _every_mode(generator, controlnet)
    for mode, texture in never_styled.items():
        assert (after[mode] - texture).abs().max().item() < 1e-5, mode
    styled_default = generator.generate_texture("oak", ip_adapter_image=reference, **kwargs)
    styled_one = generator.generate_texture("oak", ip_adapter_image=reference, ip_adapter_scale=1.0, **kwargs)
    assert torch.equal(styled_default, styled_one)
    assert (styled_half - styled_one).abs().max().item() > 1e-3  # the scale mattered, and was not kept
    assert torch.equal(
        generator.generate_texture("oak", ip_adapter_image=reference, ip_adapter_scale=0.5, **kwargs), styled_half
    )


def test_the_controlnet_is_an_argument_of_the_call_and_requests_can_run_at_once(base):
    """Two ControlNets on one generator, the default never swapped; two requests on two threads at once (one
    seamless with one ControlNet, one not seamless with the other) each give what they give alone, and the shared
    modules are left unswitched."""
    first, second = _controlnet(base, 11), _controlnet(base, 12)
    generator = ChordMaterialGenerator(base, controlnet=first)
    kwargs = {**SMALL, "output_type": "pt", "seed": 3, "control_image": _image(6)}
    requests = {
        "first, seamless": {**kwargs, "controlnet": first, "seamless": True},
        "second, not seamless": {**kwargs, "controlnet": second, "seamless": False},
    }
    alone = {name: generator.generate_texture("oak", **request) for name, request in requests.items()}
    assert (alone["first, seamless"] - alone["second, not seamless"]).abs().max().item() > 1e-3
    assert generator.controlnet is first
    before = {name: get_conv_padding(module) for name, module in (("unet", base.unet), ("vae", base.vae))}

    results, errors = run_at_once(
        {
            name: (lambda request=request: generator.generate_texture("oak", **request))
            for name, request in requests.items()
        }
    )
    assert not errors, errors
    for name in requests:
        assert torch.equal(results[name], alone[name]), name
    assert generator.controlnet is first
    assert {name: get_conv_padding(module) for name, module in (("unet", base.unet), ("vae", base.vae))} == before
    with pytest.raises(ValueError, match="`controlnet`"):
        generator.generate_texture("oak", controlnet=second, **SMALL)
