"""Quality of the classic (weight-free) estimator: the current one, the one before issue 12 and the trivial estimate,
on the procedural test set and on materials of kinds no procedural family makes, under Chord's top-left light.

Each material is rendered by the reference renderer under Chord's light as the estimators' input; the estimates are
compared with the exact ground truth (`run_benchmark`). Prints, for each test set, the paper's table (PSNR per map,
relit under nine lights, normal error) and the roughness/metalness table (roughness MAE against the best constant,
false metal on dielectrics, metal IoU), then the per-kind roughness/metalness rows of the unseen set, as Markdown
ready for the README. At 256 px with both seeds (38 materials, 114 estimates) it costs about 7-12 CPU minutes,
most of it in the renderer and the grid search (measured on two shared cores: 10-13 minutes of wall time under a
load of 4); `--seeds 1000` halves it.

    python benchmarks/classic_quality.py                      # 256 px, seeds 1000 1001
    python benchmarks/classic_quality.py --size 128 --out quality.md
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from chord_pipeline.evaluation.baselines import PreviousClassicEstimator
from chord_pipeline.evaluation.benchmark import TEST_SEEDS, at_native_size, run_benchmark, trivial_estimate
from chord_pipeline.evaluation.metrics import QUALITY_TABLE_NOTE, format_quality_table
from chord_pipeline.evaluation.sets import benchmark_materials
from chord_pipeline.pipelines.classic import ClassicChordEstimator

TITLES = {"procedural": "Procedural test set", "unseen": "Materials of unseen kinds"}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=256, help="material size in pixels (default: 256)")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(TEST_SEEDS), help="material seeds")
    parser.add_argument("--out", type=Path, help="also write the Markdown to this file")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = parser.parse_args(argv)

    estimators = {
        "classic": at_native_size(ClassicChordEstimator()),
        "classic-previous": at_native_size(PreviousClassicEstimator()),
        "trivial": trivial_estimate,
    }
    progress = None if args.quiet else (lambda message: print(message, file=sys.stderr, flush=True))
    started = time.perf_counter()
    lines: list[str] = []
    details: list[str] = []
    for test_set, title in TITLES.items():
        materials = benchmark_materials(test_set, args.size, args.seeds)
        results = run_benchmark(estimators, materials, lighting="chord", lpips=False, progress=progress)
        heading = f"### {title}: {len(materials)} materials, {args.size} px, seeds {', '.join(map(str, args.seeds))}"
        lines += [heading, "", results.table(), "", results.quality_table(note=False), ""]
        for method, failed in results.failed.items():
            reasons = "; ".join(f"{name}: {reason}" for name, reason in failed.items())
            lines += [f"Failed ({method}, left out of the means): {reasons}", ""]
        if test_set == "unseen":
            for method, groups in results.families.items():
                details += [f"#### {title} per kind: {method}", "", format_quality_table(groups, "kind", False), ""]
    lines += [QUALITY_TABLE_NOTE, "", *details]
    lines.append(f"_{time.perf_counter() - started:.0f} s on this machine._")
    markdown = "\n".join(lines)
    print(markdown)
    if args.out is not None:
        args.out.write_text(markdown + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
