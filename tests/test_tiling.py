"""Whether an image tiles (`tileability`, `is_tileable`), making a photo tileable (`make_tileable`), and what an
estimate does with an input that does not tile (`decide_tiling`, `LoadedEstimator.estimate`)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import PIL.Image
import pytest
import torch

from chord_pipeline import generate_material, load_image, make_tileable, seam_score
from chord_pipeline.loading import NON_PERIODIC_PADDING, classic_estimator
from chord_pipeline.materials.tiling import (
    TILEABLE_THRESHOLD,
    decide_tiling,
    is_tileable,
    min_error_path,
    tileability,
)
from chord_pipeline.utils.image_ops import resize, resize_periodic

pytestmark = pytest.mark.usefixtures("one_thread")

SIZE = 96
# Crops of the example textures that do not tile (rows, columns of the 1024 px image): each scores above 3.
CROPS = {
    "stone": (slice(100, 612), slice(300, 812)),
    "fabric": (slice(200, 712), slice(137, 649)),
    "wood": (slice(50, 562), slice(201, 713)),
    "wild_1": (slice(0, 1024), slice(0, 1024)),  # an aerial photo, whole
}


def interior(image: torch.Tensor) -> torch.Tensor:
    """The central half of each side."""
    height, width = image.shape[-2:]
    return image[..., height // 4 : height - height // 4, width // 4 : width - width // 4]


@pytest.fixture(scope="module")
def photos(shared_images: Path) -> dict[str, torch.Tensor]:
    """Photos that do not tile, at `SIZE` px: crops of the example textures, the aerial photo, the rusty metal."""
    images = {}
    for name, (rows, cols) in CROPS.items():
        images[name] = resize(load_image(shared_images / f"{name}.jpg")[..., rows, cols], (SIZE, SIZE)).clamp(0, 1)
    images["metal"] = resize(load_image(shared_images / "metal.jpg"), (SIZE, SIZE)).clamp(0, 1)
    return images


@pytest.fixture(scope="module")
def textures(shared_images: Path) -> dict[str, torch.Tensor]:
    """The example textures that tile, at their 1024 px and resampled periodically to `SIZE` px."""
    images = {}
    for name in ("fabric", "stone", "wood"):
        full = load_image(shared_images / f"{name}.jpg")
        images[name] = full
        if name != "wood":  # the wood's plank edges fall on its borders at 96 px (1.7): not a clear case
            images[f"{name}_{SIZE}"] = resize_periodic(full, (SIZE, SIZE)).clamp(0, 1)
    return images


# ------------------------------------------------------------------------------------------------ measuring


def test_the_detector_separates_the_examples(photos, textures) -> None:
    # The example textures tile (about 1), photos and crops that do not tile score well above the threshold.
    for name, image in textures.items():
        assert tileability(image) < 1.4, name
        assert is_tileable(image), name
    for name, image in photos.items():
        assert tileability(image) > 3.0, name
        assert not is_tileable(image), name


def test_the_detector_on_periodic_procedural_materials() -> None:
    # Fine regular patterns (woven fabric, leather grain, planks) cut anywhere may step no more across the cut than
    # beside it, and so read as tiling: the measure sees steps, not the pattern's phase. These families do not.
    for family in ("bricks", "metal_plates", "rock_ground", "bark", "hammered_copper"):
        basecolor = generate_material(family, 128, seed=0).basecolor
        assert tileability(basecolor) < 1.4, family
        for crop in (basecolor[:, 10:100, 18:122], basecolor[:, 37:, :91]):
            assert tileability(crop) > 3.0, family


def test_tileability_checks_its_input() -> None:
    image = torch.rand(3, 16, 16)
    assert tileability(image) == pytest.approx(seam_score(image[None]).item())
    assert tileability(PIL.Image.new("RGB", (16, 16), (10, 20, 30))) == 0.0  # a flat image: no seam
    with pytest.raises(ValueError, match="single image"):
        tileability(torch.rand(2, 3, 16, 16))
    with pytest.raises(ValueError, match="`image`"):
        tileability(np.zeros((16, 16, 3)))
    with pytest.raises(ValueError, match="`threshold`"):
        is_tileable(image, threshold=0)


# ------------------------------------------------------------------------------------------------ the parts


def test_min_error_path_is_the_cheapest_connected_path() -> None:
    cost = np.random.default_rng(0).random((6, 4))
    paths = itertools.product(range(4), repeat=6)
    steps = [q for q in paths if all(abs(a - b) <= 1 for a, b in itertools.pairwise(q))]
    for closed in (False, True):
        allowed = [q for q in steps if not closed or abs(q[0] - q[-1]) <= 1]
        best = min(sum(cost[i, k] for i, k in enumerate(q)) for q in allowed)
        path = min_error_path(cost, closed=closed)
        assert tuple(path) in allowed
        assert cost[np.arange(6), path].sum() == pytest.approx(best)
    # A batch of tables gives each one its own path.
    batch = np.stack([cost, cost[::-1]])
    assert np.array_equal(min_error_path(batch)[1], min_error_path(cost[::-1]))
    with pytest.raises(ValueError, match="`cost`"):
        min_error_path(-cost)


# ------------------------------------------------------------------------------------------------ make_tileable


def test_make_tileable_makes_photos_tile_and_keeps_their_interior(photos) -> None:
    for name, image in photos.items():
        tiled = make_tileable(image)
        assert tiled.shape == image.shape and tiled.dtype == image.dtype
        assert tileability(tiled) < 1.5, name
        # Each colour channel of the interior keeps its mean and standard deviation within 5%: it is the photo.
        inside, before = interior(tiled), interior(image)
        assert torch.allclose(inside.mean(dim=(-2, -1)), before.mean(dim=(-2, -1)), rtol=0.05), name
        assert torch.allclose(inside.std(dim=(-2, -1)), before.std(dim=(-2, -1)), rtol=0.05), name
        assert torch.allclose(inside, before, atol=1e-4), name  # float rounding of the FFT blends


def test_make_tileable_joins_a_light_falloff_smoothly() -> None:
    # A noise texture under a strong falloff from top to bottom: the light must not step anywhere, at the borders
    # (it tiles) or where the centre's strips join the rest (no row mean jumps).
    noise = torch.rand(1, 3, 80, 72, generator=torch.Generator().manual_seed(0))
    image = (0.15 + 0.6 * torch.linspace(1, 0, 80).view(80, 1) + 0.1 * noise).clamp(0, 1)
    tiled = make_tileable(image)
    assert tileability(image) > 5 and tileability(tiled) < 1.5
    rows = tiled.mean(dim=(1, 3))[0]  # [H]
    steps = (rows - rows.roll(1)).abs()  # wrap-around step included
    # The falloff is 0.0076 a row; the ramps that join the centre's light spread its 0.3 difference over a tenth of
    # the image (about 0.03 a row at most), where a seam or a hard join would step by about 0.3 at once.
    assert steps.max() < 0.06


def test_make_tileable_keeps_the_kind_of_its_input(photos) -> None:
    image = photos["stone"]
    pil = PIL.Image.fromarray((image[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
    tiled_pil = make_tileable(pil)
    assert isinstance(tiled_pil, PIL.Image.Image) and tiled_pil.size == pil.size and tiled_pil.mode == "RGB"
    assert tileability(tiled_pil) < 1.5
    single = make_tileable(image[0].double())
    assert single.shape == image.shape[1:] and single.dtype == torch.float64
    batch = make_tileable(torch.cat([image, photos["fabric"]]))
    assert torch.allclose(batch[:1], make_tileable(image), atol=1e-6)
    # Any channel count (a height map, say) and a rectangular image.
    height = make_tileable(image[:, :1, :64, :])
    assert height.shape == (1, 1, 64, SIZE) and tileability(height) < 1.5


def test_make_tileable_rejects_bad_arguments() -> None:
    image = torch.rand(1, 3, 64, 64)
    with pytest.raises(ValueError, match="at least 32x32"):
        make_tileable(torch.rand(1, 3, 64, 20))
    with pytest.raises(ValueError, match="`image`"):
        make_tileable(np.zeros((64, 64, 3)))
    with pytest.raises(ValueError, match="`image`"):
        make_tileable(image * 2)
    with pytest.raises(ValueError, match="`band`"):
        make_tileable(image, band=0.5)
    with pytest.raises(ValueError, match="`detail_scale`"):
        make_tileable(image, detail_scale=0)
    with pytest.raises(ValueError, match="`feather`"):
        make_tileable(image, feather=-1)


# ------------------------------------------------------------------------------------------------ deciding


def test_decide_tiling(photos, textures) -> None:
    photo, texture = photos["stone"], textures[f"stone_{SIZE}"]
    measured = decide_tiling(texture)
    assert measured.tiles and measured.image is texture and measured.judged == "measured"
    assert measured.record()["input_tileable"] and not measured.record()["made_tileable"]
    left = decide_tiling(photo)
    assert not left.tiles and left.image is photo and left.seam_score > 3
    made = decide_tiling(photo, make_tileable=True)
    assert made.tiles and made.made_tileable and not made.input_tileable and tileability(made.image) < 1.5
    assert made.record()["input_seam_score"] == pytest.approx(left.seam_score, abs=1e-4)
    given = decide_tiling(photo, tileable=True)
    assert given.tiles and given.judged == "given" and given.seam_score > 3
    assert not decide_tiling(texture, tileable=False, make_tileable=False).tiles
    with pytest.raises(ValueError, match="`tileable`"):
        decide_tiling(texture, tileable="yes")
    with pytest.raises(ValueError, match="`tileable`"):
        decide_tiling(texture, tileable=1)
    with pytest.raises(ValueError, match="`make_tileable`"):
        decide_tiling(texture, make_tileable="yes")
    assert TILEABLE_THRESHOLD == measured.record()["threshold"]


def test_loaded_estimator_records_the_truth(photos, textures) -> None:
    estimator = classic_estimator("test", processing_resolution=64, ambient_occlusion_strength=0.5)
    assert estimator.options == {"tileable": "auto", "make_tileable": False, "ambient_occlusion_strength": 0.5}
    assert estimator.call_kwargs["ambient_occlusion_strength"] == 0.5
    tileable = estimator.estimate(textures[f"stone_{SIZE}"], {"name": "texture"})
    assert tileable.tileable and tileable.metadata["tiling"]["periodic_estimate"]
    assert tileable.ambient_occlusion is not None
    photo = estimator.estimate(photos["stone"], {"name": "photo"})
    assert not photo.tileable and photo.metadata["name"] == "photo"
    record = photo.metadata["tiling"]
    assert not record["input_tileable"] and not record["made_tileable"] and not record["periodic_estimate"]
    assert record["input_seam_score"] > 3
    made = estimator.estimate(photos["stone"], {}, make_tileable=True)
    assert made.tileable and made.metadata["tiling"]["made_tileable"] and made.metadata["options"]["make_tileable"]
    assert seam_score(made.basecolor[None]).item() < 1.5
    # The estimator's own padding decides too: a mirrored classic estimator never gives a tileable material.
    mirrored = classic_estimator("test", padding="zeros", processing_resolution=64, ambient_occlusion_strength=0)
    material = mirrored.estimate(textures[f"stone_{SIZE}"], {})
    assert not material.tileable and material.ambient_occlusion is None
    with pytest.raises(ValueError, match="`tileable`"):
        classic_estimator("test", tileable="maybe")
    with pytest.raises(ValueError, match="`ambient_occlusion_strength`"):
        classic_estimator("test", ambient_occlusion_strength=-1)


def test_chord_switches_to_a_non_periodic_padding_for_one_input_and_back(golden_dir: Path, photos, textures) -> None:
    from chord_pipeline.loading import load_estimator

    estimator = load_estimator(
        "chord",
        checkpoint=golden_dir / "official_tiny_weights.safetensors",
        base_config=golden_dir / "official_tiny",
        device="cpu",
        dtype="float32",
        processing_resolution=32,
    )
    pipe = estimator.pipe
    assert estimator.call_kwargs["grid_search_view"] == "perspective"
    seen = []

    class Stop(Exception):
        pass

    def record_padding(self, *args, **kwargs):  # instead of running the network
        seen.append(self._call_padding(kwargs.get("padding"), kwargs.get("tileable")))
        raise Stop

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(type(pipe), "__call__", record_padding)
        for image in (photos["stone"], textures[f"stone_{SIZE}"]):
            with pytest.raises(Stop):
                estimator.estimate(resize_periodic(image, (32, 32)).clamp(0, 1), {})
            assert pipe.config.padding == "seamless"  # restored, after an error too
    # The photo that does not tile ran with the non-periodic padding, the texture that tiles with its own.
    assert seen == [NON_PERIODIC_PADDING, "seamless"]
