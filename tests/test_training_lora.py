"""Tests of the SDXL texture LoRA training of the generation stage (`train_text_to_texture_lora_sdxl`, issue 7).

- The captioned library: materials rendered under Chord's top-left light, their captions, the light-safe
  augmentations (wrap-around crops, transposes) of `TextureCaptionDataset`.
- The script on tiny random SDXL components: a few steps train the LoRA, which is saved the diffusers way, loads into
  the generation pipeline (`ChordMaterialGenerator`) with the trained values, and changes its textures.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from PIL import Image
from safetensors.torch import load_file
from training_support import straight_and_resumed

from chord_pipeline.cli import main as cli_main
from chord_pipeline.data import ProceduralMaterialDataset, render_training_image
from chord_pipeline.evaluation.lights import chord_light
from chord_pipeline.materials import Material
from chord_pipeline.models.tiny_models import tiny_sdxl
from chord_pipeline.pipelines.generation import ChordMaterialGenerator
from chord_pipeline.pipelines.generation.prompts import TEXTURE_PROMPT_TEMPLATE
from chord_pipeline.training.data import LIBRARY_METADATA, TextureCaptionDataset, render_texture_library
from chord_pipeline.training.train_text_to_texture_lora_sdxl import (
    main,
    min_snr_weights,
    parse_args,
    prompt_for,
    sdxl_time_ids,
)

pytestmark = pytest.mark.usefixtures("one_thread")

SIZE = 32


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny-sdxl") / "model"
    tiny_sdxl().save_pretrained(folder)
    return folder


def _png(path) -> torch.Tensor:
    return torch.from_numpy(np.asarray(Image.open(path), dtype=np.float32) / 255.0).permute(2, 0, 1)


def test_procedural_library_is_rendered_under_the_chord_light(tmp_path):
    """Each image is its material rendered by the reference renderer under the top-left light (8-bit), captioned
    with the procedural caption."""
    folder = render_texture_library("procedural", tmp_path / "library", resolution=SIZE, num_materials=3, seed=5)
    lines = [json.loads(line) for line in (folder / LIBRARY_METADATA).read_text().splitlines()]
    dataset = ProceduralMaterialDataset(3, size=SIZE, seed=5, augment=False)
    assert [line["file_name"] for line in lines] == ["00000.png", "00001.png", "00002.png"]
    for index, line in enumerate(lines):
        item = dataset[index]
        assert line["text"] == item["caption"] and line["family"] == item["family"]
        maps = {name: item[name][None] for name in ("basecolor", "normal", "roughness", "metalness")}
        expected = render_training_image(maps, light=chord_light(135.0)).image[0]
        assert (_png(folder / line["file_name"]) - expected).abs().max() <= 0.5 / 255 + 1e-6


def test_folder_library_takes_the_caption_file(tmp_path):
    generator = torch.Generator().manual_seed(0)
    maps = {
        name: torch.rand(3 if name in ("basecolor", "normal") else 1, 40, 40, generator=generator)
        for name in ("basecolor", "normal", "height", "roughness", "metalness")
    }
    for name in ("oak", "slate"):
        Material(**maps, tileable=True).save(tmp_path / "materials" / "wood" / name)
    (tmp_path / "materials" / "wood" / "oak" / "caption.txt").write_text("weathered oak planks\n")
    folder = render_texture_library(tmp_path / "materials", tmp_path / "library", resolution=SIZE, num_materials=5)
    lines = [json.loads(line) for line in (folder / LIBRARY_METADATA).read_text().splitlines()]
    assert [line["text"] for line in lines] == ["weathered oak planks", "slate"]
    assert _png(folder / "00000.png").shape == (3, SIZE, SIZE)
    with pytest.raises(ValueError, match="`source`"):
        render_texture_library(tmp_path / "nowhere", tmp_path / "other")


def test_caption_dataset_crops_wrap_and_transposes_keep_the_light(tmp_path):
    """Crops are cyclic shifts of the tileable texture (same pixels), transposes the only mirror image used, and
    an item depends on (seed, index) only."""
    folder = tmp_path / "library"
    folder.mkdir()
    texture = np.random.default_rng(0).integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    Image.fromarray(texture).save(folder / "a.png")
    (folder / LIBRARY_METADATA).write_text(json.dumps({"file_name": "a.png", "text": "red bricks"}) + "\n")
    original = torch.from_numpy(texture.astype(np.float32) / 255.0).permute(2, 0, 1)
    seen_transposed = seen_plain = False
    for seed in range(12):
        item = TextureCaptionDataset(folder, resolution=SIZE, seed=seed)[0]
        assert item["caption"] == "red bricks" and item["pixel_values"].shape == (3, SIZE, SIZE)
        assert torch.equal(item["pixel_values"], TextureCaptionDataset(folder, SIZE, seed)[0]["pixel_values"])
        found = None
        for transposed in (False, True):
            candidate = original.transpose(-2, -1) if transposed else original
            for top in range(SIZE):
                for left in range(SIZE):
                    if torch.equal(torch.roll(candidate, (-top, -left), (-2, -1)), item["pixel_values"]):
                        found = transposed
                        break
                if found is not None:
                    break
            if found is not None:
                break
        assert found is not None, seed  # a cyclic shift of the texture or of its transpose, nothing else
        seen_transposed |= found
        seen_plain |= not found
    assert seen_transposed and seen_plain
    larger = TextureCaptionDataset(folder, resolution=16, seed=0)[0]["pixel_values"]
    assert larger.shape == (3, 16, 16)
    (folder / LIBRARY_METADATA).write_text(json.dumps({"file_name": "missing.png", "text": "x"}) + "\n")
    with pytest.raises(ValueError, match="does not exist"):
        TextureCaptionDataset(folder)


def test_prompts_and_micro_conditioning():
    assert prompt_for("red bricks", None) == TEXTURE_PROMPT_TEMPLATE.replace("{subject}", "red bricks")
    assert prompt_for("red bricks", "none") == "red bricks"
    assert prompt_for("red bricks", "a photo of {subject}") == "a photo of red bricks"
    ids = sdxl_time_ids(64, 2, torch.device("cpu"), torch.float32)
    assert ids.tolist() == [[64, 64, 0, 0, 64, 64]] * 2
    snr = torch.tensor([0.5, 5.0, 50.0])
    assert torch.allclose(min_snr_weights(snr, 5.0, "epsilon"), torch.tensor([1.0, 1.0, 0.1]))
    assert torch.allclose(min_snr_weights(snr, 5.0, "v_prediction"), torch.tensor([0.5 / 1.5, 5.0 / 6.0, 5.0 / 51.0]))


def test_parse_args_names_the_bad_argument(tiny_model, capsys):
    with pytest.raises(SystemExit):
        parse_args(["--pretrained_model_name_or_path", str(tiny_model)])
    assert "exactly one of `--train_data`" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_args(
            ["--pretrained_model_name_or_path", str(tiny_model), "--train_data", "procedural", "--resolution", "30"]
        )
    assert "multiple of 8" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        args = ["--pretrained_model_name_or_path", str(tiny_model), "--train_data", "procedural"]
        parse_args([*args, "--caption_template", "no placeholder"])
    assert "{subject}" in capsys.readouterr().err


def test_lora_trains_and_loads_into_the_generation_pipeline(tiny_model, tmp_path):
    """A few steps on a rendered procedural library; the LoRA (diffusers format) loads into
    `ChordMaterialGenerator` with exactly the trained values and changes the generated texture; checkpoints hold
    it too, and validation images come from the reloaded pipeline."""
    output_dir = tmp_path / "lora"
    args = parse_args(
        [
            "--pretrained_model_name_or_path",
            str(tiny_model),
            "--train_data",
            "procedural",
            "--num_materials",
            "4",
            "--resolution",
            str(SIZE),
            "--train_batch_size",
            "2",
            "--max_train_steps",
            "4",
            "--learning_rate",
            "1e-2",
            "--rank",
            "4",
            "--checkpointing_steps",
            "2",
            "--checkpoints_total_limit",
            "1",
            "--validation_prompt",
            "red bricks",
            "--num_validation_images",
            "1",
            "--validation_inference_steps",
            "2",
            "--validation_steps",
            "0",
            "--output_dir",
            str(output_dir),
        ]
    )
    result = main(args)
    assert result.global_step == 4 and len(result.losses) == 4
    assert (output_dir / "texture_library" / LIBRARY_METADATA).is_file()
    assert sorted(path.name for path in output_dir.glob("checkpoint-*")) == ["checkpoint-4"]
    saved = load_file(result.lora_file)
    assert saved and all(key.startswith("unet.") and "lora" in key for key in saved)
    assert saved.keys() == load_file(str(output_dir / "checkpoint-4" / "pytorch_lora_weights.safetensors")).keys()
    trained_b = [value for key, value in saved.items() if "lora.up" in key or "lora_B" in key]
    assert trained_b and any(value.abs().max() > 0 for value in trained_b)  # peft starts B at zero
    assert [path.rsplit("/", 1)[-1] for path in result.validation_images] == ["step-4-0.png"]

    plain = ChordMaterialGenerator(tiny_sdxl())
    with_lora = ChordMaterialGenerator(tiny_sdxl())
    with_lora.base.load_lora_weights(str(output_dir))
    from diffusers.utils import convert_unet_state_dict_to_peft
    from peft.utils import get_peft_model_state_dict

    adapter = with_lora.base.unet.active_adapters()[0]
    loaded = get_peft_model_state_dict(with_lora.base.unet, adapter_name=adapter)
    expected = convert_unet_state_dict_to_peft({key[len("unet.") :]: value for key, value in saved.items()})
    assert loaded.keys() == expected.keys()
    assert all(torch.equal(loaded[key], expected[key]) for key in expected)
    kwargs = {"seed": 0, "height": SIZE, "width": SIZE, "num_inference_steps": 2, "output_type": "pt"}
    difference = plain.generate_texture("red bricks", **kwargs) - with_lora.generate_texture("red bricks", **kwargs)
    assert difference.abs().max() > 1e-4


def test_chord_train_lora_cli(tiny_model, capsys):
    assert cli_main(["train-lora", "--help"]) == 0
    assert "--pretrained_model_name_or_path" in capsys.readouterr().out
    assert cli_main(["train-lora", "--pretrained_model_name_or_path", str(tiny_model)]) == 2


def test_lora_resume_from_latest_checkpoint_is_exact(tiny_model, tmp_path):
    """Resuming from a mid-epoch checkpoint (reusing the rendered library) ends with the same LoRA, bit for bit."""
    common = [
        "--pretrained_model_name_or_path",
        str(tiny_model),
        "--train_data",
        "procedural",
        "--num_materials",
        "3",
        "--resolution",
        str(SIZE),
        "--max_train_steps",
        "4",
        "--learning_rate",
        "1e-2",
        "--rank",
        "2",
        "--checkpointing_steps",
        "2",
    ]
    straight, resumed = straight_and_resumed(
        main, parse_args, common, tmp_path, "checkpoint-2", carried=("texture_library",)
    )
    assert resumed.losses == straight.losses[2:]
    expected, got = load_file(straight.lora_file), load_file(resumed.lora_file)
    assert expected.keys() == got.keys() and all(torch.equal(expected[key], got[key]) for key in expected)
