"""The results of an evaluation as a report: `results.md` (Markdown tables) and `results.json` (the same numbers).

Two kinds of report, each built as `(markdown, report)` by a pure function:

- `folder_report`: folders of estimated materials scored against their ground truth (`chord_pipeline.evaluation
  .pairing`): one row for the method (the estimated folder's name), then one per material, what failed and what
  was unmatched.
- `benchmark_report`: a `BenchmarkResults` of `run_benchmark`: one row per method, then per family (or unseen kind)
  and per material, and what failed.

Both JSON reports start with `results_header` (`RESULTS_FORMAT`, its version, the library's version, the mode and the
settings); `write_results` writes a report's two files atomically.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..utils.files import atomic_write_bytes
from ..utils.version import __version__
from .benchmark import BenchmarkResults, finite_or_none, method_label
from .metrics import aggregate, format_quality_table, format_table
from .pairing import FolderPairing
from .unseen import UNSEEN_KINDS

__all__ = [
    "LIGHTING_PHRASES",
    "RESULTS_FORMAT",
    "RESULTS_JSON",
    "RESULTS_MD",
    "RESULTS_VERSION",
    "TEST_SET_TITLES",
    "benchmark_report",
    "count_phrase",
    "folder_report",
    "groups_phrase",
    "results_header",
    "write_results",
]

RESULTS_MD, RESULTS_JSON = "results.md", "results.json"
RESULTS_FORMAT, RESULTS_VERSION = "chord_pipeline.eval_results", 1
LIGHTING_PHRASES = {
    "corners": "the paper's four corner directional lights (one input image per light)",
    "chord": "Chord's directional light from the top-left (one input image)",
}
TEST_SET_TITLES = {
    "procedural": "procedural test set",
    "unseen": "materials of unseen kinds",
    "all": "procedural test set and materials of unseen kinds",
}


def count_phrase(number: int, noun: str) -> str:
    """`"1 family"`, `"3 families"`, `"2 seeds"`: a count with its noun, plural unless the count is 1."""
    plural = noun[:-1] + "ies" if noun.endswith("y") else noun + "s"
    return f"{number} {noun if number == 1 else plural}"


def groups_phrase(groups: Sequence[str]) -> str:
    """`"11 families and 8 unseen kinds"`: what a benchmark's materials are made of."""
    kinds = sum(group in UNSEEN_KINDS for group in groups)
    parts = [count_phrase(len(groups) - kinds, "family")] if len(groups) > kinds else []
    return " and ".join(parts + ([count_phrase(kinds, "unseen kind")] if kinds else []))


def _bullets(items: Mapping[str, str]) -> list[str]:
    """Markdown bullets `- `name`: reason`."""
    return [f"- `{name}`: {reason}" for name, reason in items.items()]


def results_header(mode: str, settings: dict[str, Any]) -> dict[str, Any]:
    """The first keys of a JSON report: its format and version, the library's version, `mode` and `settings`."""
    return {
        "format": RESULTS_FORMAT,
        "format_version": RESULTS_VERSION,
        "library_version": __version__,
        "mode": mode,
        "settings": settings,
    }


def folder_report(
    pred_dir: Path,
    gt_dir: Path,
    pairing: FolderPairing,
    scores: Mapping[str, dict[str, float | str]],
    failed: Mapping[str, str],
    skipped: Mapping[str, str],
) -> tuple[str, dict[str, Any]]:
    """The report of folders of estimated materials (`pred_dir`) scored against their ground truth (`gt_dir`).

    Args:
        pred_dir: The folder of estimated materials; its name is the method's.
        gt_dir: The folder of ground-truth materials.
        pairing: How their material folders matched (`pair_material_folders`).
        scores: What `evaluate_pairs` measured, by material.
        failed: Why the other pairs failed, by material (`evaluate_pairs`).
        skipped: What was not measured and why (`{"lpips": reason}`).

    Returns:
        The Markdown (the method's tables, the per-material tables, then the failed and unmatched materials) and
        the JSON-ready report (`results_header` of mode `"folders"`, then `methods`, `materials`, `failed`,
        `unmatched` and `skipped`).
    """
    method = pred_dir.resolve().name or str(pred_dir)
    per_material = dict(scores)
    methods = {method: aggregate(list(per_material.values()))} if per_material else {}
    lines = [f"# Evaluation: `{pred_dir}` against `{gt_dir}`", ""]
    lines += [f"{len(per_material)} of {len(pairing.pairs)} matched materials evaluated.", ""]
    if methods:
        lines += [format_table(methods), "", format_quality_table(methods), "", "## Per material", ""]
        lines += [
            format_table(per_material, label="material"),
            "",
            format_quality_table(per_material, "material", False),
        ]
    if failed:
        lines += ["", "## Failed (left out of the means)", "", *_bullets(failed)]
    if pairing.predicted_only or pairing.truth_only:
        unmatched = {name: "in PRED_DIR only" for name in pairing.predicted_only}
        unmatched.update({name: "in GT_DIR only" for name in pairing.truth_only})
        lines += ["", "## Unmatched (not evaluated)", "", *_bullets(unmatched)]
    settings = {"pred_dir": str(pred_dir.resolve()), "gt_dir": str(gt_dir.resolve()), "method": method}
    report = {
        **results_header("folders", settings),
        "methods": methods,
        "materials": {method: per_material},
        "failed": {method: dict(failed)} if failed else {},
        "unmatched": {"predicted_only": pairing.predicted_only, "ground_truth_only": pairing.truth_only},
        "skipped": dict(skipped),
    }
    return "\n".join(lines), report


def benchmark_report(
    results: BenchmarkResults,
    test_set: str,
    estimators: Sequence[str],
    seeds: Sequence[int],
    groups: Sequence[str],
    size: int,
) -> tuple[str, dict[str, Any]]:
    """The report of a benchmark run (`run_benchmark`), which `results` is; `results` itself is left as it is.

    Args:
        results: What the benchmark measured; its settings give the lighting, the oracle setting and the materials.
        test_set: The test set's name (`"procedural"`, `"unseen"` or `"all"`).
        estimators: The methods compared, in order.
        seeds: The material seeds.
        groups: The procedural families and/or unseen kinds the materials were made of.
        size: The materials' size in pixels (square).

    Returns:
        The Markdown (a title and a sentence on the test set, the per-method tables, then per family or kind and per
        material for each method, then the failed materials) and the JSON-ready report (`results_header` of mode
        `"procedural"` with the benchmark's settings plus `test_set`, `estimators`, `seeds`, `families` and the
        table's `label`, then `BenchmarkResults.to_dict`).
    """
    lighting, materials = results.settings["lighting"], results.settings["materials"]
    oracle = (
        " **Oracle setting: the estimators were given the true light direction.**"
        if results.settings["oracle_light"]
        else ""
    )
    lines = [
        f"# Benchmark: {TEST_SET_TITLES[test_set]}",
        "",
        f"{count_phrase(len(materials), 'material')} ({groups_phrase(groups)} x seeds "
        f"{', '.join(map(str, seeds))}), {size}x{size} px, rendered by the reference renderer "
        f"under {LIGHTING_PHRASES[lighting]} as the estimators' input.{oracle}",
        "",
    ]
    lines += [results.table(), "", results.quality_table()] if results.methods else ["No method produced any result."]
    for method in results.methods:
        families = results.families[method]
        lines += ["", f"## Per family or kind: {method}", "", format_table(families, label="family or kind")]
        lines += ["", format_quality_table(families, label="family or kind", note=False)]
    for method in results.methods:
        per_material = results.materials[method]
        lines += ["", f"## Per material: {method}", "", format_table(per_material, label="material")]
        lines += ["", format_quality_table(per_material, label="material", note=False)]
    for method, failed in results.failed.items():
        lines += ["", f"## Failed: {method} (left out of the means)", "", *_bullets(failed)]
    settings = {
        **results.settings,
        "test_set": test_set,
        "estimators": list(estimators),
        "seeds": list(seeds),
        "families": list(groups),
    }
    settings["label"] = method_label(settings)
    report = {**results_header("procedural", settings), **results.to_dict()}
    report["settings"] = settings
    return "\n".join(lines), report


def write_results(out: Path, markdown: str, report: dict[str, Any]) -> tuple[Path, Path]:
    """Writes `RESULTS_MD` and `RESULTS_JSON` into `out` (created if missing), each atomically (a complete file or
    the old one); NaN and infinities become JSON nulls. Returns their paths."""
    data = json.dumps(finite_or_none(report), indent=2, ensure_ascii=False, allow_nan=False).encode("utf-8")
    out.mkdir(parents=True, exist_ok=True)
    json_path = atomic_write_bytes(out / RESULTS_JSON, data + b"\n")
    md_path = atomic_write_bytes(out / RESULTS_MD, (markdown.rstrip() + "\n").encode("utf-8"))
    return md_path, json_path
