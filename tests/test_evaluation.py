"""The evaluation metrics against hand-computed values, and the procedural benchmark's plumbing."""

from __future__ import annotations

import math
import sys

import pytest
import torch

from chord_pipeline.evaluation.benchmark import (
    TEST_SEEDS,
    evaluation_lights,
    procedural_test_set,
    render_inputs,
    run_benchmark,
    trivial_estimate,
)
from chord_pipeline.evaluation.lights import chord_light, corner_lights
from chord_pipeline.evaluation.metrics import (
    EVALUATED_MAPS,
    LPIPS,
    PSNR_CAP_DB,
    aggregate,
    evaluate,
    format_table,
    normal_angular_error,
    psnr,
)
from chord_pipeline.procedural import generate_material

pytestmark = pytest.mark.usefixtures("one_thread")

SIZE = 32


@pytest.fixture(scope="module")
def bricks():
    return generate_material("bricks", SIZE, seed=1000)


@pytest.fixture
def no_lpips(monkeypatch) -> LPIPS:
    """An LPIPS whose package cannot be imported, whatever is installed."""
    monkeypatch.setitem(sys.modules, "lpips", None)
    return LPIPS()


def encoded(vector: tuple[float, float, float], size: int = 4) -> torch.Tensor:
    """A constant encoded normal map `[1, 3, size, size]` of a unit vector."""
    return (torch.tensor(vector).view(1, 3, 1, 1) * 0.5 + 0.5).expand(1, 3, size, size).clone()


def as_maps(material) -> dict[str, torch.Tensor]:
    return {name: getattr(material, name)[None].clone() for name in EVALUATED_MAPS}


# ---------------------------------------------------------------------------------------------------- PSNR


def test_psnr_of_a_constant_offset_of_0_1_is_20_db() -> None:
    target = torch.rand(2, 3, 8, 8, generator=torch.Generator().manual_seed(0)) * 0.9
    assert psnr(target + 0.1, target).tolist() == pytest.approx([20.0, 20.0], abs=1e-4)


def test_psnr_of_identical_maps_is_capped_at_100_db() -> None:
    image = torch.rand(1, 1, 8, 8)
    assert PSNR_CAP_DB == 100.0
    assert psnr(image, image).item() == 100.0


def test_psnr_is_10_log10_of_one_over_the_mse_per_image() -> None:
    target = torch.zeros(2, 1, 4, 4)
    prediction = target.clone()
    prediction[0, :, :2] = 0.2  # half the pixels off by 0.2: MSE 0.02
    prediction[1] = 0.5  # MSE 0.25
    expected = [10 * math.log10(1 / 0.02), 10 * math.log10(1 / 0.25)]
    assert psnr(prediction, target).tolist() == pytest.approx(expected, abs=1e-4)


def test_psnr_rejects_mismatched_or_out_of_range_inputs() -> None:
    with pytest.raises(ValueError, match="`prediction`"):
        psnr(torch.zeros(1, 3, 4, 4), torch.zeros(1, 3, 4, 5))
    with pytest.raises(ValueError, match="`target`"):
        psnr(torch.zeros(1, 3, 4, 4), torch.full((1, 3, 4, 4), 2.0))


# ------------------------------------------------------------------------------------------ angular error


def test_normal_angular_error_of_known_vectors() -> None:
    ten = math.radians(10.0)
    error = normal_angular_error(encoded((math.sin(ten), 0.0, math.cos(ten))), encoded((0.0, 0.0, 1.0)))
    assert error.item() == pytest.approx(10.0, abs=1e-3)
    assert normal_angular_error(encoded((1.0, 0.0, 0.0)), encoded((0.0, 0.0, 1.0))).item() == pytest.approx(90.0)
    assert normal_angular_error(encoded((0.0, 0.0, -1.0)), encoded((0.0, 0.0, 1.0))).item() == pytest.approx(180.0)


def test_normal_angular_error_of_identical_maps_is_zero(bricks) -> None:
    # acos(a . b) in float32 would read ~0.01 degrees here; the metric must not have such a floor.
    random = torch.rand(2, 3, 16, 16, generator=torch.Generator().manual_seed(1))
    assert normal_angular_error(random, random).max().item() < 1e-6
    assert normal_angular_error(bricks.normal[None], bricks.normal[None]).item() < 1e-6


def test_normal_angular_error_is_averaged_per_image() -> None:
    ten = math.radians(10.0)
    tilted = encoded((math.sin(ten), 0.0, math.cos(ten)))
    flat = encoded((0.0, 0.0, 1.0))
    half = torch.cat([tilted[..., :2], flat[..., 2:]], dim=-1)  # half the pixels off by 10 degrees
    assert normal_angular_error(half, flat).item() == pytest.approx(5.0, abs=1e-3)


# ------------------------------------------------------------------------------------------------ evaluate


def test_evaluate_identical_materials_scores_the_cap_everywhere(bricks, no_lpips) -> None:
    results = evaluate(bricks, bricks, lpips=no_lpips)
    for name in (*EVALUATED_MAPS, "relit"):
        assert results[f"{name}/psnr"] == 100.0, name
    assert results["normal/angular_error"] < 1e-6


def test_evaluate_reports_known_map_errors(bricks) -> None:
    truth = as_maps(bricks)
    truth["roughness"] = truth["roughness"] * 0.8  # room for +0.1 below 1
    predicted = {**truth, "roughness": truth["roughness"] + 0.1, "metalness": 1.0 - truth["metalness"]}
    results = evaluate(predicted, truth, lpips=False)
    assert results["roughness/psnr"] == pytest.approx(20.0, abs=1e-3)
    assert results["metalness/psnr"] == pytest.approx(0.0, abs=1e-6)  # every pixel off by 1
    assert results["basecolor/psnr"] == results["normal/psnr"] == results["height/psnr"] == 100.0
    assert results["relit/psnr"] < 100.0  # roughness and metalness change the renderings


def test_evaluate_accepts_opengl_normals(bricks) -> None:
    opengl = bricks.with_normal_convention("opengl")
    results = evaluate(opengl, bricks, lpips=False)
    assert results["normal/psnr"] == 100.0 and results["normal/angular_error"] < 1e-6
    maps = {**as_maps(opengl), "normal_convention": "opengl"}
    assert evaluate(maps, bricks, lpips=False)["relit/psnr"] == 100.0


def test_lpips_is_skipped_with_a_reason_never_a_number(bricks, no_lpips) -> None:
    assert not no_lpips.available
    assert "lpips" in no_lpips.reason
    with pytest.raises(RuntimeError, match="not available"):
        no_lpips(torch.zeros(1, 3, 8, 8), torch.zeros(1, 3, 8, 8))
    results = evaluate(bricks, bricks, lpips=no_lpips)
    for name in (*EVALUATED_MAPS, "relit"):
        assert f"{name}/lpips" not in results
        assert results[f"{name}/lpips_skipped"] == no_lpips.reason
    # None makes an LPIPS, which finds no package either.
    results = evaluate(bricks, bricks)
    assert not any(key.endswith("/lpips") for key in results)
    assert results["relit/lpips_skipped"] == no_lpips.reason


def test_lpips_false_leaves_it_out() -> None:
    material = generate_material("tiles", 16, seed=1000)
    results = evaluate(material, material, lpips=False)
    assert not any("lpips" in key for key in results)
    with pytest.raises(ValueError, match="`net`"):
        LPIPS(net="resnet")


def test_evaluate_rejects_bad_inputs_naming_them(bricks) -> None:
    small = generate_material("bricks", 16, seed=1000)
    with pytest.raises(ValueError, match="ground_truth"):
        evaluate(bricks, small, lpips=False)
    missing = as_maps(bricks)
    del missing["height"]
    with pytest.raises(ValueError, match=r"`predicted` lacks the maps \['height'\]"):
        evaluate(missing, bricks, lpips=False)
    with pytest.raises(ValueError, match=r"`ground_truth` lacks"):
        evaluate(bricks, {"basecolor": bricks.basecolor[None]}, lpips=False)
    wrong_channels = {**as_maps(bricks), "roughness": torch.zeros(1, 3, SIZE, SIZE)}
    with pytest.raises(ValueError, match=r"predicted\['roughness'\]"):
        evaluate(wrong_channels, bricks, lpips=False)
    out_of_range = {**as_maps(bricks), "basecolor": bricks.basecolor[None] + 2.0}
    with pytest.raises(ValueError, match=r"predicted\['basecolor'\]"):
        evaluate(out_of_range, bricks, lpips=False)
    unbatched = {**as_maps(bricks), "height": bricks.height}
    with pytest.raises(ValueError, match=r"predicted\['height'\]"):
        evaluate(unbatched, bricks, lpips=False)
    with pytest.raises(ValueError, match="`predicted`"):
        evaluate("bricks", bricks, lpips=False)
    with pytest.raises(ValueError, match="`lpips`"):
        evaluate(bricks, bricks, lpips="alex")


# ------------------------------------------------------------------------------------- aggregate and table


def test_aggregate_means_numbers_and_carries_reasons() -> None:
    rows = [
        {"basecolor/psnr": 20.0, "basecolor/lpips_skipped": "no weights", "normal/angular_error": 4.0},
        {"basecolor/psnr": 30.0, "basecolor/lpips_skipped": "no weights", "normal/angular_error": 2.0, "x": 1.0},
    ]
    out = aggregate(rows)
    assert out == {
        "basecolor/psnr": 25.0,
        "basecolor/lpips_skipped": "no weights",
        "normal/angular_error": 3.0,
        "x": 1.0,
    }
    with pytest.raises(ValueError, match="`rows`"):
        aggregate([])
    with pytest.raises(ValueError, match="mixes"):
        aggregate([{"a": 1.0}, {"a": "skipped"}])


def _row(value: float, lpips: float | None = None) -> dict[str, float | str]:
    row: dict[str, float | str] = {f"{name}/psnr": value for name in (*EVALUATED_MAPS, "relit")}
    row["normal/angular_error"] = 12.345
    for name in (*EVALUATED_MAPS, "relit"):
        if lpips is None:
            row[f"{name}/lpips_skipped"] = "the weights are not here"
        else:
            row[f"{name}/lpips"] = lpips
    return row


def test_format_table_has_a_row_per_method_and_the_numbers() -> None:
    table = format_table({"chord": _row(23.456), "trivial": _row(12.0)})
    lines = table.splitlines()
    assert lines[0].startswith("| method | basecolor PSNR ↑ | basecolor LPIPS ↓ |")
    assert lines[0].count("|") == lines[1].count("|") == lines[2].count("|")
    chord = next(line for line in lines if line.startswith("| chord |"))
    assert chord.count("23.46") == 6 and "skipped" in chord and chord.endswith("| 12.3 |")
    assert any(line.startswith("| trivial |") and "12.00" in line for line in lines)
    assert "LPIPS skipped: the weights are not here." in table
    with_lpips = format_table({"a": _row(30.0, lpips=0.1234)}, label="material")
    assert with_lpips.startswith("| material |") and "0.123" in with_lpips and "skipped" not in with_lpips
    with pytest.raises(ValueError, match="relit/psnr"):
        format_table({"a": {"basecolor/psnr": 1.0}})


# ------------------------------------------------------------------------------------------------ benchmark


def test_trivial_estimate() -> None:
    image = torch.rand(2, 3, 8, 8)
    maps = trivial_estimate(image)
    assert torch.equal(maps["basecolor"], image)
    assert maps["normal"].shape == (2, 3, 8, 8)
    assert maps["normal"][:, :, 0, 0].tolist() == [[0.5, 0.5, 1.0]] * 2
    assert (maps["roughness"] == 0.5).all() and (maps["metalness"] == 0).all() and (maps["height"] == 0.5).all()
    assert maps["roughness"].shape == maps["metalness"].shape == maps["height"].shape == (2, 1, 8, 8)
    with pytest.raises(ValueError, match="`image`"):
        trivial_estimate(torch.rand(3, 8, 8))


def test_procedural_test_set_is_every_family_at_held_out_seeds() -> None:
    assert min(TEST_SEEDS) >= 1000
    materials = procedural_test_set(16, seeds=(1000, 1001), families=["tiles", "bricks"])
    assert [name for name, _ in materials] == ["tiles_1000", "tiles_1001", "bricks_1000", "bricks_1001"]
    assert all(m.size == (16, 16) and m.metadata["family"] in ("tiles", "bricks") for _, m in materials)
    assert materials[0][1].metadata["seed"] == 1000
    again = procedural_test_set(16, seeds=(1000,), families=["tiles"])
    assert torch.equal(again[0][1].basecolor, materials[0][1].basecolor)  # deterministic
    with pytest.raises(ValueError, match="`families`"):
        procedural_test_set(16, families=["marble"])
    with pytest.raises(ValueError, match="`seeds`"):
        procedural_test_set(16, seeds=(1000, 1000))
    with pytest.raises(ValueError, match="`seeds`"):
        procedural_test_set(16, seeds=(-1,))


def test_evaluation_lights() -> None:
    assert torch.equal(evaluation_lights("corners").vectors, corner_lights().vectors)
    assert torch.equal(evaluation_lights("chord").vectors, chord_light(135.0).vectors)
    with pytest.raises(ValueError, match="`lighting`"):
        evaluation_lights("sun")


def test_run_benchmark_of_a_perfect_estimator_and_the_oracle_light(bricks) -> None:
    seen: list[dict] = []

    def perfect(image: torch.Tensor, **kwargs):
        seen.append({"shape": tuple(image.shape), **kwargs})
        return bricks  # the ground truth itself, as a Material

    def broken(image: torch.Tensor):
        raise RuntimeError("boom")

    materials = [("bricks_1000", bricks)]
    results = run_benchmark({"perfect": perfect, "broken": broken}, materials, lighting="corners", lpips=False)
    assert len(seen) == 4 and all(entry == {"shape": (1, 3, SIZE, SIZE)} for entry in seen)  # no light given
    row = results.methods["perfect"]
    assert all(row[f"{name}/psnr"] == 100.0 for name in (*EVALUATED_MAPS, "relit"))
    assert set(results.families["perfect"]) == {"bricks"}
    assert set(results.materials["perfect"]) == {"bricks_1000"}
    assert "broken" not in results.methods and results.failed["broken"]["bricks_1000"] == "RuntimeError: boom"
    assert results.settings["lighting"] == "corners" and results.settings["oracle_light"] is False
    assert "| perfect |" in results.table() and "corners lights" in results.table()

    seen.clear()
    oracle = run_benchmark({"perfect": perfect}, materials, lighting="chord", give_light=True, lpips=False)
    assert len(seen) == 1
    assert torch.allclose(seen[0]["light_direction"], chord_light(135.0).vectors.reshape(1, 3))
    assert oracle.settings["oracle_light"] is True and "ORACLE" in oracle.table()


def test_run_benchmark_inputs_are_reference_renderings(bricks) -> None:
    inputs = render_inputs(bricks, corner_lights())
    assert inputs.shape == (4, 3, SIZE, SIZE) and 0.0 <= inputs.min() and inputs.max() <= 1.0
    results = run_benchmark({"trivial": trivial_estimate}, [("b", bricks)], lpips=False)
    row = results.methods["trivial"]
    assert row["metalness/psnr"] == 100.0  # bricks are not metallic, nor is the trivial guess
    assert row["basecolor/psnr"] < 100.0 and row["normal/angular_error"] > 0.0
    with pytest.raises(ValueError, match="`estimators`"):
        run_benchmark({}, [("b", bricks)])
    with pytest.raises(ValueError, match="`materials`"):
        run_benchmark({"trivial": trivial_estimate}, [bricks])
    with pytest.raises(ValueError, match="`lighting`"):
        run_benchmark({"trivial": trivial_estimate}, [("b", bricks)], lighting="sun")
