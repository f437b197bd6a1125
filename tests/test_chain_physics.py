"""The physics between the chain's steps: approximate irradiance, light direction and the roughness/metal search."""

from __future__ import annotations

import math

import pytest
import torch

from chord_pipeline.physics.color import linear_to_srgb, srgb_to_linear
from chord_pipeline.physics.grid_search import (
    METALNESS_CANDIDATES,
    ROUGHNESS_CANDIDATES,
    search_roughness_metalness,
)
from chord_pipeline.physics.height import height_to_normal
from chord_pipeline.physics.irradiance import approximate_irradiance
from chord_pipeline.physics.lighting import estimate_light_direction
from chord_pipeline.physics.render import Lights, render

CASES = [0, 1, 2]


def _angle_degrees(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a.double(), b.double()
    return math.degrees(math.acos((a @ b / (a.norm() * b.norm())).clamp(-1.0, 1.0).item()))


def _screen_azimuth(direction: torch.Tensor) -> torch.Tensor:
    """Azimuth in degrees as `Lights.from_angles` reads it (0 = from the right, 90 = from the top) of (row, col, z)."""
    return torch.rad2deg(torch.atan2(-direction[..., 0], direction[..., 1]))


def _random_inputs(batch: int = 1, size: int = 12, seed: int = 0) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    normal = torch.rand(batch, 3, size, size, generator=gen)
    normal[:, 2] = 0.55 + 0.45 * normal[:, 2]
    return {
        "image": torch.rand(batch, 3, size, size, generator=gen),
        "basecolor": torch.rand(batch, 3, size, size, generator=gen),
        "normal": normal,
    }


LIGHT = torch.tensor([math.cos(2.2), math.sin(2.2), math.sqrt(0.5)])


# ------------------------------------------------------------------------------------------ approximate irradiance


@pytest.mark.parametrize("case", CASES)
def test_golden_approximate_irradiance(golden_cases, case):
    prefix = f"case{case}."
    irradiance = approximate_irradiance(golden_cases[prefix + "input"], golden_cases[prefix + "raw.basecolor"])
    assert (irradiance - golden_cases[prefix + "raw.approxIrr"]).abs().max() < 1e-5


# ------------------------------------------------------------------------------------------------ light direction


@pytest.mark.parametrize("case", CASES)
def test_golden_light_direction(golden_cases, case):
    prefix = f"case{case}."
    direction = estimate_light_direction(golden_cases[prefix + "raw.approxIrr"])
    assert direction.shape == (1, 3)
    assert _angle_degrees(direction[0], golden_cases[prefix + "light_direction"]) < 2.0
    # Not normalised, as the reference: (cos a, sin a, sqrt(0.5)).
    assert direction[0].norm().item() == pytest.approx(math.sqrt(1.5), abs=1e-5)
    assert direction[0, 2].item() == pytest.approx(math.sqrt(0.5), abs=1e-6)


def test_golden_light_direction_per_image(golden_cases):
    irradiance = torch.cat([golden_cases["case0.raw.approxIrr"], golden_cases["case2.raw.approxIrr"]])
    directions = estimate_light_direction(irradiance)
    assert directions.shape == (2, 3)
    for row, case in enumerate((0, 2)):
        assert _angle_degrees(directions[row], golden_cases[f"case{case}.light_direction"]) < 2.0
    # The two cases' lights differ a lot, so one shared direction could not pass the loop above.
    assert _angle_degrees(golden_cases["case0.light_direction"], golden_cases["case2.light_direction"]) > 30.0


SYNTHETIC_AZIMUTHS = [0.0, 30.0, 90.0, 135.0, 180.0, 250.0, 300.0]


def test_light_direction_of_a_synthetic_render():
    """A rough dielectric with small random bumps under a directional light at known azimuths.

    The heuristic needs the brightness to vary across the image: here that is the broad specular lobe seen by the
    perspective camera (brighter on the light's side). Measured errors with this seed: within 6 degrees.
    """
    size = 64
    gen = torch.Generator().manual_seed(0)
    height = torch.nn.functional.avg_pool2d(
        torch.rand(1, 1, size, size, generator=gen), 5, stride=1, padding=2, count_include_pad=False
    )
    normal = height_to_normal(height, strength=1.0)
    basecolor = 0.4 + 0.2 * torch.rand(1, 3, size, size, generator=gen)
    azimuths = torch.tensor(SYNTHETIC_AZIMUTHS)
    radiance = render(
        basecolor,
        normal,
        torch.full((1, 1, size, size), 0.5),
        torch.zeros(1, 1, size, size),
        Lights.from_angles(azimuths, 45.0),
        mode="physical",
    )[0]  # [L,3,H,W]
    image = linear_to_srgb(radiance)
    irradiance = approximate_irradiance(image, basecolor.expand_as(image))
    estimated = _screen_azimuth(estimate_light_direction(irradiance))  # one image per light, batched
    error = (estimated - azimuths + 180.0) % 360.0 - 180.0
    assert error.abs().max() < 10.0, f"azimuth errors (degrees): {error.tolist()}"


def test_light_direction_rejects_tiny_irradiance():
    with pytest.raises(ValueError, match="`irradiance`"):
        estimate_light_direction(torch.rand(1, 3, 1, 1))
    with pytest.raises(ValueError, match="`irradiance`"):
        estimate_light_direction(torch.rand(1, 1, 8, 8))


# ---------------------------------------------------------------------------------------------------- grid search


@pytest.mark.parametrize("case", CASES)
def test_golden_grid_search(golden_cases, case):
    prefix = f"case{case}."
    result = search_roughness_metalness(
        golden_cases[prefix + "input"],
        golden_cases[prefix + "raw.basecolor"],
        golden_cases[prefix + "raw.normal"],
        golden_cases[prefix + "light_direction"],
    )
    expected = golden_cases[prefix + "raw.approxRM"][:, :2]
    assert result.shape == expected.shape
    match = (result == expected).all(dim=1).float().mean().item()
    assert match >= 0.99, f"only {100 * match:.2f}% of the pixels pick the reference's candidate"


def _candidates() -> list[tuple[float, float]]:
    return [(r, m) for r in ROUGHNESS_CANDIDATES for m in METALNESS_CANDIDATES]


def _brute_force_errors(image, basecolor, normal, light, view="perspective") -> torch.Tensor:
    """`[82, H, W]` L1 error of every candidate, rendered by `render` in reference mode (one image per candidate)."""
    candidates = _candidates()
    count, (_, _, height, width) = len(candidates), image.shape
    roughness = torch.tensor([r for r, _ in candidates]).view(-1, 1, 1, 1).expand(count, 1, height, width)
    metalness = torch.tensor([m for _, m in candidates]).view(-1, 1, 1, 1).expand(count, 1, height, width)
    rendered = render(
        basecolor.expand(count, -1, -1, -1),
        normal.expand(count, -1, -1, -1),
        roughness,
        metalness,
        Lights.directional(light, normalize=False),
        mode="reference",
        view=view,
    )[:, 0]  # [82,3,H,W]
    return (srgb_to_linear(image) - rendered).abs().sum(dim=1)


def _candidate_index(result: torch.Tensor) -> torch.Tensor:
    """`[B, 2, H, W]` search output -> `[B, H, W]` index in r-major candidate order."""
    r_index = torch.round((result[:, 0] * 255.0 - 25.0) / 5.0).long()
    return r_index * len(METALNESS_CANDIDATES) + result[:, 1].long()


def _clear_margin(errors: torch.Tensor, relative: float = 1e-4) -> torch.Tensor:
    """`[82, H, W]` errors -> `[H, W]`: the pixels whose best candidate beats the second by more than `relative`, so
    that no float rounding can swap them. On these random inputs half or more of the pixels are ties (exact, where
    the light or the view grazes the surface) or near-ties (down to 2e-7 relative)."""
    ordered = errors.double().sort(dim=0).values
    return ordered[1] - ordered[0] > relative * ordered[0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grid_search_is_exact_against_brute_force(seed):
    inputs = _random_inputs(seed=seed)
    light = LIGHT if seed != 2 else torch.tensor([0.3, -0.9, 0.5])
    result = search_roughness_metalness(**inputs, light_direction=light)
    errors = _brute_force_errors(inputs["image"], inputs["basecolor"], inputs["normal"], light)  # [82,H,W]
    chosen = errors.gather(0, _candidate_index(result))[0]
    best = errors.min(dim=0).values
    assert (chosen <= best * (1 + 1e-5) + 1e-7).all()
    # Wherever the best candidate is clearly best, the very same candidate is found (the search and the renderer
    # round differently, so near-ties may go either way: the bound above covers them).
    clear = _clear_margin(errors)
    assert clear.float().mean() > 0.25, "degenerate test: hardly any pixel has a clear best candidate"
    assert torch.equal(_candidate_index(result)[0][clear], errors.argmin(dim=0)[clear])


def test_grid_search_ties_go_to_the_first_candidate():
    inputs = _random_inputs(seed=4)
    # Normals pointing into the surface: cos(N, L) = 0, so every candidate renders the same (ambient only).
    facing_away = torch.tensor([0.5, 0.5, 0.0]).view(3, 1)
    inputs["normal"][0, :, 3, 2:9] = facing_away
    result = search_roughness_metalness(**inputs, light_direction=LIGHT)
    errors = _brute_force_errors(inputs["image"], inputs["basecolor"], inputs["normal"], LIGHT)
    assert (errors[:, 3, 2:9] == errors[:1, 3, 2:9]).all()  # a true tie
    assert (result[0, 0, 3, 2:9] == 25 / 255).all()
    assert (result[0, 1, 3, 2:9] == 0.0).all()


def test_grid_search_chunking_invariance():
    """In float64: chunks change which elements PyTorch computes with its vectorised kernels and which with the
    scalar ones, whose `pow` rounds differently in float32, and these inputs hold near-ties down to 1e-6 relative."""
    inputs = {name: value.double() for name, value in _random_inputs(batch=2, size=13, seed=5).items()}
    light = torch.stack([LIGHT, torch.tensor([0.5, 0.5, 0.7])])
    default = search_roughness_metalness(**inputs, light_direction=light)
    assert torch.equal(search_roughness_metalness(**inputs, light_direction=light, chunk_pixels=7), default)
    assert torch.equal(search_roughness_metalness(**inputs, light_direction=light, chunk_pixels=1), default)


def test_grid_search_orthographic_is_shift_equivariant():
    inputs = _random_inputs(size=16, seed=6)
    shifted = {name: torch.roll(value, shifts=(5, -3), dims=(2, 3)) for name, value in inputs.items()}
    ortho = search_roughness_metalness(**inputs, light_direction=LIGHT, view="orthographic")
    # Exact in float64 (as `test_grid_search_chunking_invariance`): near-ties here go down to 3e-7 relative.
    wide, wide_shifted = ({name: value.double() for name, value in maps.items()} for maps in (inputs, shifted))
    ortho_wide = search_roughness_metalness(**wide, light_direction=LIGHT, view="orthographic")
    ortho_shifted = search_roughness_metalness(**wide_shifted, light_direction=LIGHT, view="orthographic")
    assert torch.equal(ortho_shifted, torch.roll(ortho_wide, shifts=(5, -3), dims=(2, 3)))
    # The orthographic search is the brute force with an orthographic camera, too.
    errors = _brute_force_errors(inputs["image"], inputs["basecolor"], inputs["normal"], LIGHT, view="orthographic")
    chosen = errors.gather(0, _candidate_index(ortho))[0]
    assert (chosen <= errors.min(dim=0).values * (1 + 1e-5) + 1e-7).all()

    perspective = search_roughness_metalness(**inputs, light_direction=LIGHT)
    perspective_shifted = search_roughness_metalness(**shifted, light_direction=LIGHT)
    assert (perspective_shifted != torch.roll(perspective, shifts=(5, -3), dims=(2, 3))).any()


def test_grid_search_output_and_batching():
    inputs = _random_inputs(batch=2, size=10, seed=7)
    light = torch.stack([LIGHT, torch.tensor([-0.7, 0.4, 0.6])])
    result = search_roughness_metalness(**inputs, light_direction=light)
    assert result.shape == (2, 2, 10, 10)
    assert torch.isin(result[:, 0], torch.tensor(ROUGHNESS_CANDIDATES)).all()
    assert torch.isin(result[:, 1], torch.tensor(METALNESS_CANDIDATES)).all()
    # Batch and single calls in float64 (as `test_grid_search_chunking_invariance`: a batch moves the elements that
    # the scalar kernels compute, and these inputs hold near-ties down to 1e-6 relative).
    inputs = {name: value.double() for name, value in inputs.items()}
    result = search_roughness_metalness(**inputs, light_direction=light)
    for b in range(2):
        single = search_roughness_metalness(**{k: v[b : b + 1] for k, v in inputs.items()}, light_direction=light[b])
        assert torch.equal(result[b : b + 1], single)
    # A `[3]` light is shared by the batch.
    shared = search_roughness_metalness(**inputs, light_direction=LIGHT)
    assert torch.equal(shared, search_roughness_metalness(**inputs, light_direction=LIGHT.expand(2, 3)))


def _nan_light() -> torch.Tensor:
    light = LIGHT.clone()
    light[1] = float("nan")
    return light


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"image": torch.rand(1, 4, 12, 12)}, "image"),
        ({"basecolor": torch.rand(1, 1, 12, 12)}, "basecolor"),
        ({"normal": torch.rand(1, 3, 12, 11)}, "normal"),
        ({"basecolor": torch.rand(2, 3, 12, 12)}, "basecolor"),
        ({"light_direction": torch.rand(2, 3)}, "light_direction"),
        ({"light_direction": torch.rand(4)}, "light_direction"),
        ({"light_direction": (0.0, 0.0, 1.0)}, "light_direction"),
        ({"light_direction": _nan_light()}, "light_direction"),
        ({"chunk_pixels": 0}, "chunk_pixels"),
        ({"chunk_pixels": 2.5}, "chunk_pixels"),
    ],
    ids=[
        "channels-image",
        "channels-basecolor",
        "size",
        "batch",
        "light-batch",
        "light-shape",
        "light-type",
        "light-nan",
        "chunk-zero",
        "chunk-float",
    ],
)
def test_grid_search_errors_name_the_argument(changes, name):
    arguments = {**_random_inputs(), "light_direction": LIGHT, **changes}
    with pytest.raises(ValueError, match=f"`{name}`"):
        search_roughness_metalness(**arguments)
