"""Tests for chord_pipeline.materials.gltf: the glb export, its glTF structure, and reading it back."""

from __future__ import annotations

import os
from functools import partial

import numpy as np
import pygltflib
import pytest
import torch
from random_materials import random_material

from chord_pipeline.io.images import load_image
from chord_pipeline.materials import MAP_NAMES
from chord_pipeline.materials import gltf as gltf_module
from chord_pipeline.materials.gltf import export_glb, load_glb

H, W = 16, 24
TOLERANCE_8BIT = 0.5 / 255 + 1e-6


make_material = partial(random_material, (H, W))


def _embedded(gltf: pygltflib.GLTF2, texture_index: int, channels: int = 3) -> torch.Tensor:
    image = gltf.images[gltf.textures[texture_index].source]
    view = gltf.bufferViews[image.bufferView]
    data = gltf.binary_blob()[view.byteOffset : view.byteOffset + view.byteLength]
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and image.mimeType == "image/png"
    return load_image(bytes(data), channels=channels)[0]


def _accessor_array(gltf: pygltflib.GLTF2, index: int) -> np.ndarray:
    accessor = gltf.accessors[index]
    view = gltf.bufferViews[accessor.bufferView]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[accessor.type]
    dtype = np.float32 if accessor.componentType == pygltflib.FLOAT else np.uint16
    data = gltf.binary_blob()[view.byteOffset : view.byteOffset + view.byteLength]
    return np.frombuffer(data, dtype=dtype).reshape(accessor.count, width)


def test_round_trip_within_8bit(tmp_path):
    material = make_material(metadata={"seed": 5, "model": "chord"}, tileable=True)
    loaded = load_glb(export_glb(material, tmp_path / "m.glb"))
    assert loaded.normal_convention == "directx"
    for name in MAP_NAMES:
        tolerance = 0.5 / 65535 + 1e-7 if name == "height" else TOLERANCE_8BIT
        assert (loaded.maps[name] - material.maps[name]).abs().max().item() <= tolerance, name
    assert loaded.metadata == {"seed": 5, "model": "chord"} and loaded.tileable is True


def test_round_trip_without_ambient_occlusion(tmp_path):
    path = export_glb(make_material(ambient_occlusion=False), tmp_path / "m.glb")
    gltf = pygltflib.GLTF2().load(str(path))
    assert gltf.materials[0].occlusionTexture is None
    # Unused R channel of the packed texture is white.
    packed = _embedded(gltf, gltf.materials[0].pbrMetallicRoughness.metallicRoughnessTexture.index)
    assert torch.equal(packed[0], torch.ones(H, W))
    assert load_glb(path).ambient_occlusion is None


def test_required_gltf_fields(tmp_path):
    gltf = pygltflib.GLTF2().load(str(export_glb(make_material(), tmp_path / "m.glb")))
    assert gltf.asset.version == "2.0"
    assert len(gltf.materials) == 1
    material = gltf.materials[0]
    pbr = material.pbrMetallicRoughness
    assert pbr.baseColorTexture is not None and pbr.metallicRoughnessTexture is not None
    assert material.normalTexture is not None
    assert material.occlusionTexture.index == pbr.metallicRoughnessTexture.index  # same packed image, R channel
    assert gltf.samplers and all(s.wrapS == 10497 and s.wrapT == 10497 for s in gltf.samplers)  # REPEAT
    assert all(t.sampler == 0 for t in gltf.textures)
    assert all(image.bufferView is not None and image.uri is None for image in gltf.images)  # embedded
    primitive = gltf.meshes[gltf.nodes[gltf.scenes[gltf.scene].nodes[0]].mesh].primitives[0]
    attributes = primitive.attributes
    for name, kind in (("POSITION", "VEC3"), ("NORMAL", "VEC3"), ("TANGENT", "VEC4"), ("TEXCOORD_0", "VEC2")):
        accessor = gltf.accessors[getattr(attributes, name)]
        assert accessor.type == kind and accessor.componentType == pygltflib.FLOAT and accessor.count == 4, name
    position = gltf.accessors[attributes.POSITION]
    assert position.min is not None and position.max is not None  # required for POSITION
    assert all(view.byteOffset % 4 == 0 for view in gltf.bufferViews)


def test_geometry_and_uv_convention(tmp_path):
    gltf = pygltflib.GLTF2().load(str(export_glb(make_material(), tmp_path / "m.glb", plane_size=2.0)))
    attributes = gltf.meshes[0].primitives[0].attributes
    positions = _accessor_array(gltf, attributes.POSITION)
    uvs = _accessor_array(gltf, attributes.TEXCOORD_0)
    normals = _accessor_array(gltf, attributes.NORMAL)
    tangents = _accessor_array(gltf, attributes.TANGENT)
    indices = _accessor_array(gltf, gltf.meshes[0].primitives[0].indices).ravel()
    # glTF UV (0, 0) is the image's top-left: the vertex with the smallest x and the largest y.
    top_left = int(np.argmin(positions[:, 0] - positions[:, 1]))
    np.testing.assert_array_equal(uvs[top_left], [0.0, 0.0])
    bottom_right = int(np.argmax(positions[:, 0] - positions[:, 1]))
    np.testing.assert_array_equal(uvs[bottom_right], [1.0, 1.0])
    np.testing.assert_allclose(positions[:, 0].max() - positions[:, 0].min(), 2.0)
    np.testing.assert_allclose(positions[:, 1].max() - positions[:, 1].min(), 2.0 * H / W)  # keeps the aspect
    assert np.all(normals == [0, 0, 1])
    # Tangent along +u, and a bitangent cross(N, T) * w pointing to the image's top (+y), as glTF expects.
    assert np.all(tangents == [1, 0, 0, 1])
    # Triangles wind counter-clockwise seen from +Z (the side the normal points to).
    for a, b, c in indices.reshape(-1, 3):
        assert np.cross(positions[b] - positions[a], positions[c] - positions[a])[2] > 0


def test_sphere_geometry(tmp_path):
    gltf = pygltflib.GLTF2().load(str(export_glb(make_material(), tmp_path / "s.glb", plane_size=2.0, mesh="sphere")))
    primitive = gltf.meshes[0].primitives[0]
    positions = _accessor_array(gltf, primitive.attributes.POSITION)
    normals = _accessor_array(gltf, primitive.attributes.NORMAL)
    tangents = _accessor_array(gltf, primitive.attributes.TANGENT)
    uvs = _accessor_array(gltf, primitive.attributes.TEXCOORD_0)
    indices = _accessor_array(gltf, primitive.indices).ravel()
    np.testing.assert_allclose(np.linalg.norm(positions, axis=1), 1.0, atol=1e-6)  # diameter 2
    np.testing.assert_allclose(normals, positions, atol=1e-6)
    np.testing.assert_allclose(np.sum(tangents[:, :3] * normals, axis=1), 0.0, atol=1e-6)
    # The image's top row sits at the north pole, and u grows to the right seen from +Z (like the plane).
    assert np.all(positions[uvs[:, 1] == 0][:, 1] > 0.999)
    front = np.argmin(np.linalg.norm(positions - [0, 0, 1], axis=1))
    np.testing.assert_allclose(tangents[front], [1, 0, 0, 1], atol=1e-6)
    # Every (non-degenerate) triangle faces outwards: counter-clockwise seen from outside.
    for a, b, c in indices.reshape(-1, 3):
        face = np.cross(positions[b] - positions[a], positions[c] - positions[a])
        if np.linalg.norm(face) > 1e-9:
            assert np.dot(face, positions[a] + positions[b] + positions[c]) > 0
    assert gltf.materials[0].doubleSided is False
    np.testing.assert_allclose(load_glb(tmp_path / "s.glb").basecolor, make_material().basecolor, atol=TOLERANCE_8BIT)


def test_embedded_normal_is_opengl(tmp_path):
    material = make_material()
    gltf = pygltflib.GLTF2().load(str(export_glb(material, tmp_path / "m.glb")))
    normal = _embedded(gltf, gltf.materials[0].normalTexture.index)
    assert (normal[1] - (1.0 - material.normal[1])).abs().max() <= TOLERANCE_8BIT  # green flipped
    assert (normal[0] - material.normal[0]).abs().max() <= TOLERANCE_8BIT
    assert (normal[2] - material.normal[2]).abs().max() <= TOLERANCE_8BIT

    # A material already in OpenGL convention is embedded unchanged.
    opengl = material.with_normal_convention("opengl")
    gltf = pygltflib.GLTF2().load(str(export_glb(opengl, tmp_path / "gl.glb")))
    assert torch.equal(_embedded(gltf, gltf.materials[0].normalTexture.index), normal)
    torch.testing.assert_close(load_glb(tmp_path / "gl.glb").normal, load_glb(tmp_path / "m.glb").normal)


def test_embedded_metallic_roughness_packing(tmp_path):
    material = make_material()
    gltf = pygltflib.GLTF2().load(str(export_glb(material, tmp_path / "m.glb")))
    packed = _embedded(gltf, gltf.materials[0].pbrMetallicRoughness.metallicRoughnessTexture.index)
    assert (packed[0] - material.ambient_occlusion[0]).abs().max() <= TOLERANCE_8BIT  # R = occlusion
    assert (packed[1] - material.roughness[0]).abs().max() <= TOLERANCE_8BIT  # G = roughness
    assert (packed[2] - material.metalness[0]).abs().max() <= TOLERANCE_8BIT  # B = metalness
    basecolor = _embedded(gltf, gltf.materials[0].pbrMetallicRoughness.baseColorTexture.index)
    assert (basecolor - material.basecolor).abs().max() <= TOLERANCE_8BIT  # sRGB, as stored


def test_load_applies_gltf_factors_and_fills_missing_maps(tmp_path):
    path = export_glb(make_material(), tmp_path / "m.glb")
    gltf = pygltflib.GLTF2().load(str(path))
    gltf.materials[0].pbrMetallicRoughness.roughnessFactor = 0.5
    gltf.materials[0].pbrMetallicRoughness.metallicFactor = 0.0
    gltf.materials[0].normalTexture = None
    gltf.materials[0].extras = {}
    gltf.save(str(tmp_path / "edited.glb"))
    original, edited = load_glb(path), load_glb(tmp_path / "edited.glb")
    torch.testing.assert_close(edited.roughness, original.roughness * 0.5)
    assert torch.equal(edited.metalness, torch.zeros(1, H, W))
    assert torch.equal(edited.height, torch.full((1, H, W), 0.5))
    torch.testing.assert_close(edited.normal, torch.tensor([0.5, 0.5, 1.0]).view(3, 1, 1).expand(3, H, W))
    assert edited.metadata["filled_maps"] == ["normal", "height"]


def test_failed_export_leaves_no_file(tmp_path, monkeypatch):
    path = tmp_path / "m.glb"
    export_glb(make_material(seed=0), path)
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise RuntimeError("encoder crashed")

    monkeypatch.setattr(gltf_module, "encode_image", broken)
    with pytest.raises(RuntimeError, match="encoder crashed"):
        export_glb(make_material(seed=1), path)
    with pytest.raises(RuntimeError, match="encoder crashed"):
        export_glb(make_material(seed=1), tmp_path / "new.glb")
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["m.glb"]


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"material": "not a material"}, "`material`"),
        ({"path": "m.gltf"}, "`path`"),
        ({"path": 7}, "`path`"),
        ({"plane_size": 0.0}, "`plane_size`"),
        ({"plane_size": float("inf")}, "`plane_size`"),
        ({"plane_size": True}, "`plane_size`"),
        ({"mesh": "cube"}, "`mesh`"),
    ],
)
def test_export_errors_name_the_argument(tmp_path, kwargs, argument):
    arguments = {"material": make_material(), "path": tmp_path / "m.glb", **kwargs}
    if isinstance(arguments["path"], str):
        arguments["path"] = tmp_path / arguments["path"]
    with pytest.raises(ValueError, match=argument):
        export_glb(**arguments)


def test_export_rejects_unserialisable_metadata(tmp_path):
    with pytest.raises(ValueError, match="metadata"):
        export_glb(make_material(metadata={"x": object()}), tmp_path / "m.glb")
    assert not (tmp_path / "m.glb").exists()


def test_load_errors(tmp_path):
    with pytest.raises(ValueError, match="`path`.*does not exist"):
        load_glb(tmp_path / "missing.glb")
    (tmp_path / "text.glb").write_text("hello, not a glb at all")
    with pytest.raises(ValueError, match="`path`.*not a glTF binary"):
        load_glb(tmp_path / "text.glb")
    data = export_glb(make_material(), tmp_path / "m.glb").read_bytes()
    (tmp_path / "half.glb").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"`path`.*half\.glb.*truncated"):
        load_glb(tmp_path / "half.glb")
    with pytest.raises(ValueError, match="`path`"):
        load_glb(None)
