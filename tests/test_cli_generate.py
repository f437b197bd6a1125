"""`chord generate`: a tiny random SDXL pipeline saved to a folder, run through the CLI in-process on the CPU."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from chord_pipeline import Material
from chord_pipeline.cli import main
from chord_pipeline.cli.generate import record_tiling, slugify
from chord_pipeline.models.tiny_models import tiny_sdxl, write_tiny_tokenizer

MAPS = ("basecolor", "normal", "height", "roughness", "metalness")


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    tokenizer_dir = write_tiny_tokenizer(tmp_path_factory.mktemp("tokenizer"))
    folder = tmp_path_factory.mktemp("tiny_sdxl")
    tiny_sdxl(tokenizer_dir).save_pretrained(folder)
    return folder


def _args(model: Path, out: Path, *extra: str, prompt: str = "red bricks") -> list[str]:
    return [
        "generate",
        prompt,
        "--model",
        str(model),
        "--steps",
        "2",
        "--size",
        "32",
        "--seed",
        "3",
        "--estimator",
        "classic",
        "--resolution",
        "0",
        "--device",
        "cpu",
        "--dtype",
        "float32",
        "--quiet",
        "--out",
        str(out),
        *extra,
    ]


def _write(path: Path, array: np.ndarray) -> Path:
    Image.fromarray(array).save(path)
    return path


def test_slugify():
    assert slugify("Red Bricks, wet!") == "red-bricks-wet"
    assert slugify("???") == "texture"
    assert len(slugify("word " * 40)) <= 48


def test_generate_writes_a_reproducible_material_folder(tiny_model, tmp_path, capsys):
    assert main(_args(tiny_model, tmp_path / "a")) == 0
    folder = tmp_path / "a" / "red-bricks-3"
    assert (folder / "texture.png").is_file()
    for name in MAPS:
        assert (folder / f"{name}.png").is_file()
    with Image.open(folder / "texture.png") as texture:
        assert texture.size == (32, 32)
    metadata = json.loads((folder / "material.json").read_text())["metadata"]
    assert metadata["seed"] == 3 and metadata["mode"] == "text" and metadata["subject"] == "red bricks"
    assert "red bricks" in metadata["prompt"]
    assert metadata["models"]["sdxl"] == str(tiny_model) and metadata["models"]["estimator"]["name"] == "classic"
    assert "written" in capsys.readouterr().out

    assert main(_args(tiny_model, tmp_path / "b")) == 0
    again = tmp_path / "b" / "red-bricks-3" / "texture.png"
    assert again.read_bytes() == (folder / "texture.png").read_bytes()
    # The folder exists: refused without --overwrite.
    assert main(_args(tiny_model, tmp_path / "a")) == 2


def test_generate_inpaint_mode(tiny_model, tmp_path):
    rng = np.random.default_rng(0)
    init = _write(tmp_path / "init.png", rng.integers(0, 256, (32, 32, 3), dtype=np.uint8))
    mask_array = np.zeros((32, 32), dtype=np.uint8)
    mask_array[8:24, 8:24] = 255
    mask = _write(tmp_path / "mask.png", mask_array)
    code = main(_args(tiny_model, tmp_path / "out", "--init", str(init), "--mask", str(mask), "--strength", "0.5"))
    assert code == 0
    metadata = json.loads((tmp_path / "out" / "red-bricks-3" / "material.json").read_text())["metadata"]
    assert metadata["mode"] == "inpaint" and metadata["strength"] == 0.5


@pytest.mark.parametrize(
    ("extra", "prompt", "option"),
    [
        ((), "  ", "PROMPT"),
        (("--reference", "REF", "--strength", "1.5"), "red bricks", "--strength"),
        (("--init", "REF", "--mask", "SMALL"), "red bricks", "--mask"),
        (("--size", "30"), "red bricks", "--size"),
        (("--control", "REF"), "red bricks", "--controlnet"),
    ],
)
def test_generate_bad_inputs_exit_2(tiny_model, tmp_path, capsys, extra, prompt, option):
    rng = np.random.default_rng(1)
    ref = _write(tmp_path / "ref.png", rng.integers(0, 256, (32, 32, 3), dtype=np.uint8))
    small = _write(tmp_path / "small.png", np.zeros((16, 16), dtype=np.uint8))
    extra = tuple(str(ref) if e == "REF" else str(small) if e == "SMALL" else e for e in extra)
    assert main(_args(tiny_model, tmp_path / "out", *extra, prompt=prompt)) == 2
    assert option in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_generate_missing_model_offline_exit_3(tmp_path, capsys, offline_hub):
    assert main(_args(Path("nobody/nothing"), tmp_path / "out")) == 3
    err = capsys.readouterr().err
    assert "'nobody/nothing'" in err and "HF_HUB_OFFLINE" in err and "GB" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_generate_with_the_hub_closed_fails_fast_naming_the_model(tmp_path, capsys, monkeypatch, closed_hub):
    """A firewall that blocks the hub, without HF_HUB_OFFLINE: a model that is not cached fails before diffusers is
    asked to load it (no retries), with exit 3 and the reason."""
    from chord_pipeline.pipelines.generation import ChordMaterialGenerator

    def no_load(*args, **kwargs):
        raise AssertionError("SDXL may not be loaded when the hub does not answer and it is not cached")

    monkeypatch.setattr(ChordMaterialGenerator, "from_pretrained", no_load)
    assert main(_args(Path("nobody/nothing"), tmp_path / "out")) == 3
    err = capsys.readouterr().err
    assert "the SDXL model 'nobody/nothing'" in err and closed_hub in err and "did not answer" in err
    assert "HF_HUB_OFFLINE=1" in err and "GB" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_generate_with_a_lora_changes_the_texture(tiny_model, tmp_path):
    """A random LoRA made with peft and saved the diffusers way loads through `--lora` (and is fused)."""
    from diffusers import StableDiffusionXLPipeline
    from peft import LoraConfig
    from peft.utils import get_peft_model_state_dict

    pipe = StableDiffusionXLPipeline.from_pretrained(tiny_model)
    pipe.unet.add_adapter(LoraConfig(r=4, lora_alpha=4, target_modules=["to_q", "to_v"]))
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for name, parameter in pipe.unet.named_parameters():
            if "lora_" in name:  # peft starts B at zero (a no-op LoRA): make both factors random
                parameter.copy_(torch.randn(parameter.shape, generator=generator) * 0.5)
    lora_dir = tmp_path / "lora"
    StableDiffusionXLPipeline.save_lora_weights(lora_dir, unet_lora_layers=get_peft_model_state_dict(pipe.unet))

    assert main(_args(tiny_model, tmp_path / "plain")) == 0
    assert main(_args(tiny_model, tmp_path / "lora_out", "--lora", str(lora_dir), "--lora-scale", "4")) == 0
    plain = np.asarray(Image.open(tmp_path / "plain" / "red-bricks-3" / "texture.png"), dtype=np.int16)
    with_lora = np.asarray(Image.open(tmp_path / "lora_out" / "red-bricks-3" / "texture.png"), dtype=np.int16)
    assert np.abs(plain - with_lora).max() > 0
    metadata = json.loads((tmp_path / "lora_out" / "red-bricks-3" / "material.json").read_text())["metadata"]
    assert metadata["models"]["loras"] == [str(lora_dir)]


def _material(texture: torch.Tensor) -> Material:
    """A material whose basecolor is `texture` `[3, H, W]`, marked tileable as a seamless generation's is."""
    flat = torch.full((1, *texture.shape[-2:]), 0.5)
    normal = torch.cat([flat, flat, torch.ones_like(flat)])
    return Material(basecolor=texture, normal=normal, height=flat, roughness=flat, metalness=flat, tileable=True)


def test_generated_materials_are_tileable_only_when_they_tile():
    from chord_pipeline.utils.image_ops import gaussian_blur, to_pil

    noise = gaussian_blur(torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(0)), 2.0, periodic=True)
    texture = ((noise - noise.min()) / (noise.max() - noise.min()))[0]  # tiles (seam score about 1)
    material = _material(texture)
    assert record_tiling(material, to_pil(texture), periodic_estimate=True).tiles
    assert material.tileable and material.metadata["tiling"]["input_seam_score"] < 1.5
    # A texture that does not tile (a crop, seam score about 3.8), or an estimator that does not wrap around: not
    # tileable, whatever the generation said.
    crop = texture[:, 10:50, 7:60]
    cropped = _material(crop)
    assert not record_tiling(cropped, to_pil(crop), periodic_estimate=True).tiles and not cropped.tileable
    assert not cropped.metadata["tiling"]["input_tileable"]
    record_tiling(material, to_pil(texture), periodic_estimate=False)
    assert not material.tileable and not material.metadata["tiling"]["periodic_estimate"]
