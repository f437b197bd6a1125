"""Estimated materials paired with their ground truth by folder name, and each pair scored with `evaluate`.

Two folders are compared: PRED_DIR (estimated materials) and GT_DIR (their ground truth), the names the messages use.
Each holds one material folder per material (`Material.save` layout, or maps with conventional names), and
`pair_material_folders` matches them by folder name; two material folders themselves (each with a `material.json`)
are one pair. `evaluate_pairs` loads and scores every pair; a pair that fails is reported, not raised, so the others
still count.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from ..materials import SIDECAR_NAME, Material
from .metrics import LPIPS, evaluate

__all__ = ["FolderPairing", "evaluate_pairs", "material_folders", "pair_material_folders"]


@dataclass(frozen=True)
class FolderPairing:
    """How the material folders of PRED_DIR and GT_DIR matched.

    Args:
        pairs: Material name -> (estimated folder, ground-truth folder), in PRED_DIR's (sorted) order.
        predicted_only: Names of PRED_DIR's material folders without a namesake in GT_DIR.
        truth_only: Names of GT_DIR's material folders without a namesake in PRED_DIR.
    """

    pairs: dict[str, tuple[Path, Path]]
    predicted_only: list[str]
    truth_only: list[str]


def material_folders(folder: Path) -> dict[str, Path]:
    """The sub-folders of `folder` by name, sorted, hidden ones (`.name`) left out."""
    return {path.name: path for path in sorted(folder.iterdir()) if path.is_dir() and not path.name.startswith(".")}


def pair_material_folders(pred_dir: Path, gt_dir: Path) -> FolderPairing:
    """Matches the material folders of `pred_dir` with those of `gt_dir` by name.

    When both are material folders themselves (each holds a `material.json`), they are the one pair, named after
    `pred_dir`.
    """
    if (pred_dir / SIDECAR_NAME).is_file() and (gt_dir / SIDECAR_NAME).is_file():
        return FolderPairing({pred_dir.resolve().name: (pred_dir, gt_dir)}, [], [])
    predicted, truth = material_folders(pred_dir), material_folders(gt_dir)
    pairs = {name: (predicted[name], truth[name]) for name in predicted if name in truth}
    return FolderPairing(
        pairs, [name for name in predicted if name not in truth], [name for name in truth if name not in predicted]
    )


def _load(path: Path, label: str) -> Material:
    """`Material.load(path)`, its error reworded as a `ValueError` that names the folder and `label`."""
    try:
        return Material.load(path)
    except Exception as error:
        raise ValueError(f"{label} material {str(path)!r} could not be loaded: {error}") from error


def _failure(error: Exception) -> str:
    """Why a pair failed: the message of a `ValueError` or `OSError`, else the error's type and message."""
    return str(error) if isinstance(error, (ValueError, OSError)) else f"{type(error).__name__}: {error}"


def evaluate_pairs(
    pairs: Mapping[str, tuple[Path, Path]],
    lpips: LPIPS | bool | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, dict[str, float | str]], dict[str, str]]:
    """Loads and scores each (estimated, ground-truth) pair of material folders with `evaluate`.

    Args:
        pairs: Material name -> (estimated folder, ground-truth folder), as `FolderPairing.pairs`.
        lpips: As in `evaluate`.
        progress: Called with `"evaluating <name>"` before each pair.

    Returns:
        The scores of each pair that was evaluated, by name, and why each other pair failed (a folder that does
        not load, or an evaluation that raised), by name; both in the order of `pairs`.
    """
    scores: dict[str, dict[str, float | str]] = {}
    failed: dict[str, str] = {}
    for name, (pred_path, gt_path) in pairs.items():
        if progress is not None:
            progress(f"evaluating {name}")
        try:
            predicted = _load(pred_path, "PRED_DIR")
            truth = _load(gt_path, "GT_DIR")
            scores[name] = evaluate(predicted, truth, lpips=lpips)
        except Exception as error:  # one bad pair is reported; the others are still scored
            failed[name] = _failure(error)
    return scores, failed
