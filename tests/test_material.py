"""Tests for chord_pipeline.materials.Material: validation, conversions, and atomic save/load."""

from __future__ import annotations

import json
import os
from functools import partial

import cv2
import numpy as np
import pytest
import torch
from random_materials import random_material

import chord_pipeline
from chord_pipeline.io.images import load_image, save_image
from chord_pipeline.materials import MAP_NAMES, Material
from chord_pipeline.materials import folder as material_module

H, W = 16, 24


make_material = partial(random_material, (H, W))


def _leftovers(directory) -> list[str]:
    return sorted(name for name in os.listdir(directory) if name.startswith("."))


# ------------------------------------------------------------------------------------------------- validation


def test_valid_material_and_properties():
    material = make_material(metadata={"seed": 3})
    assert material.size == (H, W)
    assert list(material.maps) == list(MAP_NAMES)
    assert "24x16" in repr(material)
    assert list(make_material(ambient_occlusion=False).maps) == list(MAP_NAMES[:5])


def test_other_float_dtypes_become_float32():
    material = make_material()
    converted = Material(
        basecolor=material.basecolor.double(),
        normal=material.normal.half(),
        height=material.height,
        roughness=material.roughness,
        metalness=material.metalness,
    )
    assert all(t.dtype == torch.float32 for t in converted.maps.values())


@pytest.mark.parametrize(
    ("change", "argument"),
    [
        ({"basecolor": torch.rand(1, H, W)}, "`basecolor`"),
        ({"normal": torch.rand(3, H, W, 1)}, "`normal`"),
        ({"height": torch.rand(3, H, W)}, "`height`"),
        ({"roughness": torch.rand(1, H, W) + 0.5}, "`roughness`"),
        ({"metalness": torch.full((1, H, W), float("nan"))}, "`metalness`"),
        ({"metalness": torch.ones(1, H, W, dtype=torch.int64)}, "`metalness`"),
        ({"ambient_occlusion": torch.rand(1, H, W + 1)}, "`ambient_occlusion`"),
        ({"height": torch.rand(1, H - 1, W)}, "`height`"),
        ({"basecolor": np.zeros((3, H, W))}, "`basecolor`"),
        ({"normal_convention": "vulkan"}, "`normal_convention`"),
        ({"metadata": ["not", "a", "dict"]}, "`metadata`"),
        ({"tileable": "yes"}, "`tileable`"),
    ],
)
def test_invalid_material_names_the_argument(change, argument):
    maps = dict(make_material().maps)
    maps.update(change)
    with pytest.raises(ValueError, match=argument):
        Material(**maps)


# ------------------------------------------------------------------------------------------------ conversions


def test_with_normal_convention_flips_green_only():
    material = make_material()
    opengl = material.with_normal_convention("opengl")
    assert opengl.normal_convention == "opengl" and material.normal_convention == "directx"
    assert torch.equal(opengl.normal[0], material.normal[0]) and torch.equal(opengl.normal[2], material.normal[2])
    torch.testing.assert_close(opengl.normal[1], 1.0 - material.normal[1])
    torch.testing.assert_close(opengl.with_normal_convention("directx").normal, material.normal)
    assert torch.equal(material.with_normal_convention("directx").normal, material.normal)
    with pytest.raises(ValueError, match="`convention`"):
        material.with_normal_convention("gl")


def test_orm_channel_order():
    material = make_material()
    orm = material.orm()
    assert orm.shape == (3, H, W)
    assert torch.equal(orm[0], material.ambient_occlusion[0])
    assert torch.equal(orm[1], material.roughness[0])
    assert torch.equal(orm[2], material.metalness[0])
    assert torch.equal(make_material(ambient_occlusion=False).orm()[0], torch.ones(H, W))


def test_batch_round_trip():
    material = make_material()
    batch = material.to_batch()
    assert set(batch) == set(MAP_NAMES) and all(t.shape[0] == 1 and t.ndim == 4 for t in batch.values())
    back = Material.from_batch(batch, metadata={"a": 1}, tileable=True)
    assert all(torch.equal(back.maps[k], material.maps[k]) for k in MAP_NAMES)
    assert back.metadata == {"a": 1} and back.tileable

    other = make_material(seed=1).to_batch()
    stacked = {k: torch.cat([batch[k], other[k]]) for k in batch}
    second = Material.from_batch(stacked, index=1)
    assert torch.equal(second.basecolor, other["basecolor"][0])


@pytest.mark.parametrize(
    ("maps", "kwargs", "argument"),
    [
        ("not a mapping", {}, "`maps`"),
        ({"basecolor": torch.rand(1, 3, 4, 4)}, {}, "`maps`"),
        ({"albedo": torch.rand(1, 3, 4, 4)}, {}, "`maps`"),
        (None, {"index": 5}, "`index`"),
        (None, {"normal_convention": "up"}, "`normal_convention`"),
    ],
)
def test_from_batch_errors(maps, kwargs, argument):
    if maps is None:
        maps = make_material().to_batch()
    with pytest.raises(ValueError, match=argument):
        Material.from_batch(maps, **kwargs)


def test_tiled_preview_and_seam_scores():
    y, x = torch.meshgrid(torch.arange(32.0), torch.arange(32.0), indexing="ij")
    periodic = (0.5 + 0.4 * torch.sin(2 * torch.pi * x / 32) * torch.cos(2 * torch.pi * y / 32)).expand(1, 32, 32)
    ramp = (x / 31).expand(1, 32, 32)
    material = Material(
        basecolor=periodic.expand(3, 32, 32),
        normal=torch.full((3, 32, 32), 0.5),
        height=periodic.clone(),
        roughness=ramp.clone(),
        metalness=periodic.clone(),
    )
    preview = material.tiled_preview("roughness", repeats=3)
    assert preview.shape == (1, 96, 96)
    assert torch.equal(preview[:, 32:64, 64:96], material.roughness)
    assert material.tiled_preview("orm", repeats=2).shape == (3, 64, 64)
    scores = material.seam_scores()
    assert set(scores) == set(MAP_NAMES[:5])
    assert scores["height"] < 2.0  # tiles seamlessly
    assert scores["roughness"] > 10.0  # a ramp jumps from 1 back to 0 at the seam
    with pytest.raises(ValueError, match="`map_name`"):
        material.tiled_preview("ambient_occlusion")
    with pytest.raises(ValueError, match="`repeats`"):
        material.tiled_preview("height", repeats=0)


# -------------------------------------------------------------------------------------------- save and load


def test_save_writes_expected_files_and_bit_depths(tmp_path):
    directory = make_material().save(tmp_path / "mat")
    assert sorted(os.listdir(directory)) == sorted([f"{name}.png" for name in MAP_NAMES] + ["material.json"])
    depths = {name: cv2.imread(str(directory / f"{name}.png"), cv2.IMREAD_UNCHANGED).dtype for name in MAP_NAMES}
    assert depths["height"] == np.uint16 and depths["normal"] == np.uint16
    assert all(depths[name] == np.uint8 for name in ("basecolor", "roughness", "metalness", "ambient_occlusion"))
    assert cv2.imread(str(directory / "height.png"), cv2.IMREAD_UNCHANGED).ndim == 2  # saved as greyscale
    assert _leftovers(tmp_path) == []


def test_sidecar_content(tmp_path):
    material = make_material(metadata={"model": "chord", "seed": 7, "height_scale": 0.02}, tileable=True)
    directory = material.save(tmp_path / "mat", formats=("png", "exr"), height_bit_depth=8)
    sidecar = json.loads((directory / "material.json").read_text())
    assert sidecar["format"] == "chord_pipeline.material"
    assert sidecar["library_version"] == chord_pipeline.__version__
    assert sidecar["size"] == {"width": W, "height": H}
    assert sidecar["tileable"] is True and sidecar["normal_convention"] == "directx"
    assert sidecar["metadata"] == {"model": "chord", "seed": 7, "height_scale": 0.02}
    assert sidecar["height_map"]["scale"] == 0.02 and "lowest" in sidecar["height_map"]["meaning"]
    assert sidecar["formats"] == ["png", "exr"]
    maps = sidecar["maps"]
    assert maps["basecolor"]["files"]["png"] == {"file": "basecolor.png", "bit_depth": 8, "color_space": "srgb"}
    assert maps["basecolor"]["files"]["exr"]["color_space"] == "linear"  # EXR holds linear colour
    assert maps["height"]["files"]["png"]["bit_depth"] == 8
    assert maps["normal"]["files"]["png"]["bit_depth"] == 16 and maps["normal"]["normal_convention"] == "directx"
    assert maps["roughness"]["color_space"] == "linear" and maps["normal"]["color_space"] == "non-color"


def test_round_trip_within_quantisation(tmp_path):
    material = make_material(normal_convention="opengl", metadata={"source": "x.png"}, tileable=True)
    loaded = Material.load(material.save(tmp_path / "mat"))
    for name in MAP_NAMES:
        levels = 65535 if name in ("height", "normal") else 255
        error = (loaded.maps[name] - material.maps[name]).abs().max().item()
        assert error <= 0.5 / levels + 1e-7, name
    assert loaded.normal_convention == "opengl" and loaded.tileable
    assert loaded.metadata == {"source": "x.png"}


def test_round_trip_is_exact_for_representable_values(tmp_path):
    material = make_material(quantized=True)
    loaded = Material.load(material.save(tmp_path / "mat"))
    for name in MAP_NAMES:
        assert torch.equal(loaded.maps[name], material.maps[name]), name


def test_exr_round_trip(tmp_path):
    material = make_material()
    directory = material.save(tmp_path / "mat", formats=("png", "exr"))
    assert (directory / "height.exr").is_file()
    loaded = Material.load(directory, file_format="exr")
    for name in MAP_NAMES:
        torch.testing.assert_close(loaded.maps[name], material.maps[name], atol=1e-6, rtol=0)
    # The default reads the first saved format, the PNGs.
    assert not torch.equal(Material.load(directory).roughness, material.roughness)
    with pytest.raises(ValueError, match="`file_format`"):
        Material.load(make_material().save(tmp_path / "png_only"), file_format="exr")


def test_material_without_ambient_occlusion(tmp_path):
    directory = make_material(ambient_occlusion=False).save(tmp_path / "mat")
    assert not (directory / "ambient_occlusion.png").exists()
    assert Material.load(directory).ambient_occlusion is None


def test_existing_folder_needs_overwrite(tmp_path):
    first, second = make_material(seed=0, quantized=True), make_material(seed=1, quantized=True)
    directory = first.save(tmp_path / "mat")
    with pytest.raises(FileExistsError, match="`directory`.*overwrite"):
        second.save(directory)
    assert torch.equal(Material.load(directory).basecolor, first.basecolor)
    second.save(directory, overwrite=True)
    assert torch.equal(Material.load(directory).basecolor, second.basecolor)
    assert _leftovers(tmp_path) == []


def test_overwrite_refuses_a_folder_that_is_not_a_material(tmp_path):
    folder = tmp_path / "documents"
    folder.mkdir()
    (folder / "thesis.txt").write_text("precious")
    with pytest.raises(ValueError, match="`directory`.*not a saved material"):
        make_material().save(folder, overwrite=True)
    assert (folder / "thesis.txt").read_text() == "precious"
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="`directory`.*not a folder"):
        make_material().save(tmp_path / "file", overwrite=True)


def _fail_on_third_map(monkeypatch):
    calls = []

    def flaky_save_image(path, tensor, bit_depth=None):
        calls.append(path)
        if len(calls) == 3:
            raise OSError("simulated failure on the third map")
        return save_image(path, tensor, bit_depth=bit_depth)

    monkeypatch.setattr(material_module, "save_image", flaky_save_image)
    return calls


def test_failed_save_leaves_nothing(tmp_path, monkeypatch):
    calls = _fail_on_third_map(monkeypatch)
    with pytest.raises(OSError, match="third map"):
        make_material().save(tmp_path / "mat")
    assert len(calls) == 3
    assert not (tmp_path / "mat").exists()
    assert os.listdir(tmp_path) == []  # no staging folder left behind


def test_failed_overwrite_keeps_the_old_material(tmp_path, monkeypatch):
    old = make_material(seed=0, quantized=True, metadata={"version": "old"})
    directory = old.save(tmp_path / "mat")
    before = sorted(os.listdir(directory))
    _fail_on_third_map(monkeypatch)
    with pytest.raises(OSError, match="third map"):
        make_material(seed=1).save(directory, overwrite=True)
    assert sorted(os.listdir(directory)) == before
    loaded = Material.load(directory)
    assert loaded.metadata == {"version": "old"} and torch.equal(loaded.height, old.height)
    assert os.listdir(tmp_path) == ["mat"]


def test_failed_swap_restores_the_old_material(tmp_path, monkeypatch):
    old = make_material(seed=0, quantized=True, metadata={"version": "old"})
    directory = old.save(tmp_path / "mat")
    real_rename = os.rename
    calls = []

    def rename(src, dst):
        calls.append((src, dst))
        if len(calls) == 2:  # old -> backup succeeded; staging -> destination fails
            raise OSError("simulated rename failure")
        return real_rename(src, dst)

    monkeypatch.setattr(material_module.os, "rename", rename)
    with pytest.raises(OSError, match="rename failure"):
        make_material(seed=1).save(directory, overwrite=True)
    monkeypatch.undo()
    assert Material.load(directory).metadata == {"version": "old"}
    assert os.listdir(tmp_path) == ["mat"]


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"directory": 3}, "`directory`"),
        ({"formats": "png"}, "`formats`"),
        ({"formats": ()}, "`formats`"),
        ({"formats": ("png", "tga")}, "`formats`"),
        ({"formats": ("png", "png")}, "`formats`"),
        ({"height_bit_depth": 32}, "`height_bit_depth`"),
        ({"normal_bit_depth": 12}, "`normal_bit_depth`"),
        ({"overwrite": "yes"}, "`overwrite`"),
    ],
)
def test_save_errors_name_the_argument(tmp_path, kwargs, argument):
    kwargs = {"directory": tmp_path / "mat", **kwargs}
    with pytest.raises(ValueError, match=argument):
        make_material().save(**kwargs)
    assert not (tmp_path / "mat").exists()


def test_unserialisable_metadata_fails_before_writing(tmp_path):
    with pytest.raises(ValueError, match="`metadata`"):
        make_material(metadata={"tensor": torch.zeros(1)}).save(tmp_path / "mat")
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------------------------------- loading


def test_load_errors(tmp_path):
    with pytest.raises(ValueError, match="`directory`.*not an existing folder"):
        Material.load(tmp_path / "nowhere")
    directory = make_material().save(tmp_path / "mat")
    with pytest.raises(ValueError, match="`file_format`"):
        Material.load(directory, file_format="jpg")
    with pytest.raises(ValueError, match="`normal_convention`"):
        Material.load(directory, normal_convention="sideways")
    with pytest.raises(ValueError, match="`defaults`"):
        Material.load(directory, defaults={"metalness": 2.0})


def test_load_rejects_a_broken_sidecar(tmp_path):
    directory = make_material().save(tmp_path / "mat")
    sidecar_path = directory / "material.json"
    sidecar = json.loads(sidecar_path.read_text())
    sidecar["maps"]["height"]["files"]["png"]["file"] = "../../etc/passwd"
    sidecar_path.write_text(json.dumps(sidecar))
    with pytest.raises(ValueError, match="material.json is invalid.*invalid file name"):
        Material.load(directory)
    sidecar_path.write_text("{not json")
    with pytest.raises(ValueError, match="unreadable material.json"):
        Material.load(directory)


def test_load_reports_a_corrupt_map(tmp_path):
    directory = make_material().save(tmp_path / "mat")
    data = (directory / "roughness.png").read_bytes()
    (directory / "roughness.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"roughness\.png.*truncated or corrupt"):
        Material.load(directory)


def _write_maps(directory, names: dict[str, str], material: Material) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    for map_name, file_name in names.items():
        tensor = material.maps[map_name]
        save_image(directory / file_name, tensor, bit_depth=16 if map_name in ("height", "normal") else 8)


def test_load_without_sidecar_accepts_common_names(tmp_path):
    material = make_material(quantized=True)
    names = {
        "basecolor": "albedo.png",
        "normal": "normal_gl.png",
        "height": "displacement.png",
        "roughness": "rough.png",
        "metalness": "metallic.png",
        "ambient_occlusion": "ao.png",
    }
    _write_maps(tmp_path / "mat", names, material)
    (tmp_path / "mat" / "readme.txt").write_text("ignored")
    loaded = Material.load(tmp_path / "mat")
    assert loaded.normal_convention == "opengl"  # recorded from the file name
    for name in MAP_NAMES:
        assert torch.equal(loaded.maps[name], material.maps[name]), name
    assert loaded.metadata["loaded_from"]["basecolor"] == "albedo.png"


def test_load_without_sidecar_prefixed_names_and_defaults(tmp_path):
    material = make_material(quantized=True, ambient_occlusion=False)
    names = {
        "basecolor": "Bricks_1K_Color.png",
        "normal": "Bricks_1K_NormalDX.png",
        "height": "Bricks_1K_Height.png",
        "roughness": "Bricks_1K_Roughness.png",
    }
    _write_maps(tmp_path / "mat", names, material)
    with pytest.raises(ValueError, match=r"no file for the maps \['metalness'\]"):
        Material.load(tmp_path / "mat")
    loaded = Material.load(tmp_path / "mat", defaults={"metalness": 0.0})
    assert loaded.normal_convention == "directx"
    assert torch.equal(loaded.metalness, torch.zeros(1, H, W))
    assert torch.equal(loaded.roughness, material.roughness)
    assert loaded.ambient_occlusion is None


def test_load_without_sidecar_uses_the_normal_convention_argument(tmp_path):
    material = make_material(quantized=True)
    names = {name: f"{name}.png" for name in MAP_NAMES}
    names["basecolor"] = "base_color.png"
    names["metalness"] = "metal.png"
    _write_maps(tmp_path / "mat", names, material)
    assert Material.load(tmp_path / "mat", normal_convention="opengl").normal_convention == "opengl"


def test_load_without_sidecar_exr_basecolor_is_linear(tmp_path):
    material = make_material()
    names = {name: f"{name}.png" for name in MAP_NAMES if name != "basecolor"}
    _write_maps(tmp_path / "mat", names, material)
    from chord_pipeline.physics.color import srgb_to_linear

    save_image(tmp_path / "mat" / "diffuse.exr", srgb_to_linear(material.basecolor))
    loaded = Material.load(tmp_path / "mat")
    torch.testing.assert_close(loaded.basecolor, material.basecolor, atol=1e-5, rtol=0)


def test_load_without_sidecar_ambiguous_names(tmp_path):
    material = make_material()
    names = {name: f"{name}.png" for name in MAP_NAMES}
    _write_maps(tmp_path / "mat", names, material)
    save_image(tmp_path / "mat" / "other_roughness.png", material.roughness)
    save_image(tmp_path / "mat" / "wood_roughness.png", material.roughness)
    # The exact name wins over prefixed ones ...
    assert Material.load(tmp_path / "mat").metadata["loaded_from"]["roughness"] == "roughness.png"
    (tmp_path / "mat" / "roughness.png").unlink()
    # ... but two prefixed candidates are ambiguous.
    with pytest.raises(ValueError, match="several candidate roughness maps"):
        Material.load(tmp_path / "mat")


def test_load_reads_jpeg_maps_by_name(tmp_path):
    material = make_material()
    names = {name: f"{name}.png" for name in MAP_NAMES if name != "basecolor"}
    _write_maps(tmp_path / "mat", names, material)
    save_image(tmp_path / "mat" / "basecolor.jpg", material.basecolor)
    loaded = Material.load(tmp_path / "mat")
    assert loaded.basecolor.shape == (3, H, W)
    assert load_image(tmp_path / "mat" / "basecolor.jpg").shape == (1, 3, H, W)
