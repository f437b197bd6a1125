"""What the two training scripts share, in the shape of diffusers' training examples: the options both take, the
accelerator set-up, the optimizer/data/schedule of a run, trackers, checkpoints and the training loop with its resume.

`train_chord` (the estimator) and `train_text_to_texture_lora_sdxl` (the SDXL texture LoRA) each keep their own
`parse_args(input_args=None)` + `main(args)`, their models, losses, checkpoint contents and validation; they declare
their own options and add these with `add_training_options`, and run their steps through `run_training_loop`:

    parser = argparse.ArgumentParser(...)
    ...  # the script's own option groups
    add_training_options(parser, output_dir="my-run", tracker_project_name="my-run", ...)

    accelerator, logger, trackers = setup_accelerator(args, __name__)
    schedule = training_schedule(args, accelerator, model.parameters(), dataset, "training data")
    model, schedule = prepare_training(args, accelerator, model, schedule, trackers)
    start = resume_state(args, accelerator, logger, schedule.updates_per_epoch)
    run_training_loop(args, accelerator, logger, model, schedule, dataset, start, compute_loss=..., ...)

Checkpoints are `OUTPUT_DIR/checkpoint-N` folders of accelerate's state (the scripts' save and load hooks decide what
the model part holds). The data order depends on (seed, epoch) only and each micro-batch draws its random numbers from
a generator seeded by (seed, micro-batch, process), so a resumed run continues bit for bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = [
    "CHECKPOINT_PREFIX",
    "LR_SCHEDULERS",
    "TRACKERS",
    "ResumePoint",
    "TrainingSchedule",
    "TrainingStep",
    "add_training_options",
    "available_trackers",
    "check_at_least",
    "check_training_args",
    "checkpoint_folders",
    "derived_seed",
    "parse_checked",
    "prepare_training",
    "prune_checkpoints",
    "resume_checkpoint",
    "resume_state",
    "run_training_loop",
    "save_checkpoint",
    "setup_accelerator",
    "tracker_names",
    "training_parser",
    "training_schedule",
]

# `--report_to` name -> the module that must be installed for it.
TRACKERS: dict[str, str] = {"tensorboard": "tensorboard", "wandb": "wandb"}
CHECKPOINT_PREFIX = "checkpoint-"
LR_SCHEDULERS: tuple[str, ...] = (
    "linear",
    "cosine",
    "cosine_with_restarts",
    "polynomial",
    "constant",
    "constant_with_warmup",
)


# ------------------------------------------------------------------------------------------------------- options


def training_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """The parser of a training script: its name on the command line, its description, defaults shown in `--help`."""
    return argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )


def add_training_options(
    parser: argparse.ArgumentParser,
    *,
    output_dir: str,
    tracker_project_name: str,
    train_batch_size: int = 1,
    num_train_epochs: int = 100,
    learning_rate: float = 1e-4,
    lr_scheduler: str = "constant",
    lr_warmup_steps: int = 0,
    checkpointing_steps: int = 500,
    epochs_help: str | None = None,
    report_to_note: str | None = None,
) -> argparse.ArgumentParser:
    """Adds the options every training script takes (what `setup_accelerator`, `training_schedule`, the
    checkpoints and `run_training_loop` read) as the groups "optimisation" and "logging and checkpoints".

    Args:
        parser: The script's parser; the two groups come after the groups it already has.
        output_dir, tracker_project_name: The defaults of `--output_dir` and `--tracker_project_name`.
        train_batch_size, num_train_epochs, learning_rate, lr_scheduler, lr_warmup_steps, checkpointing_steps: The
            defaults of these options; the keyword defaults are a plain fine-tuning run (batch 1, 100 epochs, a
            constant lr of 1e-4 without warm-up, a checkpoint every 500 steps).
        epochs_help: The help of `--num_train_epochs` (e.g. the paper's numbers), None for none.
        report_to_note: Appended in brackets to the help of `--report_to`.

    Returns:
        The "optimisation" group, for the script's own optimisation options.
    """
    train = parser.add_argument_group("optimisation")
    train.add_argument("--output_dir", default=output_dir)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--train_batch_size", type=int, default=train_batch_size, help="Per device.")
    train.add_argument("--dataloader_num_workers", type=int, default=0)
    train.add_argument("--num_train_epochs", type=int, default=num_train_epochs, help=epochs_help)
    train.add_argument("--max_train_steps", type=int, default=None, help="Overrides --num_train_epochs.")
    train.add_argument("--gradient_accumulation_steps", type=int, default=1)
    train.add_argument("--gradient_checkpointing", action="store_true", help="Trade compute for memory.")
    train.add_argument("--learning_rate", type=float, default=learning_rate)
    train.add_argument("--scale_lr", action="store_true", help="Scale the lr by batch size, processes, accumulation.")
    train.add_argument("--lr_scheduler", choices=LR_SCHEDULERS, default=lr_scheduler)
    train.add_argument("--lr_warmup_steps", type=int, default=lr_warmup_steps)
    train.add_argument("--adam_beta1", type=float, default=0.9)
    train.add_argument("--adam_beta2", type=float, default=0.999)
    train.add_argument("--adam_weight_decay", type=float, default=1e-2)
    train.add_argument("--adam_epsilon", type=float, default=1e-8)
    train.add_argument("--max_grad_norm", type=float, default=1.0)
    train.add_argument(
        "--mixed_precision", choices=("no", "fp16", "bf16"), default=None, help="Default: accelerate's."
    )
    train.add_argument("--allow_tf32", action="store_true", help="TF32 matmuls on Ampere+ GPUs.")

    logs = parser.add_argument_group("logging and checkpoints")
    report_to_help = ", ".join(f"'{name}'" for name in (*TRACKERS, "all")) + " or 'none'"
    report_to_help += f" ({report_to_note})." if report_to_note else "."
    logs.add_argument("--report_to", default="none", help=report_to_help)
    logs.add_argument("--logging_dir", default="logs", help="Tracker folder, relative to --output_dir.")
    logs.add_argument(
        "--disable_progress_bar", action="store_true", help="No step progress bar (log files, notebooks)."
    )
    logs.add_argument("--tracker_project_name", default=tracker_project_name)
    logs.add_argument("--checkpointing_steps", type=int, default=checkpointing_steps)
    logs.add_argument("--checkpoints_total_limit", type=int, default=None, help="Keep at most this many checkpoints.")
    logs.add_argument("--resume_from_checkpoint", default=None, help="A checkpoint-N folder, or 'latest'.")
    return train


def check_at_least(args: argparse.Namespace, names: Iterable[str], minimum: int) -> None:
    """Raises `ValueError` naming the first option of `names` whose value is below `minimum`."""
    for name in names:
        if getattr(args, name) < minimum:
            raise ValueError(f"`--{name}` must be at least {minimum}, got {getattr(args, name)}.")


def check_training_args(args: argparse.Namespace) -> None:
    """Checks the options of `add_training_options`; raises `ValueError` naming the argument."""
    check_at_least(
        args, ("train_batch_size", "num_train_epochs", "gradient_accumulation_steps", "checkpointing_steps"), 1
    )
    check_at_least(args, ("lr_warmup_steps", "dataloader_num_workers"), 0)
    if args.max_train_steps is not None and args.max_train_steps < 1:
        raise ValueError(f"`--max_train_steps` must be at least 1, got {args.max_train_steps}.")
    if args.checkpoints_total_limit is not None and args.checkpoints_total_limit < 1:
        raise ValueError(f"`--checkpoints_total_limit` must be at least 1, got {args.checkpoints_total_limit}.")
    if not args.learning_rate > 0:
        raise ValueError(f"`--learning_rate` must be positive, got {args.learning_rate}.")
    unknown = sorted(set(tracker_names(args.report_to)) - set(TRACKERS))
    if unknown:
        raise ValueError(f"`--report_to` must name trackers from {tuple(TRACKERS)}, 'all' or 'none', got {unknown}.")


def parse_checked(
    parser: argparse.ArgumentParser,
    check: Callable[[argparse.Namespace], argparse.Namespace],
    input_args: Sequence[str] | None,
) -> argparse.Namespace:
    """`parser.parse_args(input_args)` checked by `check`, whose `ValueError` becomes the usage error (exit 2)."""
    args = parser.parse_args(input_args)
    try:
        return check(args)
    except ValueError as error:
        parser.error(str(error))


# ------------------------------------------------------------------------------------------------ trackers, seeds


def tracker_names(report_to: str) -> list[str]:
    """The tracker names `--report_to` asks for: a comma-separated list, `"all"` (every one of `TRACKERS`) or
    `"none"` (no tracker)."""
    names = [name.strip() for name in str(report_to).split(",") if name.strip()]
    if names in ([], ["none"]):
        return []
    if names == ["all"]:
        return list(TRACKERS)
    return names


def available_trackers(report_to: str) -> tuple[list[str], list[str]]:
    """The requested trackers split into (installed, missing): logging degrades to metrics.jsonl without them."""
    import importlib.util

    installed, missing = [], []
    for name in tracker_names(report_to):
        (installed if importlib.util.find_spec(TRACKERS[name]) is not None else missing).append(name)
    return installed, missing


def derived_seed(*numbers: int) -> int:
    """A seed determined by the integers alone (hashed, so neighbouring inputs give unrelated streams)."""
    return int(np.random.SeedSequence([int(n) for n in numbers]).generate_state(1, dtype=np.uint64)[0] >> 2)


# --------------------------------------------------------------------------------------------------- checkpoints


def checkpoint_folders(output_dir: str | os.PathLike) -> list[Path]:
    """The `checkpoint-N` folders of `output_dir`, oldest (smallest N) first."""
    folder = Path(output_dir)
    if not folder.is_dir():
        return []
    found = [
        path
        for path in folder.iterdir()
        if path.is_dir() and path.name.startswith(CHECKPOINT_PREFIX) and path.name[len(CHECKPOINT_PREFIX) :].isdigit()
    ]
    return sorted(found, key=lambda path: int(path.name[len(CHECKPOINT_PREFIX) :]))


def prune_checkpoints(output_dir: str | os.PathLike, limit: int | None) -> list[Path]:
    """Removes the oldest checkpoints so that one more can be saved within `limit`; returns the removed ones."""
    if limit is None:
        return []
    existing = checkpoint_folders(output_dir)
    removed = existing[: max(0, len(existing) - limit + 1)]
    for path in removed:
        shutil.rmtree(path)
    return removed


def resume_checkpoint(resume_from_checkpoint: str | None, output_dir: str | os.PathLike) -> Path | None:
    """The checkpoint `--resume_from_checkpoint` names: `"latest"` (the newest in `output_dir`, None if there is
    none: a new run), a folder, or a folder name inside `output_dir`."""
    if not resume_from_checkpoint:
        return None
    if resume_from_checkpoint == "latest":
        found = checkpoint_folders(output_dir)
        return found[-1] if found else None
    path = Path(resume_from_checkpoint)
    path = path if path.is_dir() else Path(output_dir) / resume_from_checkpoint
    if not path.is_dir() or not path.name.startswith(CHECKPOINT_PREFIX):
        raise ValueError(f"`--resume_from_checkpoint` {resume_from_checkpoint!r} is not a checkpoint-N folder.")
    return path


@dataclass(frozen=True)
class ResumePoint:
    """Where a run starts: optimizer steps already done, the epoch they end in, and the micro-batches of that epoch
    to skip (all 0 for a new run)."""

    global_step: int = 0
    first_epoch: int = 0
    resume_batches: int = 0


def resume_state(args: argparse.Namespace, accelerator: Any, logger: Any, updates_per_epoch: int) -> ResumePoint:
    """Loads the checkpoint `--resume_from_checkpoint` names into the accelerator (models, optimizer, schedule, RNG
    states) and returns where the run continues; a new run (nothing to resume, or no checkpoint yet for `latest`)
    starts at step 0."""
    output_dir = Path(args.output_dir)
    path = resume_checkpoint(args.resume_from_checkpoint, output_dir)
    if path is None:
        if args.resume_from_checkpoint:
            logger.info(f"No checkpoint in {output_dir}: starting a new run.")
        return ResumePoint()
    logger.info(f"Resuming from {path}")
    accelerator.load_state(str(path))
    global_step = int(path.name[len(CHECKPOINT_PREFIX) :])
    return ResumePoint(
        global_step=global_step,
        first_epoch=global_step // updates_per_epoch,
        resume_batches=(global_step % updates_per_epoch) * args.gradient_accumulation_steps,
    )


def save_checkpoint(args: argparse.Namespace, accelerator: Any, logger: Any, global_step: int) -> Path:
    """Saves accelerate's state as `OUTPUT_DIR/checkpoint-<global_step>`, after removing the oldest checkpoints
    beyond `--checkpoints_total_limit` (main process); every process must call it."""
    output_dir = Path(args.output_dir)
    if accelerator.is_main_process:
        for removed in prune_checkpoints(output_dir, args.checkpoints_total_limit):
            logger.info(f"Removed the old checkpoint {removed}")
    accelerator.wait_for_everyone()
    save_path = output_dir / f"{CHECKPOINT_PREFIX}{global_step}"
    accelerator.save_state(str(save_path))
    logger.info(f"Saved {save_path}")
    return save_path


# -------------------------------------------------------------------------------------------- accelerator, schedule


def setup_accelerator(args: argparse.Namespace, logger_name: str) -> tuple[Any, Any, list[str]]:
    """The `Accelerator` of a training run, its logger and the trackers in use, after the checks every run makes.

    Trackers asked for but not installed are skipped with a warning; the data order depends on (seed, epoch) only, so
    a resumed run sees the same batches; a multi-process launch that set up no distributed training is refused (each
    process would train alone and all would write the same output folder); TF32 and the seed are set.
    """
    from accelerate import Accelerator
    from accelerate.logging import get_logger
    from accelerate.utils import DataLoaderConfiguration, ProjectConfiguration, set_seed

    output_dir = Path(args.output_dir)
    trackers, missing_trackers = available_trackers(args.report_to)
    accelerator = Accelerator(
        gradient_accumulation_steps=args.gradient_accumulation_steps,
        mixed_precision=args.mixed_precision,
        log_with=trackers or None,
        project_config=ProjectConfiguration(
            project_dir=str(output_dir), logging_dir=str(output_dir / args.logging_dir)
        ),
        dataloader_config=DataLoaderConfiguration(use_seedable_sampler=True, data_seed=args.seed),
    )
    logger = get_logger(logger_name, log_level="INFO")
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size > 1 and accelerator.num_processes == 1:
        raise ValueError(
            f"Launched as {world_size} processes, but accelerate set up no distributed training: on CPUs, launch with "
            "`ACCELERATE_USE_CPU=1 accelerate launch --multi_gpu --num_processes N ...`."
        )
    if missing_trackers:
        logger.warning(f"Not installed, so not logging to: {missing_trackers}.")
    if args.allow_tf32 and torch.cuda.is_available():
        torch.backends.cuda.matmul.allow_tf32 = True
    set_seed(args.seed)
    return accelerator, logger, trackers


@dataclass
class TrainingSchedule:
    """The trainable parameters, optimizer, data loader and learning-rate schedule of a run, with its length."""

    parameters: list[torch.nn.Parameter]
    optimizer: torch.optim.Optimizer
    dataloader: torch.utils.data.DataLoader
    lr_scheduler: Any
    updates_per_epoch: int
    max_train_steps: int
    num_epochs: int


def training_schedule(
    args: argparse.Namespace, accelerator: Any, parameters: Any, dataset: Any, what: str
) -> TrainingSchedule:
    """AdamW over the trainable `parameters` (the learning rate scaled by the total batch with `--scale_lr`), a
    shuffled loader of full batches, and the `--lr_scheduler` schedule, as diffusers' training examples set them up.

    Raises:
        ValueError: `dataset` (named `what` in the message) gives no full batch per process.
    """
    from diffusers.optimization import get_scheduler

    learning_rate = args.learning_rate
    if args.scale_lr:
        learning_rate *= args.gradient_accumulation_steps * args.train_batch_size * accelerator.num_processes
    trainable = [parameter for parameter in parameters if parameter.requires_grad]
    optimizer = torch.optim.AdamW(
        trainable,
        lr=learning_rate,
        betas=(args.adam_beta1, args.adam_beta2),
        weight_decay=args.adam_weight_decay,
        eps=args.adam_epsilon,
    )
    dataloader = torch.utils.data.DataLoader(
        dataset,
        batch_size=args.train_batch_size,
        shuffle=True,
        num_workers=args.dataloader_num_workers,
        drop_last=True,
    )
    batches_per_process = math.ceil(len(dataloader) / accelerator.num_processes)
    updates_per_epoch = math.ceil(batches_per_process / args.gradient_accumulation_steps)
    if updates_per_epoch < 1:
        raise ValueError(
            f"The {what} ({len(dataset)} items) give no full batch of `--train_batch_size` "
            f"{args.train_batch_size} per process."
        )
    max_train_steps = args.max_train_steps or args.num_train_epochs * updates_per_epoch
    lr_scheduler = get_scheduler(
        args.lr_scheduler,
        optimizer=optimizer,
        num_warmup_steps=args.lr_warmup_steps * accelerator.num_processes,
        num_training_steps=max_train_steps * accelerator.num_processes,
    )
    num_epochs = math.ceil(max_train_steps / updates_per_epoch)
    return TrainingSchedule(
        trainable, optimizer, dataloader, lr_scheduler, updates_per_epoch, max_train_steps, num_epochs
    )


def prepare_training(
    args: argparse.Namespace,
    accelerator: Any,
    model: torch.nn.Module,
    schedule: TrainingSchedule,
    trackers: Sequence[str],
) -> tuple[Any, TrainingSchedule]:
    """`accelerator.prepare` of the model and the schedule's optimizer, loader and lr schedule, and the `trackers`
    started (main process) with the run's plain-valued options as their config; returns the wrapped model and a
    schedule holding the wrapped objects."""
    model, optimizer, dataloader, lr_scheduler = accelerator.prepare(
        model, schedule.optimizer, schedule.dataloader, schedule.lr_scheduler
    )
    prepared = dataclasses.replace(schedule, optimizer=optimizer, dataloader=dataloader, lr_scheduler=lr_scheduler)
    if accelerator.is_main_process and trackers:
        config = {key: value for key, value in vars(args).items() if isinstance(value, (int, float, str, bool))}
        accelerator.init_trackers(args.tracker_project_name, config=config)
    return model, prepared


# ---------------------------------------------------------------------------------------------------------- loop


@dataclass(frozen=True)
class TrainingStep:
    """One optimizer step of `run_training_loop`: its number, the loss averaged over processes, this process's loss,
    and the record logged to the trackers (`loss`, `lr`, `loss/<term>` per loss term)."""

    global_step: int
    loss: float
    local_loss: float
    record: dict[str, float]


def run_training_loop(
    args: argparse.Namespace,
    accelerator: Any,
    logger: Any,
    model: torch.nn.Module,
    schedule: TrainingSchedule,
    dataset: Any,
    start: ResumePoint,
    *,
    compute_loss: Callable[[Any, torch.Generator], tuple[torch.Tensor, dict[str, torch.Tensor]]],
    on_step: Callable[[TrainingStep], None],
    validate: Callable[[int], None],
) -> int:
    """Trains from `start` to `schedule.max_train_steps` optimizer steps, as diffusers' training examples do; returns
    the steps done in all (those before a resume included).

    Every epoch sets `dataset.seed` from (`--seed`, epoch) (fresh crops and augmentations), the first one skips the
    micro-batches the resumed run had done. Per micro-batch, `compute_loss(batch, generator)` returns the loss and its
    detached terms, `generator` being seeded by (`--seed`, micro-batch, process) alone; the loss is back-propagated
    under gradient accumulation, gradients clipped to `--max_grad_norm` (0: not clipped), and the optimizer and lr
    schedule stepped. After each optimizer step: the record is logged to the trackers and passed to `on_step`, a
    checkpoint saved every `--checkpointing_steps`, and `validate(step)` called every `--validation_steps` (0: never
    here) before the last step.

    Args:
        model: The prepared model whose gradients accumulate (`prepare_training`).
        schedule: The prepared schedule (`prepare_training`).
        dataset: The training dataset of `schedule.dataloader` (it has a `seed` attribute).
        start: Where the run continues (`resume_state`).
    """
    from tqdm.auto import tqdm

    global_step = start.global_step
    progress = tqdm(
        range(schedule.max_train_steps),
        initial=global_step,
        desc="Steps",
        disable=args.disable_progress_bar or not accelerator.is_local_main_process,
    )
    micro_step = global_step * args.gradient_accumulation_steps
    for epoch in range(start.first_epoch, schedule.num_epochs):
        dataset.seed = derived_seed(args.seed, epoch)
        schedule.dataloader.set_epoch(epoch)
        batches = schedule.dataloader
        if epoch == start.first_epoch and start.resume_batches:
            batches = accelerator.skip_first_batches(schedule.dataloader, start.resume_batches)
        for batch in batches:
            generator = torch.Generator().manual_seed(derived_seed(args.seed, micro_step, accelerator.process_index))
            micro_step += 1
            with accelerator.accumulate(model):
                loss, terms = compute_loss(batch, generator)
                accelerator.backward(loss)
                if accelerator.sync_gradients and args.max_grad_norm > 0:
                    accelerator.clip_grad_norm_(schedule.parameters, args.max_grad_norm)
                schedule.optimizer.step()
                schedule.lr_scheduler.step()
                schedule.optimizer.zero_grad(set_to_none=True)

            if accelerator.sync_gradients:
                global_step += 1
                progress.update(1)
                mean_loss = accelerator.gather(loss.detach().reshape(1)).mean().item()
                record = {"loss": mean_loss, "lr": schedule.lr_scheduler.get_last_lr()[0]}
                record.update({f"loss/{name}": value.item() for name, value in terms.items()})
                accelerator.log(record, step=global_step)
                on_step(TrainingStep(global_step, mean_loss, loss.item(), record))
                progress.set_postfix(loss=f"{mean_loss:.4f}")
                if global_step % args.checkpointing_steps == 0:
                    save_checkpoint(args, accelerator, logger, global_step)
                if (
                    args.validation_steps
                    and global_step % args.validation_steps == 0
                    and global_step < schedule.max_train_steps
                ):
                    validate(global_step)
            if global_step >= schedule.max_train_steps:
                break
        if global_step >= schedule.max_train_steps:
            break
    progress.close()
    return global_step
