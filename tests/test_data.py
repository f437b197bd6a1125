"""Tests of `chord_pipeline.data`: rendered training inputs, normal-consistent augmentations, and the datasets."""

from __future__ import annotations

import logging
import math
import warnings
from pathlib import Path

import pytest
import torch
from torch.utils.data import DataLoader

from chord_pipeline.data import (
    TARGET_MAPS,
    MaterialFolderDataset,
    ProceduralMaterialDataset,
    flip,
    flip_lights,
    item_generator,
    random_crop,
    random_dihedral,
    render_evaluation_images,
    render_training_image,
    resize,
    rot90,
    rot90_lights,
)
from chord_pipeline.evaluation.lights import chord_light, corner_lights
from chord_pipeline.materials import Material
from chord_pipeline.physics.color import linear_to_srgb
from chord_pipeline.physics.height import height_to_normal
from chord_pipeline.physics.render import Lights, render
from chord_pipeline.procedural import generate_material

TOLERANCE = 1e-4


@pytest.fixture(scope="module")
def cobblestones() -> Material:
    return generate_material("cobblestones", 64, seed=1)


def _render(maps, lights: Lights, mode: str = "physical", view: str = "orthographic") -> torch.Tensor:
    if isinstance(maps, Material):
        maps = maps.maps
    return render(
        maps["basecolor"][None],
        maps["normal"][None],
        maps["roughness"][None],
        maps["metalness"][None],
        lights,
        mode,
        view,
    )[0]


# The transforms under test: (name, transform of a material, transform of the lights, the same move of pixels).
TRANSFORMS = [
    *[
        (
            f"rot90 k={k}",
            lambda m, k=k: rot90(m, k),
            lambda lights, k=k: rot90_lights(lights, k),
            lambda t, k=k: torch.rot90(t, k, (-2, -1)),
        )
        for k in (1, 2, 3)
    ],
    (
        "flip horizontal",
        lambda m: flip(m, "horizontal"),
        lambda lights: flip_lights(lights, "horizontal"),
        lambda t: t.flip(-1),
    ),
    (
        "flip vertical",
        lambda m: flip(m, "vertical"),
        lambda lights: flip_lights(lights, "vertical"),
        lambda t: t.flip(-2),
    ),
]


# --------------------------------------------------------------------------------------------- augmentations


@pytest.mark.parametrize("name, transform, transform_lights, move", TRANSFORMS, ids=[t[0] for t in TRANSFORMS])
def test_transform_commutes_with_rendering(cobblestones, name, transform, transform_lights, move):
    # render(T(material), T(light)) == T(render(material, light)). The orthographic camera makes the view vector the
    # same at every pixel, so the comparison tests only how normals and light vectors transform.
    light = Lights.from_angles(30.0, 40.0)
    expected = move(_render(cobblestones, light))
    actual = _render(transform(cobblestones), transform_lights(light))
    assert actual.shape == expected.shape
    assert (actual - expected).abs().max() < TOLERANCE, name

    # The test can fail: moving the normal map's pixels without turning its vectors breaks the equality.
    pixels_only = {key: move(tensor) for key, tensor in cobblestones.maps.items()}
    wrong = _render(pixels_only, transform_lights(light))
    assert (wrong - expected).abs().max() > 0.05
    assert (wrong - expected).abs().mean() > 0.01


@pytest.mark.parametrize("name, transform, transform_lights, move", TRANSFORMS, ids=[t[0] for t in TRANSFORMS])
def test_transform_commutes_with_perspective_and_point_lights(name, transform, transform_lights, move):
    # The perspective camera does not break the equality either, for any k or flip: it sits on the axis through the
    # plane's centre and the pixel centres are symmetric about that axis (each axis of the map spans the same plane
    # size), so moving a pixel moves its view vector by the same rotation or mirror image. Point-light positions
    # transform like directions for the same reason. A non-square map checks that odd k handle H != W.
    material = generate_material("bricks", (48, 64), seed=2)
    lights = Lights.cat([chord_light(135.0), Lights.point((1.0, -2.0, 5.0))])
    for mode in ("reference", "physical"):
        expected = move(_render(material, lights, mode, "perspective"))
        actual = _render(transform(material), transform_lights(lights), mode, "perspective")
        assert (actual - expected).abs().max() < TOLERANCE, (name, mode)


@pytest.mark.parametrize("name, transform, transform_lights, move", TRANSFORMS, ids=[t[0] for t in TRANSFORMS])
def test_transformed_normals_match_transformed_height(name, transform, transform_lights, move):
    # The renderer tests above only show that normals and lights are transformed *alike*: N.L and N.H are unchanged
    # by any rotation applied to both, so a consistently wrong turn (say clockwise for both) would pass them. Here
    # the geometry pins the absolute orientation: the normals of the moved height field must be the moved normals.
    # A smooth field keeps the half-pixel shift between forward and backward differences (a flipped forward
    # difference is a backward one) small.
    rows = torch.arange(48.0)[:, None] / 48
    cols = torch.arange(64.0)[None] / 64
    height = (
        0.5
        + 0.2 * torch.sin(2 * math.pi * (cols + 2 * rows) + 0.3)
        + 0.15 * torch.cos(2 * math.pi * (2 * cols - rows))
    )
    normal = height_to_normal(height[None, None], 8.0)[0]
    moved = transform({"height": height[None], "normal": normal})
    expected = height_to_normal(moved["height"][None], 8.0)[0]
    assert (moved["normal"] - expected).abs().max() < 0.08, name
    assert (move(normal) - expected).abs().max() > 0.15  # pixels moved, vectors not turned
    # Vectors turned by a further half turn (for k = 1: clockwise instead of counter-clockwise) are wrong too.
    half_turned = torch.cat([1.0 - moved["normal"][:2], moved["normal"][2:]])
    assert (half_turned - expected).abs().max() > 0.15


def test_rot90_turns_normal_vectors():
    # A surface facing right (x > 0) turned a quarter counter-clockwise faces up: y < 0, i.e. G < 0.5 in DirectX.
    normal = torch.full((3, 4, 4), 0.5)
    normal[0], normal[2] = 0.9, 0.8
    turned = rot90({"normal": normal}, 1)["normal"]
    assert torch.allclose(turned[0], torch.full((4, 4), 0.5)) and torch.allclose(turned[1], torch.full((4, 4), 0.1))
    assert torch.equal(rot90({"normal": normal}, 4)["normal"], normal)
    assert torch.allclose(rot90({"normal": normal}, -1)["normal"], rot90({"normal": normal}, 3)["normal"])
    # Mirrors negate one component each.
    assert torch.allclose(flip({"normal": normal}, "horizontal")["normal"][0], torch.full((4, 4), 0.1))
    normal[0], normal[1] = 0.5, 0.9
    assert torch.allclose(flip({"normal": normal}, "vertical")["normal"][1], torch.full((4, 4), 0.1))


def test_transforms_respect_opengl_normals_and_batches(cobblestones):
    opengl = cobblestones.with_normal_convention("opengl")
    for _, transform, _, _ in TRANSFORMS:
        turned = transform(opengl)
        assert isinstance(turned, Material) and turned.normal_convention == "opengl"
        assert torch.allclose(
            turned.with_normal_convention("directx").normal, transform(cobblestones).normal, atol=1e-6
        )
        # Batched [B, C, H, W] dicts are transformed map by map like unbatched ones.
        batched = transform(cobblestones.to_batch())
        assert torch.equal(batched["normal"][0], transform(cobblestones).normal)
        assert torch.equal(batched["height"][0], transform(cobblestones).height)


def test_random_crop_and_resize(cobblestones):
    maps = cobblestones.maps
    crop = random_crop(maps, 24, torch.Generator().manual_seed(0))
    assert all(tensor.shape[-2:] == (24, 24) for tensor in crop.values())
    again = random_crop(maps, 24, torch.Generator().manual_seed(0))
    assert all(torch.equal(crop[key], again[key]) for key in crop)
    # Wrap-around crops are windows of the periodically tiled material, starting anywhere.
    tiled = cobblestones.height.repeat(1, 2, 2)
    for seed in range(8):
        wrapped = random_crop(maps, (40, 48), torch.Generator().manual_seed(seed), wrap=True)["height"]
        windows = tiled.unfold(1, 40, 1).unfold(2, 48, 1)  # [1, rows, cols, 40, 48]
        assert (windows == wrapped[0]).flatten(3).all(dim=-1).any()
    centre = random_crop(cobblestones, 32, center=True)
    assert (
        isinstance(centre, Material)
        and not centre.tileable
        and torch.equal(centre.height, maps["height"][:, 16:48, 16:48])
    )
    assert random_crop(cobblestones, 64, torch.Generator(), wrap=True).tileable

    big = resize(cobblestones, (96, 80))
    assert big.size == (96, 80)
    lengths = (big.normal * 2 - 1).norm(dim=0)
    assert torch.allclose(lengths, torch.ones_like(lengths), atol=1e-3)  # re-normalised, within encoding rounding
    assert 0.0 <= float(big.basecolor.min()) and float(big.basecolor.max()) <= 1.0
    dihedral = random_dihedral(maps, torch.Generator().manual_seed(3))
    assert {key: t.shape for key, t in dihedral.items()} == {key: t.shape for key, t in maps.items()}
    # Non-square maps keep their shape (no quarter turns) unless asked otherwise; all 8 transforms are drawn.
    wide = random_crop(maps, (16, 24), center=True)
    shapes = {random_dihedral(wide, torch.Generator().manual_seed(s))["height"].shape for s in range(16)}
    assert shapes == {(1, 16, 24)}
    shapes = {
        random_dihedral(wide, torch.Generator().manual_seed(s), keep_shape=False)["height"].shape for s in range(16)
    }
    assert shapes == {(1, 16, 24), (1, 24, 16)}
    results = {random_dihedral(maps, torch.Generator().manual_seed(s))["height"].numpy().tobytes() for s in range(64)}
    assert len(results) == 8


def test_augment_bad_arguments(cobblestones):
    with pytest.raises(ValueError, match="`k`"):
        rot90(cobblestones, 1.0)
    with pytest.raises(ValueError, match="`k`"):
        rot90(cobblestones, True)
    with pytest.raises(ValueError, match="`direction`"):
        flip(cobblestones, "diagonal")
    with pytest.raises(ValueError, match="`size`"):
        random_crop(cobblestones, 0)
    with pytest.raises(ValueError, match="`size`"):
        random_crop(cobblestones, 65)
    with pytest.raises(ValueError, match="`generator`"):
        random_crop(cobblestones, 8, generator=0)
    with pytest.raises(ValueError, match="`maps`"):
        rot90({"height": torch.zeros(1, 4, 4), "roughness": torch.zeros(1, 5, 4)})
    with pytest.raises(ValueError, match="`size`"):
        resize(cobblestones, (-1, 4))
    with pytest.raises(ValueError, match="`lights`"):
        rot90_lights("light", 1)


# --------------------------------------------------------------------------------------------------- rendering


def test_render_training_image(cobblestones):
    image, lights = render_training_image(cobblestones, generator=torch.Generator().manual_seed(0))
    assert image.shape == (1, 3, 64, 64) and image.dtype == torch.float32
    assert 0.0 <= float(image.min()) and float(image.max()) <= 1.0
    assert lights.vectors.shape == (1, 1, 3)

    other = render_training_image(cobblestones, light=chord_light(315.0)).image
    assert (other - render_training_image(cobblestones, light=chord_light(135.0)).image).abs().mean() > 0.01

    # With a given light: exactly the reference renderer, clipped and sRGB encoded.
    result = render_training_image(cobblestones, light=chord_light(135.0))
    radiance = render(
        cobblestones.basecolor[None],
        cobblestones.normal[None],
        cobblestones.roughness[None],
        cobblestones.metalness[None],
        chord_light(135.0),
        mode="reference",
    )
    assert torch.equal(result.image, linear_to_srgb(radiance[:, 0]))
    assert torch.equal(result.light_directions, chord_light(135.0).vectors)

    # Batched maps get one random light each; an OpenGL material renders like its DirectX twin.
    batch = {key: torch.stack([tensor, tensor]) for key, tensor in cobblestones.maps.items()}
    batched = render_training_image(batch, generator=torch.Generator().manual_seed(1))
    assert batched.image.shape == (2, 3, 64, 64) and batched.lights.vectors.shape == (2, 1, 3)
    assert not torch.equal(batched.lights.vectors[0], batched.lights.vectors[1])
    opengl = render_training_image(cobblestones.with_normal_convention("opengl"), light=chord_light(135.0)).image
    assert (opengl - result.image).abs().max() < 1e-5


def test_render_evaluation_images(cobblestones):
    images = render_evaluation_images(cobblestones)
    assert images.shape == (4, 3, 64, 64) and 0.0 <= float(images.min()) and float(images.max()) <= 1.0
    corners = corner_lights()
    second = Lights(corners.vectors[1:2], corners.intensity[1:2], corners.is_point[1:2])
    assert torch.allclose(images[1], render_training_image(cobblestones, light=second).image[0], atol=1e-6)
    assert render_evaluation_images(cobblestones.to_batch()).shape == (1, 4, 3, 64, 64)


def test_rendering_bad_arguments(cobblestones):
    with pytest.raises(ValueError, match="`maps_or_material`"):
        render_training_image({"basecolor": cobblestones.basecolor})
    with pytest.raises(ValueError, match="`maps_or_material`"):
        render_training_image("material")
    with pytest.raises(ValueError, match="`light`"):
        render_training_image(cobblestones, light=corner_lights())
    with pytest.raises(ValueError, match="`light`"):
        render_training_image(cobblestones, light=(0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="`generator`"):
        render_training_image(cobblestones, generator=3)


# ---------------------------------------------------------------------------------------- procedural dataset


def _assert_item(item: dict, size: tuple[int, int]) -> None:
    channels = {"image": 3, "basecolor": 3, "normal": 3, "height": 1, "roughness": 1, "metalness": 1}
    for key, count in channels.items():
        tensor = item[key]
        assert tensor.shape == (count, *size) and tensor.dtype == torch.float32, key
        assert 0.0 <= float(tensor.min()) and float(tensor.max()) <= 1.0, key
    assert item["light_direction"].shape == (3,) and item["light_direction"].dtype == torch.float32
    assert isinstance(item["caption"], str) and item["caption"]
    assert isinstance(item["family"], str)


def _items_equal(a: dict, b: dict) -> bool:
    return all(torch.equal(a[k], b[k]) if torch.is_tensor(a[k]) else a[k] == b[k] for k in a) and a.keys() == b.keys()


def test_procedural_dataset_is_deterministic():
    dataset = ProceduralMaterialDataset(8, size=32, render_size=48, seed=5)
    assert len(dataset) == 8
    later = dataset[6]
    first = dataset[2]
    # A new instance, read in another order, after touching the global random state, gives the same items.
    torch.manual_seed(1234)
    fresh = ProceduralMaterialDataset(8, size=32, render_size=48, seed=5)
    assert _items_equal(fresh[2], first) and _items_equal(fresh[6], later) and _items_equal(dataset[-6], first)
    assert not torch.equal(first["image"], later["image"])
    assert not torch.equal(first["light_direction"], later["light_direction"])
    other_seed = ProceduralMaterialDataset(8, size=32, render_size=48, seed=6)[2]
    assert not torch.equal(other_seed["basecolor"], first["basecolor"])
    _assert_item(first, (32, 32))
    # The item's light reproduces its image with the reference renderer.
    light = Lights.directional(first["light_direction"], normalize=False)
    assert torch.allclose(render_training_image(first, light=light).image[0], first["image"])
    # item_generator hashes (seed, index): neighbouring seeds/indices are unrelated streams.
    assert torch.rand(1, generator=item_generator(0, 1)) != torch.rand(1, generator=item_generator(1, 0))


def test_procedural_dataset_options_and_loader():
    dataset = ProceduralMaterialDataset(4, size=(32, 24), seed=0, families=["tiles", "leather"], augment=False)
    families = {dataset[i]["family"] for i in range(4)}
    assert families <= {"tiles", "leather"}
    item = dataset[0]
    _assert_item(item, (32, 24))
    # Without augmentation the maps are the generated material itself (its centre crop at render_size = size).
    material = dataset.material(0)
    assert torch.equal(item["height"], material.height) and item["caption"] == material.metadata["caption"]

    batch = next(iter(DataLoader(dataset, batch_size=2, num_workers=0)))
    assert batch["image"].shape == (2, 3, 32, 24) and batch["light_direction"].shape == (2, 3)
    assert isinstance(batch["caption"], list) and len(batch["caption"]) == 2
    assert isinstance(batch["family"], list) and batch["family"][0] == item["family"]
    # Augmented non-square items keep their shape, so they batch too.
    augmented = ProceduralMaterialDataset(4, size=(32, 24), render_size=40, seed=0, families=["tiles", "leather"])
    assert next(iter(DataLoader(augmented, batch_size=4)))["normal"].shape == (4, 3, 32, 24)


def test_procedural_dataset_bad_arguments():
    with pytest.raises(ValueError, match="`size`"):
        ProceduralMaterialDataset(4, size=0)
    with pytest.raises(ValueError, match="`size`"):
        ProceduralMaterialDataset(4, size=-32)
    with pytest.raises(ValueError, match="`length`"):
        ProceduralMaterialDataset(0)
    with pytest.raises(ValueError, match="`families`"):
        ProceduralMaterialDataset(4, families=["bricks", "lava"])
    with pytest.raises(ValueError, match="`families`"):
        ProceduralMaterialDataset(4, families=[])
    with pytest.raises(ValueError, match="`render_size`"):
        ProceduralMaterialDataset(4, size=64, render_size=32)
    with pytest.raises(ValueError, match="`seed`"):
        ProceduralMaterialDataset(4, seed=-1)
    dataset = ProceduralMaterialDataset(2, size=16)
    with pytest.raises(IndexError):
        dataset[2]
    with pytest.raises(ValueError, match="`index`"):
        dataset["0"]


# ----------------------------------------------------------------------------------------- folder dataset


@pytest.fixture(scope="module")
def material_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("materials")
    # A MatSynth-style folder: maps by conventional names, `metallic.png`, no material.json, in a category folder.
    matsynth = generate_material("bricks", 64, seed=3).save(root / "stone" / "old_bricks")
    (matsynth / "metalness.png").rename(matsynth / "metallic.png")
    (matsynth / "material.json").unlink()
    (matsynth / "ambient_occlusion.png").unlink()
    # A small saved material (smaller than the crops) with a caption file.
    small = generate_material("hammered_copper", 32, seed=4).save(root / "copper")
    (small / "caption.txt").write_text("  hammered copper, small  \n", encoding="utf-8")
    # A broken material: its base colour is not an image.
    broken = root / "broken"
    broken.mkdir()
    for name in ("basecolor", "normal", "height", "roughness"):
        (broken / f"{name}.png").write_bytes(b"this is not a png")
    # Not materials: a folder of notes, and a hidden staging folder.
    (root / "notes").mkdir()
    (root / "notes" / "readme.txt").write_text("hello", encoding="utf-8")
    (root / ".hidden").mkdir()
    generate_material("tiles", 16, seed=0).save(root / ".hidden" / "staged")
    return root


def test_folder_dataset_loads_and_skips(material_root, caplog):
    with pytest.warns(UserWarning, match="skipped 1 of 3"), caplog.at_level(logging.WARNING):
        dataset = MaterialFolderDataset(material_root, size=48, seed=0)
    assert [folder.name for folder in dataset.folders] == ["copper", "old_bricks"]
    assert [folder.name for folder, _ in dataset.skipped] == ["broken"] and "not a readable image" in caplog.text
    assert len(dataset) == 2

    items = [dataset[i] for i in range(2)]
    for item in items:
        _assert_item(item, (48, 48))
    copper, bricks = items
    assert copper["caption"] == "hammered copper, small" and copper["family"] == "hammered_copper"
    assert bricks["caption"] == "old_bricks" and bricks["family"] == "stone"
    assert float(bricks["metalness"].max()) == 0.0  # read from metallic.png
    with pytest.warns(UserWarning, match="skipped 1 of 3"):
        again = MaterialFolderDataset(material_root, size=48, seed=0)
    assert _items_equal(again[1], bricks)

    batch = next(iter(DataLoader(dataset, batch_size=2, num_workers=0)))
    assert batch["image"].shape == (2, 3, 48, 48) and batch["caption"] == ["hammered copper, small", "old_bricks"]


def test_folder_dataset_resizes_and_crops(material_root):
    dataset = MaterialFolderDataset(material_root / "stone" / "old_bricks", size=(24, 40), augment=False)
    assert len(dataset) == 1 and dataset.folders == [material_root / "stone" / "old_bricks"]
    item = dataset[0]
    _assert_item(item, (24, 40))
    material = dataset.load_material(0)
    assert torch.equal(item["height"], material.height[:, 20:44, 12:52])  # the centre crop, at full resolution
    scaled = MaterialFolderDataset(material_root / "stone", size=16, scale=0.5, augment=False)[0]
    assert torch.allclose(scaled["height"], resize(material, 32).height[:, 8:24, 8:24])
    # A material smaller than the crop is resized up to cover it (32 x 32 -> 48 x 48 here, then cropped whole).
    copper = MaterialFolderDataset(material_root / "copper", size=48, augment=False)
    upscaled = resize(copper.load_material(0), 48)
    item = copper[0]
    _assert_item(item, (48, 48))
    assert all(torch.equal(item[name], getattr(upscaled, name)) for name in TARGET_MAPS)


def test_folder_dataset_skips_materials_that_fail_at_load_time(material_root):
    # Without the header check the broken folder is indexed, fails when loaded, and is replaced by the next one.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dataset = MaterialFolderDataset(material_root, size=32, verify_headers=False)
    assert [folder.name for folder in dataset.folders] == ["broken", "copper", "old_bricks"]
    with pytest.warns(UserWarning, match="broken"):
        item = dataset[0]
    assert item["caption"] == "hammered copper, small"
    assert [folder.name for folder, _ in dataset.skipped] == ["broken"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # reported once, not on every item
        assert dataset[0]["caption"] == "hammered copper, small"


def test_folder_dataset_bad_arguments(material_root, tmp_path):
    with pytest.raises(ValueError, match="`root`"):
        MaterialFolderDataset(tmp_path / "missing")
    with pytest.raises(ValueError, match="`root`"):
        MaterialFolderDataset(tmp_path)  # exists, but holds no material
    with pytest.raises(ValueError, match="`size`"):
        MaterialFolderDataset(material_root, size=0)
    with pytest.raises(ValueError, match="`scale`"):
        MaterialFolderDataset(material_root, scale=0.0)
    with pytest.raises(ValueError, match="`defaults`"):
        MaterialFolderDataset(material_root, defaults={"metalness": 2.0})
    with pytest.raises(ValueError, match="`normal_convention`"):
        MaterialFolderDataset(material_root, normal_convention="vulkan")


def test_target_maps():
    assert TARGET_MAPS == ("basecolor", "normal", "height", "roughness", "metalness")
