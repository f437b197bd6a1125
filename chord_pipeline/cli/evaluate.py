"""`chord eval`: the paper's metrics (section 5.3) for estimated materials against their ground truth.

  chord eval PRED_DIR GT_DIR [--out DIR]
      PRED_DIR and GT_DIR hold one material folder per material (Material layout, or maps with conventional
      names), matched by folder name; unmatched folders are listed, folders that fail to load are reported and
      left out. Two material folders themselves are compared as one pair.

  chord eval --procedural [--test-set procedural|unseen|all] [--estimators classic classic-previous trivial]
             [--size 256] [--seeds 1000 1001] [--families ...] [--lighting corners|chord] [--oracle-light] [--out DIR]
      The benchmark: every procedural family at the held-out seeds (--test-set procedural), materials of kinds no
      family makes (unseen: rusty metal plate, crackle glaze, concrete, ...), or both (all), rendered under the
      paper's four corner lights (or Chord's top-left light) as each estimator's input, the estimates compared with
      the exact ground truth. Estimators estimate the light themselves; --oracle-light gives them the true one
      (labelled as such). classic-previous is the classic estimator as it was before issue 12, for comparison.

Metrics: PSNR and LPIPS of basecolor, normal, roughness, metalness and height, of renderings under nine lights
("relit"), and the normal's mean angular error; then the roughness mean absolute error against that of the best
constant (their ratio is the ratio of the means over the materials), the false metal on dielectrics (materials
with less than 1% true metal) and the IoU of the metal (materials with more). LPIPS is computed only if the `lpips`
package and its backbone weights are already on this machine; otherwise it is reported as skipped, with the
reason, never as a number.

Writes results.md (the table, one row per method, then per family and per material) and results.json (the same
numbers, the settings, and what failed or was skipped and why) into --out, atomically, and prints the table.

Exit codes: 0 all evaluated, 1 some materials failed, 2 usage error or nothing matched, 3 the Chord model could not
be loaded (--estimators chord).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from .common import Console, ExitCode, UsageError
from .options import add_device_arguments, command_parser, int_at_least

ESTIMATOR_CHOICES: tuple[str, ...] = ("classic", "classic-previous", "trivial", "chord")
DEFAULT_ESTIMATORS: tuple[str, ...] = ("classic", "classic-previous", "trivial")
DEFAULT_SIZE = 256
DEFAULT_PROCEDURAL_OUT = Path("outputs/benchmark")
# Options of the benchmark only; None marks "not given", so folder mode can reject them.
_PROCEDURAL_OPTIONS = ("test_set", "estimators", "size", "seeds", "families", "lighting", "checkpoint", "pretrained")


def _group_names(test_set: str = "all") -> tuple[str, ...]:
    """The procedural families and/or unseen kinds of a test set."""
    from ..evaluation.sets import set_groups

    return set_groups(test_set)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from ..evaluation.benchmark import LIGHTINGS, TEST_SEEDS
    from ..evaluation.sets import TEST_SETS

    summary = "score estimated materials against ground truth (PSNR, LPIPS, normal error), or run the benchmark"
    parser = command_parser(subparsers, "eval", summary, __doc__)
    parser.add_argument("pred_dir", nargs="?", type=Path, metavar="PRED_DIR", help="folder of estimated materials")
    parser.add_argument("gt_dir", nargs="?", type=Path, metavar="GT_DIR", help="folder of ground-truth materials")
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help=f"where results.md and results.json go (default: PRED_DIR; with --procedural {DEFAULT_PROCEDURAL_OUT})",
    )
    parser.add_argument("--no-lpips", action="store_true", help="leave LPIPS out even if its weights are here")
    parser.add_argument("--quiet", action="store_true", help="no progress or notes; only the table and failures")
    bench = parser.add_argument_group("benchmark (--procedural)")
    bench.add_argument(
        "--procedural",
        action="store_true",
        help="run the benchmark on made materials with exact ground truth (see --test-set) instead of folders",
    )
    bench.add_argument(
        "--test-set",
        choices=TEST_SETS,
        help="procedural = every procedural family at the seeds; unseen = materials of kinds no family makes ("
        + ", ".join(_group_names("unseen"))
        + "); all = both (default: procedural)",
    )
    bench.add_argument(
        "--estimators",
        nargs="+",
        choices=ESTIMATOR_CHOICES,
        metavar="NAME",
        help=f"methods to compare, from {', '.join(ESTIMATOR_CHOICES)} (chord needs the weights) "
        f"(default: {' '.join(DEFAULT_ESTIMATORS)})",
    )
    bench.add_argument(
        "--size", type=int_at_least(16), metavar="N", help=f"test material size in pixels (default: {DEFAULT_SIZE})"
    )
    bench.add_argument(
        "--seeds",
        nargs="+",
        type=int_at_least(0),
        metavar="SEED",
        help=f"material seeds; the defaults are held out from training seeds below 1000 "
        f"(default: {' '.join(map(str, TEST_SEEDS))})",
    )
    bench.add_argument(
        "--families",
        nargs="+",
        metavar="FAMILY",
        help="procedural families and/or unseen kinds to include, from the test set's (default: all; families: "
        + ", ".join(_group_names("procedural"))
        + ")",
    )
    bench.add_argument(
        "--lighting",
        choices=LIGHTINGS,
        help="input lights: corners = the paper's four corner directional lights, one input each; chord = one "
        "light from the top-left, as Chord's training images (default: corners)",
    )
    bench.add_argument(
        "--oracle-light",
        action="store_true",
        help="give the estimators the true light direction (an oracle setting, labelled in the results)",
    )
    model = bench.add_mutually_exclusive_group()
    model.add_argument(
        "--checkpoint", metavar="FILE_OR_REPO", help="Chord checkpoint for --estimators chord (as chord estimate)"
    )
    model.add_argument(
        "--pretrained", type=Path, metavar="DIR", help="ChordPipeline.save_pretrained folder for --estimators chord"
    )
    add_device_arguments(
        bench, "dtype of the chord estimator", device_help="device of the chord estimator (default: %(default)s)"
    )
    parser.set_defaults(run=run)


# ------------------------------------------------------------------------------------------------- checks


def _validate(args: argparse.Namespace) -> None:
    """Checks the combination of options and fills in the benchmark defaults. Raises `UsageError`."""
    from ..evaluation.benchmark import TEST_SEEDS

    if args.procedural:
        if args.pred_dir is not None:
            raise UsageError("--procedural takes no PRED_DIR/GT_DIR: it makes its own test materials.")
        args.test_set = args.test_set or "procedural"
        args.estimators = list(dict.fromkeys(args.estimators or DEFAULT_ESTIMATORS))
        args.size = args.size if args.size is not None else DEFAULT_SIZE
        args.seeds = list(args.seeds if args.seeds is not None else TEST_SEEDS)
        if len(set(args.seeds)) != len(args.seeds):
            raise UsageError(f"--seeds must be distinct, got {' '.join(map(str, args.seeds))}.")
        groups = _group_names(args.test_set)
        if args.families is not None:
            unknown = [name for name in args.families if name not in groups]
            if unknown:
                raise UsageError(
                    f"--families: unknown {', '.join(unknown)} in --test-set {args.test_set}; "
                    f"choose from {', '.join(groups)}."
                )
            args.families = list(dict.fromkeys(args.families))
        args.lighting = args.lighting or "corners"
        if (args.checkpoint is not None or args.pretrained is not None) and "chord" not in args.estimators:
            raise UsageError("--checkpoint/--pretrained apply to --estimators chord.")
        args.out = args.out if args.out is not None else DEFAULT_PROCEDURAL_OUT
    else:
        if args.pred_dir is None or args.gt_dir is None:
            raise UsageError("give PRED_DIR and GT_DIR (two folders of material folders), or --procedural.")
        given = [name for name in _PROCEDURAL_OPTIONS if getattr(args, name) is not None]
        given += ["oracle_light"] if args.oracle_light else []
        if given:
            options = ", ".join("--" + name.replace("_", "-") for name in given)
            raise UsageError(f"{options}: these options only work with --procedural.")
        for label, folder in (("PRED_DIR", args.pred_dir), ("GT_DIR", args.gt_dir)):
            if not folder.is_dir():
                raise UsageError(f"{label} {str(folder)!r} is not an existing folder.")
        args.out = args.out if args.out is not None else args.pred_dir
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {str(args.out)!r} exists and is not a folder.")


# ---------------------------------------------------------------------------------------------- estimators


def _chord_estimator(args: argparse.Namespace):
    """The Chord model, loaded as `chord estimate --estimator chord` loads it. Raises its load errors."""
    from ..evaluation.benchmark import at_native_size
    from ..loading import load_estimator

    # Never the classic fallback of `chord estimate`: a row named chord must be Chord.
    loaded = load_estimator(
        choice="chord",
        checkpoint=args.checkpoint,
        pretrained=args.pretrained,
        device=args.device,
        dtype=args.dtype,
        processing_resolution=0,
    )
    return at_native_size(loaded.pipe)


def load_estimators(args: argparse.Namespace) -> dict[str, Any]:
    """Method name -> callable `image -> prediction`, for the names in `args.estimators`."""
    from ..evaluation.baselines import PreviousClassicEstimator
    from ..evaluation.benchmark import at_native_size, trivial_estimate
    from ..pipelines.classic import ClassicChordEstimator

    estimators: dict[str, Any] = {}
    for name in args.estimators:
        if name == "trivial":
            estimators[name] = trivial_estimate
        elif name == "classic":
            estimators[name] = at_native_size(ClassicChordEstimator())
        elif name == "classic-previous":
            estimators[name] = at_native_size(PreviousClassicEstimator())
        else:
            estimators[name] = _chord_estimator(args)
    return estimators


# ---------------------------------------------------------------------------------------------- folder mode


def _run_folders(args: argparse.Namespace, console: Console, lpips) -> tuple[int, str, dict[str, Any]] | int:
    from ..evaluation.pairing import evaluate_pairs, pair_material_folders
    from ..evaluation.report import folder_report

    note = console.note
    pairing = pair_material_folders(args.pred_dir, args.gt_dir)
    for name in pairing.predicted_only:
        note(f"unmatched: {name!r} is in PRED_DIR only")
    for name in pairing.truth_only:
        note(f"unmatched: {name!r} is in GT_DIR only")
    if not pairing.pairs:
        console.error(
            f"no material folder of {str(args.pred_dir)!r} has a namesake in {str(args.gt_dir)!r} "
            f"(PRED_DIR: {pairing.predicted_only or 'none'}; GT_DIR: {pairing.truth_only or 'none'})"
        )
        return ExitCode.USAGE
    scores, failed = evaluate_pairs(pairing.pairs, lpips=lpips, progress=note)
    skipped = _lpips_skipped(lpips)
    markdown, report = folder_report(args.pred_dir, args.gt_dir, pairing, scores, failed, skipped)
    return (ExitCode.FAILED if failed else ExitCode.OK), markdown, report


def _lpips_skipped(lpips) -> dict[str, str]:
    if lpips is False:
        return {"lpips": "left out (--no-lpips)"}
    return {} if lpips.available else {"lpips": lpips.reason}


# ------------------------------------------------------------------------------------------ procedural mode


def _run_procedural(args: argparse.Namespace, console: Console, lpips) -> tuple[int, str, dict[str, Any]] | int:
    from ..evaluation.benchmark import TEST_SEEDS, run_benchmark
    from ..evaluation.report import benchmark_report, count_phrase, groups_phrase
    from ..evaluation.sets import benchmark_materials
    from ..loading import EstimatorLoadError
    from ..models.official_checkpoint import ChordCheckpointError, ChordWeightsNotFoundError

    note = console.note
    if min(args.seeds) < TEST_SEEDS[0]:
        note("note: seeds below 1000 may coincide with training seeds (counted up from 0): not a held-out test")
    try:
        estimators = load_estimators(args)
    except (ChordWeightsNotFoundError, ChordCheckpointError, EstimatorLoadError) as error:
        console.error(str(error))
        return ExitCode.NO_MODEL
    except ValueError as error:  # a bad --device or --dtype
        console.error(str(error))
        return ExitCode.USAGE
    groups = args.families or list(_group_names(args.test_set))
    note(f"making the test set: {groups_phrase(groups)} x {count_phrase(len(args.seeds), 'seed')}")
    materials = benchmark_materials(args.test_set, args.size, args.seeds, groups)
    results = run_benchmark(
        estimators,
        materials,
        lighting=args.lighting,
        give_light=args.oracle_light,
        lpips=lpips,
        progress=note,
    )
    if lpips is False:
        results.skipped["lpips"] = "left out (--no-lpips)"
    markdown, report = benchmark_report(results, args.test_set, args.estimators, args.seeds, groups, args.size)
    return (ExitCode.FAILED if results.failed else ExitCode.OK), markdown, report


# ------------------------------------------------------------------------------------------------------ run


def run(args: argparse.Namespace) -> int:
    from ..evaluation.metrics import LPIPS
    from ..evaluation.report import write_results

    started = time.perf_counter()

    console = Console("chord eval", args.quiet)
    try:
        _validate(args)
    except UsageError as error:
        console.error(str(error))
        return ExitCode.USAGE
    lpips = False if args.no_lpips else LPIPS()
    if lpips is not False and not lpips.available:
        console.note(f"note: LPIPS skipped: {lpips.reason}")
    outcome = (_run_procedural if args.procedural else _run_folders)(args, console, lpips)
    if isinstance(outcome, int):
        return outcome
    code, markdown, report = outcome
    try:
        md_path, json_path = write_results(args.out, markdown, report)
    except OSError as error:
        console.error(f"could not write the results into {str(args.out)!r}: {error}")
        return ExitCode.FAILED
    # The main table and what failed; the per-family and per-material tables are in the file.
    sections = markdown.split("\n## ")
    shown = [sections[0].rstrip(), *(s.rstrip() for s in sections[1:] if s.startswith(("Failed", "Unmatched")))]
    print("\n\n## ".join(shown))
    print(f"\nwritten: {md_path} and {json_path} in {time.perf_counter() - started:.1f} s")
    return code
