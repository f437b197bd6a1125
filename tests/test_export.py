"""Tests for chord_pipeline.materials.export: engine profiles and zipped exports."""

from __future__ import annotations

import json
import os
import zipfile
from functools import partial

import cv2
import numpy as np
import pytest
import torch
from random_materials import random_material

from chord_pipeline.io.images import load_image
from chord_pipeline.materials import export as export_module
from chord_pipeline.materials.export import (
    EXPORT_PROFILES,
    export_manifest,
    export_material,
    zip_material,
)
from chord_pipeline.materials.gltf import load_glb
from chord_pipeline.materials.manifest import export_readme

H, W = 16, 20
TOLERANCE_8BIT = 0.5 / 255 + 1e-6


make_material = partial(random_material, (H, W))


def _raw(path) -> np.ndarray:
    """The file's pixels as stored (RGB(A) order, native dtype)."""
    array = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if array.ndim == 3:
        array = array[..., [2, 1, 0, 3][: array.shape[2]]]
    return array


def _close(path, expected: torch.Tensor, channels: int = 3) -> None:
    loaded = load_image(path, channels=channels)[0]
    assert (loaded - expected).abs().max().item() <= TOLERANCE_8BIT, path.name


EXPECTED_FILES = {
    "gltf": [
        "mat_baseColor.png",
        "mat_normal.png",
        "mat_occlusionRoughnessMetallic.png",
        "mat_height.png",
        "mat.glb",
    ],
    "unreal": ["mat_BaseColor.png", "mat_Normal.png", "mat_ORM.png", "mat_Height.png"],
    "unity": [
        "mat_BaseMap.png",
        "mat_Normal.png",
        "mat_MetallicSmoothness.png",
        "mat_Occlusion.png",
        "mat_Height.png",
    ],
    "blender": [
        "mat_BaseColor.png",
        "mat_Normal.png",
        "mat_Roughness.png",
        "mat_Metallic.png",
        "mat_AO.png",
        "mat_Height.png",
        "mat.glb",
    ],
}


def test_every_profile_is_tested():
    assert set(EXPORT_PROFILES) == set(EXPECTED_FILES)


@pytest.mark.parametrize("profile", sorted(EXPECTED_FILES))
def test_profile_writes_expected_files(tmp_path, profile):
    written = export_material(make_material(), tmp_path / "out", profile=profile, name="mat")
    assert [p.name for p in written] == EXPECTED_FILES[profile]
    assert sorted(os.listdir(tmp_path / "out")) == sorted(EXPECTED_FILES[profile])  # nothing else, no temp files
    for path in written:
        if path.suffix == ".png":
            assert load_image(path).shape[-2:] == (H, W)
    # Colour and scalar maps are 8-bit by default, height 16-bit.
    height = next(p for p in written if "eight" in p.name)
    assert _raw(height).dtype == np.uint16 and _raw(height).ndim == 2
    assert _raw(written[0]).dtype == np.uint8


def test_unreal_packing(tmp_path):
    material = make_material()
    export_material(material, tmp_path, profile="unreal", name="mat")
    _close(tmp_path / "mat_BaseColor.png", material.basecolor)
    _close(tmp_path / "mat_Normal.png", material.normal)  # DirectX, as stored
    orm = load_image(tmp_path / "mat_ORM.png")[0]
    assert (orm[0] - material.ambient_occlusion[0]).abs().max() <= TOLERANCE_8BIT
    assert (orm[1] - material.roughness[0]).abs().max() <= TOLERANCE_8BIT
    assert (orm[2] - material.metalness[0]).abs().max() <= TOLERANCE_8BIT


def test_unreal_converts_an_opengl_material_to_directx(tmp_path):
    material = make_material()
    export_material(material.with_normal_convention("opengl"), tmp_path, profile="unreal", name="mat")
    _close(tmp_path / "mat_Normal.png", material.normal)


def test_unity_packing(tmp_path):
    material = make_material()
    export_material(material, tmp_path, profile="unity", name="mat")
    packed = _raw(tmp_path / "mat_MetallicSmoothness.png").astype(np.float64) / 255
    assert packed.shape == (H, W, 4)
    smoothness = 1.0 - material.roughness[0].numpy()
    assert np.abs(packed[..., 3] - smoothness).max() <= TOLERANCE_8BIT  # A = smoothness = 1 - roughness
    assert np.abs(packed[..., 0] - material.metalness[0].numpy()).max() <= TOLERANCE_8BIT  # R = metallic
    normal = load_image(tmp_path / "mat_Normal.png")[0]
    assert (normal[1] - (1.0 - material.normal[1])).abs().max() <= TOLERANCE_8BIT  # OpenGL: green flipped
    assert (normal[0] - material.normal[0]).abs().max() <= TOLERANCE_8BIT
    _close(tmp_path / "mat_Occlusion.png", material.ambient_occlusion, channels=1)


def test_unity_without_ambient_occlusion_skips_the_map(tmp_path):
    written = export_material(make_material(ambient_occlusion=False), tmp_path, profile="unity", name="mat")
    assert "mat_Occlusion.png" not in [p.name for p in written]
    assert not (tmp_path / "mat_Occlusion.png").exists()


def test_blender_separate_maps_and_glb(tmp_path):
    material = make_material()
    export_material(material, tmp_path, profile="blender", name="mat")
    _close(tmp_path / "mat_Roughness.png", material.roughness, channels=1)
    _close(tmp_path / "mat_Metallic.png", material.metalness, channels=1)
    _close(tmp_path / "mat_AO.png", material.ambient_occlusion, channels=1)
    normal = load_image(tmp_path / "mat_Normal.png")[0]
    assert (normal[1] - (1.0 - material.normal[1])).abs().max() <= TOLERANCE_8BIT
    from_glb = load_glb(tmp_path / "mat.glb")
    assert (from_glb.normal - material.normal).abs().max() <= TOLERANCE_8BIT


def test_gltf_packing(tmp_path):
    material = make_material(ambient_occlusion=False)
    export_material(material, tmp_path, profile="gltf", name="mat")
    packed = load_image(tmp_path / "mat_occlusionRoughnessMetallic.png")[0]
    assert torch.equal(packed[0], torch.ones(H, W))
    assert (packed[1] - material.roughness[0]).abs().max() <= TOLERANCE_8BIT
    assert (packed[2] - material.metalness[0]).abs().max() <= TOLERANCE_8BIT


def test_16_bit_export(tmp_path):
    export_material(make_material(), tmp_path, profile="unity", bit_depth=16, height_bit_depth=8, name="mat")
    assert _raw(tmp_path / "mat_BaseMap.png").dtype == np.uint16
    assert _raw(tmp_path / "mat_MetallicSmoothness.png").dtype == np.uint16
    assert _raw(tmp_path / "mat_Height.png").dtype == np.uint8


def test_name_defaults_to_metadata_and_is_sanitised(tmp_path):
    written = export_material(make_material(metadata={"name": "Red/Bricks:01"}), tmp_path, profile="unreal")
    assert written[0].name == "Red_Bricks_01_BaseColor.png"
    written = export_material(make_material(), tmp_path / "plain", profile="unreal")
    assert written[0].name == "material_BaseColor.png"


def test_existing_files_need_overwrite(tmp_path):
    export_material(make_material(seed=0), tmp_path, profile="unreal", name="mat")
    before = {name: (tmp_path / name).read_bytes() for name in os.listdir(tmp_path)}
    with pytest.raises(FileExistsError, match="overwrite"):
        export_material(make_material(seed=1), tmp_path, profile="unreal", name="mat")
    assert {name: (tmp_path / name).read_bytes() for name in os.listdir(tmp_path)} == before  # nothing written
    export_material(make_material(seed=1), tmp_path, profile="unreal", name="mat", overwrite=True)
    assert (tmp_path / "mat_BaseColor.png").read_bytes() != before["mat_BaseColor.png"]


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"material": None}, "`material`"),
        ({"profile": "godot"}, "`profile`"),
        ({"bit_depth": 32}, "`bit_depth`"),
        ({"height_bit_depth": 10}, "`height_bit_depth`"),
        ({"name": "../escape"}, "`name`"),
        ({"name": ""}, "`name`"),
        ({"directory": 1.5}, "`directory`"),
        ({"overwrite": 1}, "`overwrite`"),
    ],
)
def test_export_errors_name_the_argument(tmp_path, kwargs, argument):
    arguments = {"material": make_material(), "directory": tmp_path / "out", **kwargs}
    with pytest.raises(ValueError, match=argument):
        export_material(**arguments)
    assert not (tmp_path / "out").exists()


def test_zip_contains_the_profile_files(tmp_path):
    material = make_material()
    path = zip_material(material, tmp_path / "bricks.zip", profile="unity", name="mat")
    with zipfile.ZipFile(path) as archive:
        assert archive.namelist() == [*EXPECTED_FILES["unity"], "material.json", "README.txt"]
        archive.extractall(tmp_path / "unzipped")
    exported = export_material(material, tmp_path / "direct", profile="unity", name="mat")
    for file in exported:
        assert (tmp_path / "unzipped" / file.name).read_bytes() == file.read_bytes()
    assert sorted(os.listdir(tmp_path)) == ["bricks.zip", "direct", "unzipped"]


EXPECTED_NORMAL_CONVENTIONS = {"gltf": "opengl", "unreal": "directx", "unity": "opengl", "blender": "opengl"}
ENGINE_WORDS = {"gltf": "glTF", "unreal": "Unreal", "unity": "Unity", "blender": "Blender"}


@pytest.mark.parametrize("profile", sorted(EXPECTED_FILES))
def test_zip_explains_itself(tmp_path, profile):
    metadata = {"name": "Red bricks", "seed": 3, "normal_from_height": True, "normal_strength": 4.0}
    path = zip_material(
        make_material(metadata=metadata, tileable=True), tmp_path / "m.zip", profile=profile, name="mat"
    )
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        manifest = json.loads(archive.read("material.json"))
        readme = archive.read("README.txt").decode("utf-8")
        archive.extractall(tmp_path / "unzipped")
    assert names == [*EXPECTED_FILES[profile], "material.json", "README.txt"]
    assert [entry["file"] for entry in manifest["files"]] == names
    assert (manifest["format"], manifest["profile"], manifest["name"]) == ("chord_pipeline.export", profile, "mat")
    assert manifest["metadata"] == metadata and manifest["tileable"] is True
    assert manifest["size"] == {"width": W, "height": H}
    convention = EXPECTED_NORMAL_CONVENTIONS[profile]
    assert manifest["normal_convention"] == convention
    textures = {entry["texture"]: entry for entry in manifest["files"] if "texture" in entry}
    assert textures["normal"]["normal_convention"] == convention
    # Only the base colour is sRGB; every other texture is data (linear / "Non-Color").
    for texture, entry in textures.items():
        assert entry["srgb"] is (texture == "basecolor"), texture
        assert entry["color_space"] in (("srgb",) if texture == "basecolor" else ("linear", "non-color")), texture
        # The recorded bit depth is the file's.
        bits = _raw(tmp_path / "unzipped" / entry["file"]).dtype.itemsize * 8
        assert bits == entry["bit_depth"] == (16 if texture == "height" else 8), texture
    packed = textures.get("orm") or textures.get("metallic_smoothness")
    if profile in ("gltf", "unreal"):
        assert packed["channels"] == {"R": packed["channels"]["R"], "G": "roughness", "B": "metalness"}
        assert packed["channels"]["R"].startswith("ambient occlusion")
    elif profile == "unity":
        assert packed["channels"]["A"] == "smoothness = 1 - roughness"
    height = manifest["height_map"]
    assert height["file"] == textures["height"]["file"] and height["range"] == [0.0, 1.0]
    assert "normal map was computed from it" in height["source"]
    assert height["normal_relief"] == {"pixels": 4.0, "fraction_of_width": 4.0 / W}
    # The readme says the same for a person: the engine, the convention, each file, how to import.
    assert ENGINE_WORDS[profile] in readme and "tile seamlessly" in readme
    assert ("green down" if convention == "directx" else "green up") in readme
    assert all(name in readme for name in names)
    assert f"How to import into {manifest['engine']}" in readme


def test_zip_of_an_estimated_material_says_the_height_is_integrated(tmp_path):
    path = zip_material(make_material(metadata={"model": "x"}), tmp_path / "m.zip", profile="unreal")
    with zipfile.ZipFile(path) as archive:
        manifest = json.loads(archive.read("material.json"))
        readme = archive.read("README.txt").decode("utf-8")
    assert "integrated from the normal map" in manifest["height_map"]["source"]
    assert manifest["height_map"]["normal_relief"] is None and manifest["tileable"] is False
    assert "not made to tile" in readme and "not known" in readme


def test_zip_manifest_matches_export_manifest_and_needs_serialisable_metadata(tmp_path):
    material = make_material()
    path = zip_material(material, tmp_path / "m.zip", profile="blender", name="mat")
    with zipfile.ZipFile(path) as archive:
        assert json.loads(archive.read("material.json")) == export_manifest(material, "blender", name="mat")
        assert archive.read("README.txt").decode("utf-8") == export_readme(
            export_manifest(material, "blender", name="mat")
        )
    with pytest.raises(ValueError, match="`material.metadata` must be JSON-serialisable"):
        zip_material(make_material(metadata={"bad": {1, 2}}), tmp_path / "bad.zip")
    assert sorted(os.listdir(tmp_path)) == ["m.zip"]
    with pytest.raises(ValueError, match="`manifest`"):
        export_readme({"format": "other"})


def test_zip_is_atomic(tmp_path, monkeypatch):
    path = zip_material(make_material(seed=0), tmp_path / "m.zip", profile="gltf")
    before = path.read_bytes()
    with pytest.raises(FileExistsError):
        zip_material(make_material(seed=1), path)

    real_save_image = export_module.save_image
    calls = []

    def flaky_save_image(*args, **kwargs):
        calls.append(args)
        if len(calls) == 3:
            raise OSError("simulated failure on the third map")
        return real_save_image(*args, **kwargs)

    monkeypatch.setattr(export_module, "save_image", flaky_save_image)
    with pytest.raises(OSError, match="third map"):
        zip_material(make_material(seed=1), path, overwrite=True)
    calls.clear()
    with pytest.raises(OSError, match="third map"):
        zip_material(make_material(seed=1), tmp_path / "new.zip")
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["m.zip"]  # neither a partial zip nor a temporary file


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [({"path": "m.tar"}, "`path`"), ({"profile": "maya"}, "`profile`"), ({"overwrite": "no"}, "`overwrite`")],
)
def test_zip_errors_name_the_argument(tmp_path, kwargs, argument):
    arguments = {"material": make_material(), "path": "m.zip", **kwargs}
    arguments["path"] = tmp_path / arguments["path"]
    with pytest.raises(ValueError, match=argument):
        zip_material(**arguments)
    assert os.listdir(tmp_path) == []
