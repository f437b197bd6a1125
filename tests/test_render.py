"""The Cook-Torrance renderer: golden vectors of the reference, modes, batching, conventions, sRGB and errors."""

from __future__ import annotations

import math
import types

import pytest
import torch

from chord_pipeline.physics.color import linear_to_srgb, srgb_to_linear
from chord_pipeline.physics.height import height_to_normal
from chord_pipeline.physics.normals import convert_normal_convention
from chord_pipeline.physics.render import Lights, relight, render

SIZE = 16


def _maps(batch: int = 1, size: int = SIZE, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random maps in the interior of their ranges, normals facing the viewer."""
    gen = torch.Generator().manual_seed(seed)
    normal = torch.rand(batch, 3, size, size, generator=gen)
    normal[:, :2] = 0.25 + 0.5 * normal[:, :2]
    normal[:, 2:] = 0.75 + 0.25 * normal[:, 2:]
    return {
        "basecolor": 0.05 + 0.9 * torch.rand(batch, 3, size, size, generator=gen),
        "normal": normal,
        "roughness": 0.1 + 0.8 * torch.rand(batch, 1, size, size, generator=gen),
        "metalness": torch.rand(batch, 1, size, size, generator=gen),
    }


# --------------------------------------------------------------------------------------------------------- golden


def test_golden_render(golden_cases):
    maps = [golden_cases[f"render.{name}"] for name in ("basecolor", "normal", "roughness", "metallic")]
    prior = render(*maps, Lights.directional((-1.0, -1.0, 1.0)), mode="reference")
    point = render(*maps, Lights.point(), mode="reference")
    assert prior.shape == point.shape == (1, 1, 3, 24, 24)
    assert (prior[:, 0] - golden_cases["render.out_prior_light"]).abs().max() < 1e-4
    assert (point[:, 0] - golden_cases["render.out_point_light"]).abs().max() < 1e-4


# --------------------------------------------------------------------------------------------------------- modes


def test_physical_mode_has_no_ambient():
    maps = _maps()
    below = Lights.directional((0.3, -0.2, -1.0))
    physical = render(**maps, lights=below, mode="physical")
    assert torch.equal(physical, torch.zeros_like(physical))
    # The reference mode adds its constant ambient term 0.3 * albedo.
    reference = render(**maps, lights=below, mode="reference")
    torch.testing.assert_close(reference[:, 0], 0.3 * srgb_to_linear(maps["basecolor"]))


def test_directional_vectors_normalised_in_physical_mode_only():
    maps = _maps()
    direction = torch.tensor([-0.4, 0.7, 0.8])
    unit, scaled = (Lights.directional(direction * s, normalize=False) for s in (1.0, 2.5))
    torch.testing.assert_close(
        render(**maps, lights=unit, mode="physical"), render(**maps, lights=scaled, mode="physical")
    )
    reference_unit = render(**maps, lights=unit, mode="reference")
    reference_scaled = render(**maps, lights=scaled, mode="reference")
    assert (reference_unit - reference_scaled).abs().max() > 1e-2


# ---------------------------------------------------------------------------------------------------- batching


@pytest.mark.parametrize("mode", ["reference", "physical"])
def test_batched_over_lights_and_images(mode):
    maps = _maps(batch=2)
    parts = [Lights.directional((-1.0, -1.0, 1.0)), Lights.point((2.0, -3.0, 6.0)), Lights.from_angles(200.0, 20.0)]
    out = render(**maps, lights=Lights.cat(parts), mode=mode)
    assert out.shape == (2, 3, 3, SIZE, SIZE)
    for b in range(2):
        single_maps = {name: value[b : b + 1] for name, value in maps.items()}
        for index, light in enumerate(parts):
            torch.testing.assert_close(out[b, index], render(**single_maps, lights=light, mode=mode)[0, 0])


def test_per_image_lights():
    maps = _maps(batch=2)
    gen = torch.Generator().manual_seed(1)
    vectors = torch.randn(2, 3, 3, generator=gen)
    vectors[..., 2] = vectors[..., 2].abs() + 0.5
    out = render(**maps, lights=Lights.directional(vectors))
    assert out.shape == (2, 3, 3, SIZE, SIZE)
    singles = [
        render(**{name: value[b : b + 1] for name, value in maps.items()}, lights=Lights.directional(vectors[b]))[0]
        for b in range(2)
    ]
    for b in range(2):
        torch.testing.assert_close(out[b], singles[b])
    # Different lights per image really do give different images.
    first_with_second_lights = render(**{k: v[:1] for k, v in maps.items()}, lights=Lights.directional(vectors[1]))
    assert (out[0] - first_with_second_lights[0]).abs().max() > 1e-3


@pytest.mark.parametrize("mode", ["reference", "physical"])
def test_differentiable(mode):
    maps = {name: value.clone().requires_grad_(True) for name, value in _maps().items()}
    lights = Lights.cat([Lights.directional((-1.0, -1.0, 1.0)), Lights.point()])
    out = render(**maps, lights=lights, mode=mode)
    grads = torch.autograd.grad(out.sum(), list(maps.values()))
    for name, grad in zip(maps, grads, strict=True):
        assert torch.isfinite(grad).all(), name
        assert grad.abs().sum() > 0, name


# ------------------------------------------------------------------------------------------------------ angles


def test_from_angles_screen_convention():
    top_left = Lights.from_angles(135.0, elevation=30.0).vectors[0]
    assert top_left[0] < 0 and top_left[1] < 0 and top_left[2] > 0
    torch.testing.assert_close(top_left[0], top_left[1])
    top = Lights.from_angles(90.0, elevation=30.0).vectors[0]
    assert top[0] < 0 and abs(top[1]) < 1e-6
    right = Lights.from_angles(0.0, elevation=30.0).vectors[0]
    assert right[1] > 0 and abs(right[0]) < 1e-6
    torch.testing.assert_close(top.norm(), torch.tensor(1.0))
    torch.testing.assert_close(top[2], torch.tensor(math.sin(math.radians(30.0))))


# ----------------------------------------------------------------------------------------------- conventions


def _diffuse_render(normal: torch.Tensor, lights: Lights) -> torch.Tensor:
    """Grey, metalness 0, roughness 1, physical mode, orthographic view: `[L, H, W]` mean over RGB."""
    batch, _, height, width = normal.shape
    out = render(
        torch.full((batch, 3, height, width), 0.5),
        normal,
        torch.ones(batch, 1, height, width),
        torch.zeros(batch, 1, height, width),
        lights,
        mode="physical",
        view="orthographic",
    )
    return out[0].mean(dim=1)


def test_directx_convention_on_a_bump():
    size, center, sigma = 48, 24, 5.0
    rows = torch.arange(size, dtype=torch.float32).view(-1, 1)
    cols = torch.arange(size, dtype=torch.float32).view(1, -1)
    bump = torch.exp(-((rows - center) ** 2 + (cols - center) ** 2) / (2 * sigma**2))[None, None] * 3.0
    normal = height_to_normal(bump, normal_convention="directx")
    from_top = Lights.from_angles(90.0, 30.0)
    upper = slice(center - 8, center - 2)
    lower = slice(center + 2, center + 8)
    band = slice(center - 3, center + 4)

    shade = _diffuse_render(normal, from_top)[0]
    assert shade[upper, band].mean() > 1.2 * shade[lower, band].mean()
    # An OpenGL map read as if it were DirectX: the bump looks lit from below (what a wrong convention does).
    wrong = _diffuse_render(convert_normal_convention(normal, "directx", "opengl"), from_top)[0]
    assert wrong[lower, band].mean() > 1.2 * wrong[upper, band].mean()


def test_green_above_half_faces_down_the_rows():
    normal = torch.tensor([0.5, 0.8, 0.9]).view(1, 3, 1, 1).expand(1, 3, 4, 4).clone()
    shade = _diffuse_render(normal, Lights.cat([Lights.from_angles(270.0, 30.0), Lights.from_angles(90.0, 30.0)]))
    from_bottom, from_top = shade[0], shade[1]
    assert (from_bottom > 1.5 * from_top).all()
    # And the red channel is the column axis: R > 0.5 faces the right of the image.
    normal = torch.tensor([0.8, 0.5, 0.9]).view(1, 3, 1, 1).expand(1, 3, 4, 4).clone()
    shade = _diffuse_render(normal, Lights.cat([Lights.from_angles(0.0, 30.0), Lights.from_angles(180.0, 30.0)]))
    assert (shade[0] > 1.5 * shade[1]).all()


# ------------------------------------------------------------------------------------------------------ relight


def _material(basecolor, normal, roughness, metalness, normal_convention="directx"):
    try:
        from chord_pipeline.materials import Material
    except ImportError:  # pragma: no cover - the container is built elsewhere
        return types.SimpleNamespace(
            basecolor=basecolor,
            normal=normal,
            roughness=roughness,
            metalness=metalness,
            normal_convention=normal_convention,
        )
    return Material(
        basecolor=basecolor,
        normal=normal,
        height=torch.full_like(roughness, 0.5),
        roughness=roughness,
        metalness=metalness,
        normal_convention=normal_convention,
    )


def test_relight():
    maps = {name: value[0] for name, value in _maps(size=12, seed=3).items()}
    directx = _material(**maps)
    lights = Lights.from_angles(torch.tensor([0.0, 135.0, 270.0]), 40.0)
    out = relight(directx, lights)
    assert out.shape == (3, 3, 12, 12)
    assert out.min() >= 0.0 and out.max() <= 1.0
    expected = linear_to_srgb(render(**{k: v[None] for k, v in maps.items()}, lights=lights, mode="physical")[0])
    torch.testing.assert_close(out, expected)
    assert relight(directx).shape == (1, 3, 12, 12)

    opengl_normal = convert_normal_convention(maps["normal"][None], "directx", "opengl")[0]
    opengl = _material(**{**maps, "normal": opengl_normal}, normal_convention="opengl")
    torch.testing.assert_close(relight(opengl, lights), out, atol=1e-6, rtol=1e-5)
    # The conversion matters: the same values read as DirectX give another image.
    assert (relight(_material(**{**maps, "normal": opengl_normal}), lights) - out).abs().max() > 1e-2


# --------------------------------------------------------------------------------------------------------- sRGB


def test_srgb_round_trip_and_known_values():
    x = torch.linspace(0.0, 1.0, 10001, dtype=torch.float64)
    assert (linear_to_srgb(srgb_to_linear(x)) - x).abs().max() < 1e-6
    assert (srgb_to_linear(linear_to_srgb(x)) - x).abs().max() < 1e-6
    assert abs(srgb_to_linear(torch.tensor(0.5, dtype=torch.float64)).item() - 0.21404) < 1e-5
    assert abs(linear_to_srgb(torch.tensor(0.21404, dtype=torch.float64)).item() - 0.5) < 1e-5
    assert srgb_to_linear(torch.tensor(1.0)).item() == pytest.approx(1.0, abs=1e-7)
    assert srgb_to_linear(torch.tensor(0.0)).item() == 0.0


def test_srgb_continuous_at_the_knee():
    eps = 1e-9
    knee = torch.tensor([0.04045 - eps, 0.04045 + eps], dtype=torch.float64)
    below, above = srgb_to_linear(knee)
    assert abs(above - below) < 1e-7
    knee = torch.tensor([0.0031308 - eps, 0.0031308 + eps], dtype=torch.float64)
    below, above = linear_to_srgb(knee)
    assert abs(above - below) < 1e-6


def test_srgb_gradient_finite_at_zero():
    for fn, slope in ((srgb_to_linear, 1 / 12.92), (linear_to_srgb, 12.92)):
        x = torch.zeros(3, requires_grad=True)
        (grad,) = torch.autograd.grad(fn(x).sum(), x)
        assert torch.isfinite(grad).all()
        torch.testing.assert_close(grad, torch.full_like(grad, slope))


# ------------------------------------------------------------------------------------------------------- errors


def _bad_nan() -> torch.Tensor:
    normal = _maps()["normal"].clone()
    normal[0, 1, 2, 3] = float("nan")
    return normal


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"basecolor": torch.rand(1, 4, SIZE, SIZE)}, "basecolor"),
        ({"roughness": torch.rand(1, 3, SIZE, SIZE)}, "roughness"),
        ({"normal": _bad_nan()}, "normal"),
        ({"metalness": torch.full((1, 1, SIZE, SIZE), 1.5)}, "metalness"),
        ({"basecolor": torch.full((1, 3, SIZE, SIZE), -0.1)}, "basecolor"),
        ({"roughness": torch.rand(1, 1, SIZE, SIZE + 1)}, "roughness"),
        ({"normal": torch.rand(2, 3, SIZE, SIZE)}, "normal"),
        ({"mode": "pbr"}, "mode"),
        ({"view": "fisheye"}, "view"),
        ({"lights": torch.tensor([[0.0, 0.0, 1.0]])}, "lights"),
        ({"lights": Lights.directional(torch.rand(3, 1, 3))}, "lights"),
    ],
    ids=[
        "channels",
        "channels-roughness",
        "nan",
        "range-high",
        "range-low",
        "size",
        "batch",
        "mode",
        "view",
        "not-lights",
        "per-image-batch",
    ],
)
def test_errors_name_the_argument(changes, name):
    arguments = {**_maps(), "lights": Lights.point(), **changes}
    with pytest.raises(ValueError, match=f"`{name}`"):
        render(**arguments)
