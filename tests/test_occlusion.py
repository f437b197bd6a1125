"""Tests of the ambient occlusion computed from height (`chord_pipeline.physics.occlusion`) and of its place in the
estimators' output: periodic, dark in cavities and white on peaks and planes, monotone in its strength, absent at
strength 0, and carried into the material, its ORM texture and the `.glb`'s occlusion texture."""

from __future__ import annotations

import math

import pygltflib
import pytest
import torch

from chord_pipeline import seam_score
from chord_pipeline.io.images import load_image
from chord_pipeline.materials.gltf import export_glb, load_glb
from chord_pipeline.physics import occlusion as occlusion_module
from chord_pipeline.physics.height import height_to_normal, normal_to_height
from chord_pipeline.physics.occlusion import (
    DEFAULT_AMBIENT_OCCLUSION_STRENGTH,
    ambient_occlusion,
    default_radius,
    horizon_occlusion,
    horizon_offsets,
)
from chord_pipeline.pipelines.chord.estimation import finalize_chain_output
from chord_pipeline.pipelines.classic import ClassicChordEstimator

SIZE = 64
TOLERANCE_8BIT = 0.5 / 255 + 1e-6


def _grid(size: int = SIZE) -> tuple[torch.Tensor, torch.Tensor]:
    """Angles `2 pi * index / size` along the rows and the columns, `[size, size]` each."""
    angles = torch.arange(size, dtype=torch.float32) * (2.0 * math.pi / size)
    return torch.meshgrid(angles, angles, indexing="ij")


def egg_crate(amplitude: float = 6.0, periods: int = 2) -> torch.Tensor:
    """`amplitude * sin(k x) * sin(k y)`, `[1, 1, SIZE, SIZE]` in pixels: peaks where both sines are +1 or -1,
    pits where they have opposite signs; periodic."""
    rows, cols = _grid()
    return (amplitude * torch.sin(periods * cols) * torch.sin(periods * rows))[None, None]


def periodic_relief(seed: int = 0) -> torch.Tensor:
    """A periodic height (random integer-frequency sinusoids, random phases) in pixels, `[1, 1, SIZE, SIZE]`."""
    generator = torch.Generator().manual_seed(seed)
    rows, cols = _grid()
    height = torch.zeros(SIZE, SIZE)
    for _ in range(6):
        fr, fc = torch.randint(1, 6, (2,), generator=generator).tolist()
        phase = float(torch.rand((), generator=generator)) * 2.0 * math.pi
        height += 4.0 / math.hypot(fr, fc) * torch.cos(fr * rows + fc * cols + phase)
    return height[None, None]


def chain_maps(height: torch.Tensor) -> dict[str, torch.Tensor]:
    """Raw chain maps whose normal is that of `height` (pixel units), as `finalize_chain_output` takes them."""
    batch, _, rows, cols = height.shape
    return {
        "basecolor": torch.full((batch, 3, rows, cols), 0.5),
        "normal": height_to_normal(height),
        "rou_met": torch.full((batch, 3, rows, cols), 0.5),
        "light_direction": torch.tensor([[0.0, 0.0, 1.0]] * batch),
    }


# ---------------------------------------------------------------------------------------------------------------------
# The occlusion of a height field


def test_cavities_are_darker_than_peaks():
    """On the egg crate the pits are occluded and the peaks are not (a peak's every sample lies below its horizontal
    tangent plane); a lone bump is white on top, a lone pit dark at its bottom."""
    occlusion = ambient_occlusion(egg_crate())[0, 0]
    quarter = SIZE // (4 * 2)  # a quarter period of the two-period crate
    peaks = occlusion[quarter, quarter], occlusion[3 * quarter, 3 * quarter]
    pits = occlusion[quarter, 3 * quarter], occlusion[3 * quarter, quarter]
    figures = f"egg crate: peaks {[round(float(v), 4) for v in peaks]}, pits {[round(float(v), 4) for v in pits]}"
    assert all(float(value) >= 1.0 - 1e-6 for value in peaks), figures
    assert all(float(value) < 0.9 for value in pits), figures
    assert float(occlusion.min()) >= 0.0 and float(occlusion.max()) <= 1.0

    rows, cols = torch.meshgrid(torch.arange(SIZE), torch.arange(SIZE), indexing="ij")
    bump = 8.0 * torch.exp(-((rows - SIZE / 2) ** 2 + (cols - SIZE / 2) ** 2) / (2 * 6.0**2))[None, None]
    centre = SIZE // 2
    assert float(ambient_occlusion(bump)[0, 0, centre, centre]) >= 1.0 - 1e-6
    assert float(ambient_occlusion(-bump)[0, 0, centre, centre]) < 0.9


def test_a_tilted_plane_is_not_occluded():
    """Samples on a plane lie on its tangent plane, so no slope darkens it (away from the mirrored borders, where the
    plane folds into a ridge or a valley)."""
    rows, cols = torch.meshgrid(torch.arange(SIZE), torch.arange(SIZE), indexing="ij")
    plane = (0.8 * cols - 0.5 * rows).float()[None, None]
    radius = 8.0
    occlusion = ambient_occlusion(plane, radius=radius, periodic=False)[0, 0]
    interior = occlusion[int(radius) : -int(radius), int(radius) : -int(radius)]
    assert (interior - 1.0).abs().max().item() <= 1e-5


def test_periodic_occlusion_tiles_and_follows_a_circular_shift():
    height = periodic_relief()
    occlusion = ambient_occlusion(height)
    score = seam_score(occlusion).item()
    assert score <= 1.5, f"occlusion seam score on a periodic height: {score:.3f}"
    assert occlusion.std().item() > 1e-3  # not trivially flat
    shifted = ambient_occlusion(torch.roll(height, shifts=(11, 23), dims=(-2, -1)))
    assert (shifted - torch.roll(occlusion, shifts=(11, 23), dims=(-2, -1))).abs().max().item() <= 1e-6


def test_mirrored_borders_differ_from_wrapped_ones():
    """A height that does not tile (a ramp) wraps into a cliff, which occludes its low side; mirrored borders do
    not see that cliff."""
    rows, cols = torch.meshgrid(torch.arange(SIZE), torch.arange(SIZE), indexing="ij")
    ramp = (0.3 * cols).float()[None, None]
    wrapped = ambient_occlusion(ramp, periodic=True)
    mirrored = ambient_occlusion(ramp, periodic=False)
    assert wrapped[..., :, 0].mean().item() < 0.95
    assert mirrored[..., :, 0].mean().item() > wrapped[..., :, 0].mean().item()


def test_strength_is_monotone_and_zero_is_white():
    height = egg_crate()
    assert torch.equal(ambient_occlusion(height, strength=0.0), torch.ones_like(height))
    maps = [ambient_occlusion(height, strength=s) for s in (0.5, 1.0, 2.0, 4.0)]
    for lighter, darker in zip(maps, maps[1:], strict=False):
        assert (darker <= lighter).all()
        assert (darker < lighter).any()
    assert torch.allclose(maps[1], 1.0 - horizon_occlusion(height))
    assert DEFAULT_AMBIENT_OCCLUSION_STRENGTH == 1.0


def test_batch_items_are_independent_and_dtype_is_kept():
    heights = torch.cat([egg_crate(), periodic_relief(seed=3)])
    together = ambient_occlusion(heights)
    assert together.shape == (2, 1, SIZE, SIZE)
    for index in range(2):
        assert torch.equal(together[index : index + 1], ambient_occlusion(heights[index : index + 1]))
    assert ambient_occlusion(heights.double()).dtype == torch.float64


def test_strips_of_rows_do_not_change_the_result(monkeypatch):
    """The march runs a strip of rows at a time (for the cache); any strip size gives the same map, on a
    non-square map as well."""
    height = periodic_relief(seed=1)[..., :, :40]
    whole = ambient_occlusion(height, periodic=False)
    monkeypatch.setattr(occlusion_module, "STRIP_PIXELS", 3 * 40)  # strips of 3 rows, the last one shorter
    assert torch.equal(ambient_occlusion(height, periodic=False), whole)


def test_horizon_offsets():
    plan = horizon_offsets(radius=20.0, directions=8, max_offset=100)
    assert len(plan) == 8
    for (d_row, d_col, offsets), (o_row, o_col, opposite) in zip(plan[:4], plan[4:], strict=True):
        assert math.isclose(d_row, -o_row, abs_tol=1e-12) and math.isclose(d_col, -o_col, abs_tol=1e-12)
        assert opposite == [(-r, -c) for r, c in offsets]  # opposite directions sample mirrored offsets
    axis = plan[0][2]
    assert axis == [(0, 1), (0, 2), (0, 4), (0, 8), (0, 16)]  # distances 1, 2, 4, ... below the radius
    assert all(max(abs(r), abs(c)) <= 3 for _, _, offsets in horizon_offsets(20.0, 8, 3) for r, c in offsets)
    assert default_radius(1024, 2048) == 64.0 and default_radius(16, 16) == 2.0
    # A map smaller than the radius still works: offsets stop at its size.
    assert ambient_occlusion(egg_crate()[..., :4, :4], radius=50.0).shape == (1, 1, 4, 4)


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"strength": -0.5}, "strength"),
        ({"strength": float("nan")}, "strength"),
        ({"radius": 1.0}, "radius"),
        ({"radius": float("inf")}, "radius"),
        ({"directions": 7}, "directions"),
        ({"directions": 0}, "directions"),
        ({"periodic": 1}, "periodic"),
        ({"height": torch.zeros(1, 3, 8, 8)}, "height"),
        ({"height": torch.zeros(8, 8)}, "height"),
    ],
)
def test_bad_arguments_name_themselves(kwargs, argument):
    kwargs = {"height": egg_crate(), **kwargs}
    with pytest.raises(ValueError, match=f"`{argument}`"):
        ambient_occlusion(**kwargs)


# ---------------------------------------------------------------------------------------------------------------------
# In the estimators' output


def test_finalize_computes_the_occlusion_from_the_height_in_pixels():
    """The output's occlusion is that of the height integrated in pixel units (not of the [0, 1] height), the
    [0, 1] height is what it always was, and strength 0 gives no map."""
    height = egg_crate()
    for periodic in (True, False):
        output = finalize_chain_output(chain_maps(height), periodic, "pt")
        mode = "periodic" if periodic else "mirror"
        normal = output.normal
        relief = normal_to_height(normal, mode=mode, normalize=False, sampling="centered")
        assert torch.equal(output.height, normal_to_height(normal, mode=mode, sampling="centered"))
        assert torch.equal(output.ambient_occlusion, ambient_occlusion(relief, periodic=periodic))
    none = finalize_chain_output(chain_maps(height), True, "pt", ambient_occlusion_strength=0)
    assert none.ambient_occlusion is None and "ambient_occlusion" not in none
    default = finalize_chain_output(chain_maps(height), True, "pt").ambient_occlusion
    stronger = finalize_chain_output(chain_maps(height), True, "pt", ambient_occlusion_strength=3.0).ambient_occlusion
    assert (stronger <= default).all() and (stronger < default).any()
    as_numpy = finalize_chain_output(chain_maps(height), True, "np")
    assert as_numpy.ambient_occlusion.shape == (1, SIZE, SIZE, 1)
    assert finalize_chain_output(chain_maps(height), True, "pil").ambient_occlusion[0].mode == "L"


@pytest.mark.parametrize("strength", [-1.0, float("nan"), float("inf"), True, "1"])
def test_finalize_rejects_a_bad_strength(strength):
    with pytest.raises(ValueError, match="`ambient_occlusion_strength`"):
        finalize_chain_output(chain_maps(egg_crate()), True, "pt", ambient_occlusion_strength=strength)


def test_classic_estimator_material_orm_and_glb_carry_the_occlusion(tmp_path):
    """The classic estimator's output has the occlusion, and its material writes it into the ORM texture's R channel
    and the `.glb`'s occlusion texture (read back within 8 bits)."""
    image = torch.sigmoid(egg_crate(amplitude=3.0, periods=3)).expand(1, 3, SIZE, SIZE).clone()
    output = ClassicChordEstimator()(image, output_type="pt")
    occlusion = output.ambient_occlusion
    assert occlusion.shape == (1, 1, SIZE, SIZE) and occlusion.min() >= 0 and occlusion.max() <= 1
    assert occlusion.min() < 1.0  # the relief the estimator found occludes somewhere
    material = output.to_materials()[0]
    assert torch.equal(material.ambient_occlusion, occlusion[0])
    assert torch.equal(material.orm()[0], occlusion[0, 0])

    path = export_glb(material, tmp_path / "classic.glb")
    gltf = pygltflib.GLTF2().load(str(path))
    gltf_material = gltf.materials[0]
    assert gltf_material.occlusionTexture is not None
    texture = gltf.textures[gltf_material.occlusionTexture.index]
    view = gltf.bufferViews[gltf.images[texture.source].bufferView]
    png = gltf.binary_blob()[view.byteOffset : view.byteOffset + view.byteLength]
    assert (load_image(bytes(png), channels=3)[0, 0] - occlusion[0, 0]).abs().max().item() <= TOLERANCE_8BIT
    assert (load_glb(path).ambient_occlusion - occlusion[0]).abs().max().item() <= TOLERANCE_8BIT

    assert ClassicChordEstimator()(image, output_type="pt").to_materials()[0].ambient_occlusion is not None
    saved = material.save(tmp_path / "classic_material")
    assert (saved / "ambient_occlusion.png").is_file()
