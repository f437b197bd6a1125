"""How much of a material's roughness its input image shows, under Chord's one top-left light.

For each test material (the classic benchmark's sets), the input is rendered twice with the reference renderer: with
the material's own roughness map, and with the roughness replaced by a constant prior level (the classic estimator's:
0.8 for a dielectric, 0.4 for a metal), the twin's image then matched to the first in exposure (a per-channel gain
and offset in linear light: what a brighter basecolor or a uniform sheen would change). Where the two are the same
to within a level or so of 8-bit sRGB, no estimator that reads only the image can tell the material from its twin:
it gives both the same answer, and one of the two gets it wrong by their difference in roughness. Only a prior that
knows which kind of surface it is looking at (what a learned model takes from its data) can pick.

Prints, per material, the two inputs' PSNR and mean absolute difference (in 8-bit levels), the roughness error of
the prior level and that of the best constant (the truth's median), then, per set, the ratio to the best constant's
error of an estimator exact on every material whose image shows its roughness and answering the prior on the others.

    python benchmarks/roughness_observability.py                 # 256 px, seeds 1000 1001, both test sets
    python benchmarks/roughness_observability.py --threshold 40  # "the same image" from a PSNR of 40 dB
"""

from __future__ import annotations

import argparse
import dataclasses

import torch

from chord_pipeline.evaluation.benchmark import TEST_SEEDS, evaluation_lights, render_inputs
from chord_pipeline.evaluation.metrics import METAL_FRACTION, best_constant_error, true_metal_fraction
from chord_pipeline.evaluation.sets import benchmark_materials
from chord_pipeline.physics.color import linear_to_srgb, srgb_to_linear
from chord_pipeline.pipelines.classic import ClassicSettings


def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    mse = (a - b).pow(2).mean().clamp(min=1e-12)
    return (10 * torch.log10(1 / mse)).item()


def match_exposure(image: torch.Tensor, twin: torch.Tensor) -> torch.Tensor:
    """`twin` (sRGB, `[L, 3, H, W]`) under the per-channel gain and offset in linear light that best match `image`:
    what a brighter or darker basecolor and a uniform specular sheen change, which no single image can tell apart
    from a change of roughness."""
    a, b = srgb_to_linear(image).flatten(2), srgb_to_linear(twin).flatten(2)  # [L,3,HW]
    b_mean, a_mean = b.mean(-1, keepdim=True), a.mean(-1, keepdim=True)
    gain = ((a - a_mean) * (b - b_mean)).mean(-1, keepdim=True) / (b - b_mean).pow(2).mean(-1, keepdim=True)
    matched = a_mean + gain.clamp(min=0) * (b - b_mean)
    return linear_to_srgb(matched.clamp(min=0).view_as(twin)).clamp(0, 1)


def observability(materials, prior_dielectric: float, prior_metal: float, threshold: float) -> list[dict]:
    """Per material: the prior level, the PSNR between its input and its twin's (exposure matched), the mean
    difference in 8-bit levels, whether that counts as the same image, and the roughness errors of the prior level
    and of the best constant."""
    lights = evaluation_lights("chord")
    rows = []
    for name, material in materials:
        metal = true_metal_fraction(material.metalness[None]).item() >= METAL_FRACTION
        prior = prior_metal if metal else prior_dielectric
        twin = dataclasses.replace(material, roughness=torch.full_like(material.roughness, prior))
        image = render_inputs(material, lights)
        twin_image = match_exposure(image, render_inputs(twin, lights))
        same = psnr(image, twin_image)
        rows.append(
            {
                "name": name,
                "prior": prior,
                "psnr": same,
                "levels": (image - twin_image).abs().mean().item() * 255,
                "hidden": same >= threshold,
                "prior_error": (material.roughness - prior).abs().mean().item(),
                "best_error": best_constant_error(material.roughness[None]).item(),
            }
        )
    return rows


def ceiling(rows: list[dict]) -> float:
    """mean(error) / mean(best constant error) of an estimator exact (the best constant) on every material whose
    image shows its roughness and answering the prior on the others."""
    errors = [row["prior_error"] if row["hidden"] else row["best_error"] for row in rows]
    return sum(errors) / sum(row["best_error"] for row in rows)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=256, help="material size in pixels (default: 256)")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(TEST_SEEDS), help="material seeds")
    parser.add_argument(
        "--threshold", type=float, default=45.0, help="PSNR (dB) from which two inputs count as the same image"
    )
    args = parser.parse_args(argv)

    settings = ClassicSettings()
    print("| set | material | prior | PSNR to the twin's image | mean diff (8-bit) | prior MAE | best constant MAE |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    summary = []
    for test_set in ("procedural", "unseen"):
        materials = benchmark_materials(test_set, args.size, args.seeds)
        rows = observability(materials, settings.roughness_level, settings.metal_roughness, args.threshold)
        for row in rows:
            mark = " (hidden)" if row["hidden"] else ""
            print(
                f"| {test_set} | {row['name']}{mark} | {row['prior']:.2f} | {row['psnr']:.1f} dB | "
                f"{row['levels']:.2f} | {row['prior_error']:.3f} | {row['best_error']:.3f} |"
            )
        hidden = sum(row["hidden"] for row in rows)
        summary.append(
            f"{test_set}: {hidden} of {len(rows)} materials do not show their roughness (PSNR >= {args.threshold:g} "
            f"dB to their twin's image); exact elsewhere and the prior on those, an estimator reaches "
            f"{ceiling(rows):.2f}x the best constant's error (dielectric prior {settings.roughness_level:g})."
        )
    print("\n" + "\n".join(summary))


if __name__ == "__main__":
    main()
