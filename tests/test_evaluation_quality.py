"""Issue 12's figures (roughness against the best constant, false metal, metal IoU) on hand-made maps, the materials
of unseen kinds, the named test sets and the previous classic estimator kept as a baseline."""

from __future__ import annotations

import pytest
import torch

from chord_pipeline.evaluation.baselines import PreviousClassicEstimator
from chord_pipeline.evaluation.benchmark import at_native_size, render_inputs, run_benchmark, trivial_estimate
from chord_pipeline.evaluation.lights import chord_light
from chord_pipeline.evaluation.metrics import (
    METAL_FRACTION,
    QUALITY_TABLE_NOTE,
    aggregate,
    best_constant_error,
    evaluate,
    false_metal_fraction,
    format_quality_table,
    mean_absolute_error,
    metal_iou,
    roughness_metalness_scores,
    roughness_ratio,
)
from chord_pipeline.evaluation.sets import TEST_SETS, benchmark_materials, set_groups
from chord_pipeline.evaluation.unseen import UNSEEN_KINDS, unseen_material, unseen_test_set
from chord_pipeline.materials.preview import seam_score
from chord_pipeline.physics.color import srgb_to_linear
from chord_pipeline.physics.height import height_to_normal
from chord_pipeline.procedural import FAMILIES

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def unseen() -> list:
    """Every unseen kind at 128 px, seed 1000."""
    return unseen_test_set(128, seeds=(1000,))


def _map(values: list[float], side: int = 4) -> torch.Tensor:
    """A `[1, 1, side, side]` map of `values`, row by row."""
    return torch.tensor(values, dtype=torch.float32).view(1, 1, side, side)


# 8 pixels at 0.25, 4 at 0.5 and 4 at 1.0: any constant in [0.25, 0.5] is best, at a mean error of 0.25.
ROUGHNESS = _map([0.25] * 8 + [0.5] * 4 + [1.0] * 4)


# -------------------------------------------------------------------------------------------------- metrics


def test_roughness_error_and_the_best_constant_on_hand_made_maps() -> None:
    assert mean_absolute_error(torch.full_like(ROUGHNESS, 0.75), ROUGHNESS).item() == 0.375  # (8 * .5 + 8 * .25) / 16
    assert mean_absolute_error(torch.full_like(ROUGHNESS, 0.5), ROUGHNESS).item() == 0.25
    assert mean_absolute_error(ROUGHNESS, ROUGHNESS).item() == 0.0
    assert best_constant_error(ROUGHNESS).item() == 0.25
    assert best_constant_error(torch.full_like(ROUGHNESS, 0.3)).item() == 0.0
    batch = torch.cat([ROUGHNESS, torch.zeros_like(ROUGHNESS)])
    assert best_constant_error(batch).tolist() == [0.25, 0.0]  # per image
    with pytest.raises(ValueError, match="`prediction`"):
        mean_absolute_error(torch.zeros(1, 1, 4, 5), ROUGHNESS)


def test_false_metal_and_metal_iou_on_hand_made_maps() -> None:
    dielectric = torch.zeros(1, 1, 4, 4)
    predicted = torch.zeros(1, 1, 4, 4)
    predicted.view(-1)[:3] = 0.6
    predicted.view(-1)[3] = 0.5  # not above the threshold: not metal
    assert false_metal_fraction(predicted, dielectric).item() == 3 / 16
    assert false_metal_fraction(dielectric, dielectric).item() == 0.0

    truth = _map([1.0] * 8 + [0.0] * 8)
    guess = _map([1.0] * 6 + [0.0] * 2 + [1.0] * 2 + [0.0] * 6)  # 6 of the 8 found, 2 false: 6 / 10
    assert metal_iou(guess, truth).item() == pytest.approx(0.6, abs=1e-7)
    assert metal_iou(truth, truth).item() == 1.0
    assert metal_iou(dielectric, dielectric).item() == 1.0  # nothing to find, nothing found
    assert false_metal_fraction(guess, truth).item() == 2 / 8  # of the 8 dielectric pixels
    with pytest.raises(ValueError, match="`target`"):
        metal_iou(guess, torch.zeros(1, 3, 4, 4))


def test_scores_report_false_metal_for_dielectrics_and_iou_for_metals() -> None:
    side = 20  # 400 pixels: 2 are 0.5 %, 8 are 2 % (METAL_FRACTION is 1 %)
    assert METAL_FRACTION == 0.01
    almost_dielectric, metal = torch.zeros(1, 1, side, side), torch.zeros(1, 1, side, side)
    almost_dielectric.view(-1)[:2] = 1.0
    metal.view(-1)[:8] = 1.0
    flat = torch.full((1, 1, side, side), 0.5)
    guess = torch.zeros(1, 1, side, side)
    guess.view(-1)[4:12] = 1.0  # overlaps `metal` on 4 pixels; 8 false on `almost_dielectric`

    scores = roughness_metalness_scores(
        {"roughness": flat, "metalness": guess}, {"roughness": flat, "metalness": almost_dielectric}
    )
    assert set(scores) == {"roughness/mae", "roughness/mae_best_constant", "metalness/false_metal"}
    assert scores["roughness/mae"] == scores["roughness/mae_best_constant"] == 0.0
    assert scores["metalness/false_metal"] == pytest.approx(8 / 398)
    scores = roughness_metalness_scores(
        {"roughness": flat, "metalness": guess}, {"roughness": flat, "metalness": metal}
    )
    assert set(scores) == {"roughness/mae", "roughness/mae_best_constant", "metalness/iou"}
    assert scores["metalness/iou"] == pytest.approx(4 / 12)
    # A batch of both: each figure from the images it applies to.
    both = roughness_metalness_scores(
        {"roughness": torch.cat([flat, flat]), "metalness": torch.cat([guess, guess])},
        {"roughness": torch.cat([flat, flat]), "metalness": torch.cat([almost_dielectric, metal])},
    )
    assert both["metalness/false_metal"] == pytest.approx(8 / 398) and both["metalness/iou"] == pytest.approx(4 / 12)


def test_evaluate_adds_the_figures() -> None:
    plate = unseen_material("rusty_metal_plate", 32, seed=1000)
    results = evaluate(plate, plate, lpips=False)
    assert results["roughness/mae"] == 0.0 and results["metalness/iou"] == 1.0
    assert results["roughness/mae_best_constant"] > 0.05  # rust and bare steel differ in roughness
    assert "metalness/false_metal" not in results
    trivial = trivial_estimate(render_inputs(plate, chord_light()))
    results = evaluate(trivial, plate, lpips=False)
    assert results["metalness/iou"] == 0.0  # no metal predicted
    expected = (plate.roughness - 0.5).abs().double().mean().item()
    assert results["roughness/mae"] == pytest.approx(expected, abs=1e-6)
    marble = unseen_material("polished_marble", 32, seed=1000)
    assert evaluate(marble, marble, lpips=False)["metalness/false_metal"] == 0.0
    relit = torch.zeros(1, 3, 8, 8)
    with pytest.raises(ValueError, match="`ground_truth_relit`"):
        evaluate(marble, marble, lpips=False, ground_truth_relit=relit)


def test_roughness_ratio_is_the_ratio_of_the_means_and_the_table_shows_it() -> None:
    near_constant = {"roughness/mae": 0.1, "roughness/mae_best_constant": 0.0, "metalness/false_metal": 0.25}
    varied = {"roughness/mae": 0.2, "roughness/mae_best_constant": 0.1, "metalness/iou": 0.5}
    mean = aggregate([near_constant, varied])
    assert roughness_ratio(mean) == pytest.approx(0.15 / 0.05)  # not the mean of the ratios (inf and 2)
    assert roughness_ratio(near_constant) is None and roughness_ratio({}) is None
    assert mean["metalness/false_metal"] == 0.25 and mean["metalness/iou"] == 0.5  # each over the rows having it

    table = format_quality_table({"classic": mean, "near": near_constant, "varied": varied}, label="material")
    lines = table.splitlines()
    assert lines[0].startswith("| material | roughness MAE ↓ | best constant MAE | roughness MAE / best constant ↓")
    assert "false metal on dielectrics % ↓" in lines[0] and lines[0].endswith("| metal IoU ↑ |")
    assert lines[2] == "| classic | 0.150 | 0.050 | 3.00 | 25.00 | 0.500 |"
    assert lines[3] == "| near | 0.100 | 0.000 | - | 25.00 | - |"
    assert lines[4] == "| varied | 0.200 | 0.100 | 2.00 | - | 0.500 |"
    assert table.endswith(QUALITY_TABLE_NOTE) and "ratio of" not in format_quality_table({"a": varied}, note=False)


# ------------------------------------------------------------------------------------------------ unseen set


def test_unseen_kinds_are_not_procedural_families(unseen) -> None:
    assert len(UNSEEN_KINDS) >= 6 and not set(UNSEEN_KINDS) & set(FAMILIES)
    assert "rusty_metal_plate" in UNSEEN_KINDS
    assert [name for name, _ in unseen] == [f"{kind}_1000" for kind in UNSEEN_KINDS]
    for name, material in unseen:
        assert material.tileable and material.size == (128, 128)
        assert material.metadata["kind"] == name.removesuffix("_1000") and material.metadata["seed"] == 1000
        assert "family" not in material.metadata and material.metadata["caption"]


def test_every_unseen_map_tiles(unseen) -> None:
    for name, material in unseen:
        for map_name, tensor in material.maps.items():
            score = seam_score(tensor[None]).item()
            assert score <= 1.5, (name, map_name, score)


def test_unseen_materials_are_physically_plausible(unseen) -> None:
    for name, material in unseen:
        metal = material.metalness[0] > 0.5
        assert set(material.metalness.unique().tolist()) <= {0.0, 1.0}, name
        assert 0.05 <= material.roughness.min() and material.roughness.max() <= 0.95, name
        strength = material.metadata["normal_strength"]
        assert torch.allclose(material.normal, height_to_normal(material.height[None], strength=strength)[0]), name
        linear = srgb_to_linear(material.basecolor)
        if metal.any():  # metals reflect brightly (F0 of steel or better)
            assert linear[:, metal].mean() > 0.5, name
        if (~metal).any():  # dielectric albedo: neither black nor white (linear luminance)
            luminance = (torch.tensor([0.2126, 0.7152, 0.0722]).view(3, 1) * linear[:, ~metal]).sum(dim=0)
            assert 0.01 < luminance.min() and luminance.max() < 0.9, name
    materials = dict(unseen)
    plate = materials["rusty_metal_plate_1000"].metalness
    assert 0.4 < plate.mean() < 0.85  # bare steel with rust patches
    assert materials["brushed_metal_1000"].metalness.min() == 1.0
    glossy = ("crackle_glaze", "polished_marble", "brushed_metal")
    assert all(materials[f"{kind}_1000"].roughness.median() <= 0.35 for kind in glossy)
    assert all(materials[f"{kind}_1000"].roughness.median() >= 0.6 for kind in ("concrete", "sand_ripples"))
    assert all(
        materials[f"{kind}_1000"].roughness.median() >= 0.35 for kind in ("chipped_paint_wall", "studded_rubber")
    )


def test_unseen_materials_are_deterministic_per_seed(unseen) -> None:
    again = unseen_material("rusty_metal_plate", 128, seed=1000)
    original = dict(unseen)["rusty_metal_plate_1000"]
    assert all(torch.equal(again.maps[name], original.maps[name]) for name in original.maps)
    assert again.metadata == original.metadata
    other = unseen_material("rusty_metal_plate", 128, seed=1001)
    assert not torch.equal(other.metalness, original.metalness)
    with pytest.raises(ValueError, match="`kind`"):
        unseen_material("bricks", 32)
    with pytest.raises(ValueError, match="`seed`"):
        unseen_material("concrete", 32, seed=-1)
    with pytest.raises(ValueError, match="`seeds`"):
        unseen_test_set(16, seeds=(1, 1))
    with pytest.raises(ValueError, match="`kinds`"):
        unseen_test_set(16, kinds=["marble"])


def test_named_test_sets_and_grouping_by_kind() -> None:
    assert TEST_SETS == ("procedural", "unseen", "all")
    assert set_groups("procedural") == tuple(FAMILIES) and set_groups("unseen") == tuple(UNSEEN_KINDS)
    assert set_groups("all") == tuple(FAMILIES) + tuple(UNSEEN_KINDS)
    materials = benchmark_materials("all", 16, (1000,), ["concrete", "tiles"])
    assert [name for name, _ in materials] == ["tiles_1000", "concrete_1000"]  # procedural first
    with pytest.raises(ValueError, match="`groups`"):
        benchmark_materials("unseen", 16, (1000,), ["tiles"])
    with pytest.raises(ValueError, match="`test_set`"):
        benchmark_materials("photos", 16)
    results = run_benchmark({"trivial": trivial_estimate}, materials, lighting="chord", lpips=False)
    assert set(results.families["trivial"]) == {"tiles", "concrete"}
    assert "metalness/false_metal" in results.methods["trivial"] and "roughness/mae" in results.methods["trivial"]
    assert "| method (chord lights) |" in results.quality_table()


# ---------------------------------------------------------------------------------------- previous classic


def test_the_previous_classic_baseline_runs() -> None:
    plate = unseen_material("rusty_metal_plate", 32, seed=1000)
    image = render_inputs(plate, chord_light())  # [1, 3, 32, 32]
    estimate = at_native_size(PreviousClassicEstimator())
    output = estimate(image)
    assert output.basecolor.shape == (1, 3, 32, 32) and output.roughness.shape == (1, 1, 32, 32)
    assert output.ambient_occlusion is None  # that release computed none
    assert set(output.metalness.unique().tolist()) <= {0.0, 1.0}  # majority-filtered
    assert torch.equal(estimate(image).roughness, output.roughness)  # no randomness
    given = estimate(image, light_direction=chord_light().vectors.reshape(1, 3))
    assert torch.equal(given.normal, output.normal)  # Chord's light is what it assumes
    smaller = PreviousClassicEstimator()(image, processing_resolution=16, output_type="pt")
    assert smaller.normal.shape == (1, 3, 32, 32)  # estimated at 16 px, returned at the input's size
    results = run_benchmark({"classic-previous": estimate}, [("plate", plate)], lighting="chord", lpips=False)
    assert results.failed == {} and 0.0 <= results.methods["classic-previous"]["metalness/iou"] <= 1.0
