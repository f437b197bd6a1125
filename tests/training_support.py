"""The training runs the tests make, in one place: the tiny estimator's options, its CPU smoke run, and a run resumed
from a checkpoint next to the same run straight through. `benchmarks/bench_training.py` times the smoke run."""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

SIZE = 32
# The options every script test shares: the tiny model at 32 px, the perceptual terms off (no VGG-16 weights here).
TINY_ARGS = [
    "--model_config",
    "tiny",
    "--resolution",
    str(SIZE),
    "--validation_resolution",
    str(SIZE),
    "--perceptual_weight",
    "0",
    "--render_perceptual_weight",
    "0",
    "--lr_warmup_steps",
    "0",
    "--learning_rate",
    "1e-3",
]
SMOKE_STEPS = 100


def smoke_args(output_dir: Path, steps: int = SMOKE_STEPS) -> list[str]:
    """`train_chord`'s arguments for the CPU smoke run: `steps` steps of the tiny model on procedural materials,
    validated on held-out procedural materials before and after, a checkpoint every `steps // 2` steps with at most
    one kept (so one is pruned)."""
    return [
        *TINY_ARGS,
        "--learning_rate",
        "2e-3",
        "--train_batch_size",
        "2",
        "--max_train_steps",
        str(steps),
        "--checkpointing_steps",
        str(max(1, steps // 2)),
        "--checkpoints_total_limit",
        "1",
        "--validation_steps",
        "0",
        "--num_validation_materials",
        "6",
        "--output_dir",
        str(output_dir),
    ]


def straight_and_resumed(
    main: Callable[[Any], Any],
    parse_args: Callable[[list[str]], Any],
    args: Sequence[str],
    root: Path,
    checkpoint: str,
    carried: Sequence[str] = (),
) -> tuple[Any, Any]:
    """A training script's run straight through (into `root/straight`), and the same run resumed with
    `--resume_from_checkpoint latest` from its `checkpoint` folder copied into `root/resumed` (with the folders
    `carried`, e.g. data the first run prepared): the two results."""
    straight = main(parse_args([*args, "--output_dir", str(root / "straight")]))
    for name in (checkpoint, *carried):
        shutil.copytree(root / "straight" / name, root / "resumed" / name)
    resumed = main(parse_args([*args, "--output_dir", str(root / "resumed"), "--resume_from_checkpoint", "latest"]))
    return straight, resumed
