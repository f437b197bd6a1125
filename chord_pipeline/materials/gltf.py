"""Exporting a material as a textured plane in a glTF 2.0 binary (`.glb`), and reading such a file back.

The file holds one mesh, a square (or, for non-square maps, rectangular) plane facing +Z or a UV sphere, with
positions, normals, tangents and UVs, and one metallic-roughness PBR material whose textures are embedded PNGs:

- `baseColorTexture`: the base colour (sRGB, 8-bit).
- `metallicRoughnessTexture`: the glTF packing, R = occlusion (white when the material has none), G = roughness,
  B = metalness (8-bit). With an occlusion map, `occlusionTexture` points at the same image (glTF reads its R).
- `normalTexture`: the normal map in the OpenGL convention glTF requires (8-bit).
- the height map, which core glTF has no slot for, as a 16-bit PNG texture referenced from the material's
  `extras["chord_pipeline"]`, together with the material's metadata, so that `load_glb` round-trips.

glTF puts UV (0, 0) at the top-left of an image, so the images are embedded as they are, top row first.
"""

from __future__ import annotations

import base64
import json
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pygltflib
import torch

from ..io.images import encode_image, load_image
from ..physics.color import linear_to_srgb, srgb_to_linear
from ..physics.normals import convert_normal_convention
from ..utils.files import atomic_write_bytes
from ..utils.image_ops import resize
from ..utils.validation import check_number
from ..utils.version import __version__
from .container import Material

__all__ = ["export_glb", "load_glb"]

EXTRAS_KEY = "chord_pipeline"
_REPEAT = 10497
_LINEAR = 9729
_LINEAR_MIPMAP_LINEAR = 9987
_FLOAT = 5126
_UNSIGNED_SHORT = 5123
_ARRAY_BUFFER = 34962
_ELEMENT_ARRAY_BUFFER = 34963
_TRIANGLES = 4


def _plane(plane_size: float, aspect: float) -> dict[str, np.ndarray]:
    """Vertex arrays of a plane in the XY plane facing +Z, `plane_size` wide and `plane_size * aspect` tall."""
    half_w, half_h = plane_size / 2.0, plane_size * aspect / 2.0
    # Vertex order: bottom-left, bottom-right, top-right, top-left (seen from +Z). The top edge (+Y) shows the
    # image's first row, which glTF addresses as v = 0.
    positions = np.array(
        [[-half_w, -half_h, 0.0], [half_w, -half_h, 0.0], [half_w, half_h, 0.0], [-half_w, half_h, 0.0]],
        dtype=np.float32,
    )
    uvs = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]], dtype=np.float32)
    normals = np.tile(np.array([0.0, 0.0, 1.0], dtype=np.float32), (4, 1))
    # Tangent = direction of increasing u (+X). glTF takes the bitangent as cross(normal, tangent) * w = +Y for
    # w = +1, which is the image's "up" (decreasing v): exactly what an OpenGL (green-up) normal map expects.
    tangents = np.tile(np.array([1.0, 0.0, 0.0, 1.0], dtype=np.float32), (4, 1))
    # Counter-clockwise seen from +Z, so the front face looks at the default viewer camera.
    indices = np.array([0, 1, 2, 0, 2, 3], dtype=np.uint16)
    return {"POSITION": positions, "NORMAL": normals, "TANGENT": tangents, "TEXCOORD_0": uvs, "indices": indices}


def _sphere(diameter: float, aspect: float, segments: int = 64, rings: int = 32) -> dict[str, np.ndarray]:
    """Vertex arrays of a UV sphere of `diameter` centred at the origin, the image's top row at the north pole.

    The texture repeats twice around the equator (and once pole to pole, times `aspect`), so the texels stay about
    square; u grows eastwards (to the viewer's right at longitude 0, which faces +Z), as on the plane. The seam column
    repeats its vertices with u = 0 and u = 2, which a tileable material hides.
    """
    radius = diameter / 2.0
    longitude = np.linspace(0.0, 2.0 * np.pi, segments + 1)  # [S+1]
    colatitude = np.linspace(0.0, np.pi, rings + 1)  # [R+1], 0 at the north pole (+Y)
    lat, lon = np.meshgrid(colatitude, longitude, indexing="ij")  # [R+1, S+1]
    normals = np.stack([np.sin(lat) * np.sin(lon), np.cos(lat), np.sin(lat) * np.cos(lon)], axis=-1)
    # Tangent = direction of increasing longitude (u); at the poles the formula still gives a unit vector.
    tangents = np.stack([np.cos(lon), np.zeros_like(lon), -np.sin(lon), np.ones_like(lon)], axis=-1)
    uvs = np.stack([lon / np.pi, lat / np.pi * aspect], axis=-1)
    row = segments + 1
    quads = [
        (r * row + s, (r + 1) * row + s, (r + 1) * row + s + 1, r * row + s + 1)
        for r in range(rings)
        for s in range(segments)
    ]
    # Counter-clockwise seen from outside.
    indices = np.array([(a, b, c, a, c, d) for a, b, c, d in quads], dtype=np.uint16).reshape(-1)
    return {
        "POSITION": (normals * radius).reshape(-1, 3).astype(np.float32),
        "NORMAL": normals.reshape(-1, 3).astype(np.float32),
        "TANGENT": tangents.reshape(-1, 4).astype(np.float32),
        "TEXCOORD_0": uvs.reshape(-1, 2).astype(np.float32),
        "indices": indices,
    }


MESHES = ("plane", "sphere")


class _BlobBuilder:
    """Accumulates bufferViews in one binary buffer, each starting on a 4-byte boundary as glTF requires."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[pygltflib.BufferView] = []

    def add(self, payload: bytes, target: int | None = None) -> int:
        self.data += b"\0" * (-len(self.data) % 4)
        self.views.append(
            pygltflib.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(payload), target=target)
        )
        self.data += payload
        return len(self.views) - 1


def export_glb(material: Material, path: str | os.PathLike, plane_size: float = 1.0, mesh: str = "plane") -> Path:
    """Writes `material` on a textured plane (or sphere) as a glTF 2.0 binary file, atomically.

    Args:
        material: The material to export (any normal convention; it is converted to OpenGL in the file).
        path: Destination `.glb` file. Missing parent folders are created.
        plane_size: Width of the plane (diameter of the sphere) in scene units (metres in glTF); the plane's height
            follows the maps' aspect ratio.
        mesh: `"plane"` (the material once, as it is) or `"sphere"` (a preview shape, the material repeated twice
            around it).

    Returns:
        The written path as a `Path`.
    """
    if not isinstance(material, Material):
        raise ValueError(f"`material` must be a chord_pipeline Material, got {type(material).__name__}.")
    if not isinstance(path, (str, os.PathLike)) or Path(path).suffix.lower() != ".glb":
        raise ValueError(f"`path` must be a str or os.PathLike ending in .glb, got {path!r}.")
    check_number("plane_size", plane_size, 0.0, exclusive_minimum=True, expected="a positive finite number")
    if mesh not in MESHES:
        raise ValueError(f"`mesh` must be one of {MESHES}, got {mesh!r}.")
    extras_metadata = {
        "tileable": material.tileable,
        "source_normal_convention": material.normal_convention,
        "metadata": material.metadata,
        "library_version": __version__,
    }
    try:
        json.dumps(extras_metadata, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise ValueError(f"`material.metadata` must be JSON-serialisable: {err}") from err

    height, width = material.size
    blob = _BlobBuilder()
    accessors = []
    attributes = {}
    shape = _plane if mesh == "plane" else _sphere
    for name, array in shape(float(plane_size), height / width).items():
        is_index = name == "indices"
        view = blob.add(array.tobytes(), _ELEMENT_ARRAY_BUFFER if is_index else _ARRAY_BUFFER)
        accessor = pygltflib.Accessor(
            bufferView=view,
            componentType=_UNSIGNED_SHORT if is_index else _FLOAT,
            count=array.shape[0],
            type="SCALAR" if is_index else f"VEC{array.shape[1]}",
        )
        if name == "POSITION":
            # Required by the glTF spec for POSITION accessors.
            accessor.min = array.min(axis=0).tolist()
            accessor.max = array.max(axis=0).tolist()
        accessors.append(accessor)
        if not is_index:
            attributes[name] = len(accessors) - 1

    normal_gl = convert_normal_convention(material.normal.unsqueeze(0), material.normal_convention, "opengl")
    textures_png = {
        "basecolor": encode_image(material.basecolor, "png", 8),
        "metallic_roughness": encode_image(material.orm(), "png", 8),
        "normal": encode_image(normal_gl, "png", 8),
        "height": encode_image(material.height, "png", 16),
    }
    images, textures, texture_index = [], [], {}
    for name, png in textures_png.items():
        images.append(pygltflib.Image(bufferView=blob.add(png), mimeType="image/png", name=name))
        textures.append(pygltflib.Texture(sampler=0, source=len(images) - 1, name=name))
        texture_index[name] = len(textures) - 1

    gltf_material = pygltflib.Material(
        name=str(material.metadata.get("name", "chord_material")),
        pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
            baseColorFactor=[1.0, 1.0, 1.0, 1.0],
            metallicFactor=1.0,
            roughnessFactor=1.0,
            baseColorTexture=pygltflib.TextureInfo(index=texture_index["basecolor"]),
            metallicRoughnessTexture=pygltflib.TextureInfo(index=texture_index["metallic_roughness"]),
        ),
        normalTexture=pygltflib.NormalMaterialTexture(index=texture_index["normal"], scale=1.0),
        occlusionTexture=(
            pygltflib.OcclusionTextureInfo(index=texture_index["metallic_roughness"], strength=1.0)
            if material.ambient_occlusion is not None
            else None
        ),
        # Visible from behind as well: the plane is a preview, not a closed mesh.
        doubleSided=mesh == "plane",
        extras={EXTRAS_KEY: {**extras_metadata, "height_texture": texture_index["height"]}},
    )
    gltf = pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0", generator=f"chord_pipeline {__version__}"),
        scene=0,
        scenes=[pygltflib.Scene(nodes=[0])],
        nodes=[pygltflib.Node(mesh=0, name=f"material_{mesh}")],
        meshes=[
            pygltflib.Mesh(
                name=f"material_{mesh}",
                primitives=[
                    pygltflib.Primitive(
                        attributes=pygltflib.Attributes(**attributes),
                        indices=len(accessors) - 1,
                        material=0,
                        mode=_TRIANGLES,
                    )
                ],
            )
        ],
        accessors=accessors,
        bufferViews=blob.views,
        buffers=[pygltflib.Buffer(byteLength=len(blob.data))],
        images=images,
        samplers=[pygltflib.Sampler(magFilter=_LINEAR, minFilter=_LINEAR_MIPMAP_LINEAR, wrapS=_REPEAT, wrapT=_REPEAT)],
        textures=textures,
        materials=[gltf_material],
    )
    gltf.set_binary_blob(bytes(blob.data))
    return atomic_write_bytes(path, b"".join(gltf.save_to_bytes()))


def _image_bytes(gltf: pygltflib.GLTF2, image_index: int, base_dir: Path) -> bytes:
    """The encoded content of image `image_index`: from a bufferView, a data URI or a file next to the glb."""
    image = gltf.images[image_index]
    if image.bufferView is not None:
        view = gltf.bufferViews[image.bufferView]
        blob = gltf.binary_blob()
        if blob is None or view.buffer != 0:
            raise ValueError(f"image {image_index} lives in a buffer other than the glb's binary chunk")
        start = view.byteOffset or 0
        if start + view.byteLength > len(blob):
            raise ValueError(f"image {image_index} extends past the end of the binary chunk")
        return bytes(blob[start : start + view.byteLength])
    uri = image.uri or ""
    if uri.startswith("data:"):
        return base64.b64decode(uri.split(",", 1)[1])
    # An external image: only next to (or below) the glb, so a crafted file cannot read arbitrary local files.
    candidate = (base_dir / uri).resolve()
    if base_dir.resolve() not in candidate.parents or not candidate.is_file():
        raise ValueError(f"image {image_index} refers to {uri!r}, which is not a file beside the glb")
    return candidate.read_bytes()


def _texture(gltf: pygltflib.GLTF2, texture_index: int | None, base_dir: Path, channels: int) -> torch.Tensor | None:
    if texture_index is None:
        return None
    texture = gltf.textures[texture_index]
    if texture.source is None:
        raise ValueError(f"texture {texture_index} has no image source (extension-only textures are not supported)")
    return load_image(_image_bytes(gltf, texture.source, base_dir), channels=channels, min_size=1)


def load_glb(path: str | os.PathLike) -> Material:
    """Reads the first material of a glTF 2.0 binary file back as a `Material` (DirectX normals).

    Files written by `export_glb` round-trip within 8-bit precision (16-bit for the height map) with their
    metadata. For other files, the glTF factors are applied to the textures, textures of a different size are
    resized to the base colour's, and missing maps are filled: base colour and metallic-roughness from their
    factors, a flat normal, and a constant 0.5 height (listed in `metadata["filled_maps"]`).

    Args:
        path: A `.glb` file.

    Returns:
        The `Material`.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"`path` must be a str or os.PathLike, got {type(path).__name__}.")
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"`path` {str(path)!r} does not exist or is not a file.")
    data = path.read_bytes()
    try:
        if len(data) < 20 or data[:4] != b"glTF":
            raise ValueError("not a glTF binary (missing the 'glTF' magic)")
        declared_length = struct.unpack("<I", data[8:12])[0]
        if declared_length > len(data):
            raise ValueError(f"truncated: the header declares {declared_length} bytes, the file has {len(data)}")
        gltf = pygltflib.GLTF2.load_from_bytes(data)
        if gltf is None or not gltf.materials:
            raise ValueError("it contains no material")
        source = gltf.materials[0]
        pbr = source.pbrMetallicRoughness or pygltflib.PbrMetallicRoughness()
        extras = (source.extras or {}).get(EXTRAS_KEY, {}) if isinstance(source.extras, dict) else {}
        base_dir = path.parent

        def index_of(info: Any) -> int | None:
            return None if info is None else info.index

        basecolor = _texture(gltf, index_of(pbr.baseColorTexture), base_dir, 3)
        packed = _texture(gltf, index_of(pbr.metallicRoughnessTexture), base_dir, 3)
        normal = _texture(gltf, index_of(source.normalTexture), base_dir, 3)
        occlusion = _texture(gltf, index_of(source.occlusionTexture), base_dir, 3)
        height = _texture(gltf, extras.get("height_texture"), base_dir, 1)
    except ValueError as err:
        raise ValueError(f"`path` {str(path)!r} is not a usable glb: {err}") from err
    except (struct.error, KeyError, IndexError, TypeError, AttributeError, UnicodeDecodeError, OSError) as err:
        raise ValueError(f"`path` {str(path)!r} is not a readable glb (truncated or corrupt): {err}") from err

    present = [t for t in (basecolor, packed, normal, occlusion, height) if t is not None]
    if not present:
        raise ValueError(f"`path` {str(path)!r}: its first material has no texture to take a size from.")
    size = tuple(present[0].shape[-2:])

    def fit(tensor: torch.Tensor) -> torch.Tensor:
        return resize(tensor, size).clamp(0.0, 1.0)

    filled = []
    factor = torch.tensor([float(c) for c in (pbr.baseColorFactor or [1.0] * 4)[:3]]).view(1, 3, 1, 1)
    if basecolor is None:
        basecolor = linear_to_srgb(factor.expand(1, 3, *size))
        filled.append("basecolor")
    else:
        basecolor = fit(basecolor)
        if not torch.all(factor == 1.0):
            # glTF multiplies the *linear* texture colour by the factor.
            basecolor = linear_to_srgb(srgb_to_linear(basecolor) * factor)
    roughness_factor = 1.0 if pbr.roughnessFactor is None else float(pbr.roughnessFactor)
    metallic_factor = 1.0 if pbr.metallicFactor is None else float(pbr.metallicFactor)
    if packed is None:
        packed = torch.ones(1, 3, *size)
        filled.extend(["roughness", "metalness"])
    packed = fit(packed)
    roughness = (packed[:, 1:2] * roughness_factor).clamp(0.0, 1.0)
    metalness = (packed[:, 2:3] * metallic_factor).clamp(0.0, 1.0)
    if normal is None:
        normal = torch.tensor([0.5, 0.5, 1.0]).view(1, 3, 1, 1).expand(1, 3, *size)
        filled.append("normal")
    normal = convert_normal_convention(fit(normal), "opengl", "directx")
    ambient_occlusion = None
    if occlusion is not None:
        strength = 1.0 if source.occlusionTexture.strength is None else float(source.occlusionTexture.strength)
        ambient_occlusion = (1.0 + strength * (fit(occlusion)[:, :1] - 1.0)).clamp(0.0, 1.0)
    if height is None:
        height = torch.full((1, 1, *size), 0.5)
        filled.append("height")
    else:
        height = fit(height)

    metadata = dict(extras.get("metadata") or {})
    if filled:
        metadata["filled_maps"] = filled
    return Material(
        basecolor=basecolor[0].contiguous(),
        normal=normal[0].contiguous(),
        height=height[0].contiguous(),
        roughness=roughness[0].contiguous(),
        metalness=metalness[0].contiguous(),
        ambient_occlusion=None if ambient_occlusion is None else ambient_occlusion[0].contiguous(),
        normal_convention="directx",
        metadata=metadata,
        tileable=bool(extras.get("tileable", False)),
    )
