"""Training the Chord estimator (paper section 4.2) with accelerate, in the layout of diffusers' training examples.

Two phases, one per run:

- `--phase pretrain` (optional): v-prediction diffusion training of every chain step (paper eq. 2 with the noisy
  target latent through the `noise` input convolution), conditioned on the chain's intermediate images computed
  from the ground truth.
- `--phase single_step` (the main phase): t = T, no noise input, every prediction decoded to image space, the
  chain run exactly as `ChordPipeline` runs it (approximate irradiance, estimated light, roughness/metalness grid
  search), and the image-space loss of paper eq. 9; each term has its own weight, 0 switching it off.

The model starts from Stable Diffusion 2.1 (`--pretrained_model_name_or_path`, the LEGO parts copied from the base
blocks), from a Chord checkpoint (`--chord_checkpoint`: a `ChordPipeline` folder, a `checkpoint-N` of a previous run,
or the official `chord_v1.safetensors`), or from random weights (`--model_config tiny` or a JSON of configs).

Data: procedural materials generated on the fly (`--train_data procedural`) or a folder of materials in the MatSynth
layout, cropped to `--resolution` (512 in the paper) with random rotations and mirror images, rendered under a random
directional light. Validation runs the real `ChordPipeline` on held-out materials through `run_benchmark` and logs the
paper's metrics (PSNR per map, normal angular error, relit PSNR).

    accelerate launch -m chord_pipeline.training.train_chord \\
        --pretrained_model_name_or_path <SD 2.1-base diffusers folder or hub id> \\
        --train_data /data/matsynth --resolution 512 --output_dir chord-single-step
    chord train --model_config tiny --resolution 32 --max_train_steps 200 --output_dir tiny-chord   # CPU smoke run

Checkpoints `OUTPUT_DIR/checkpoint-N` (every `--checkpointing_steps`, at most `--checkpoints_total_limit` kept) are
`ChordPipeline.save_pretrained` folders plus accelerate's optimizer, scheduler and RNG state; `--resume_from_checkpoint
latest` continues a run where it stopped. The final pipeline is saved in `OUTPUT_DIR`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["TrainingResult", "main", "parse_args"]

PHASES: tuple[str, ...] = ("single_step", "pretrain")
TRACKERS: dict[str, str] = {"tensorboard": "tensorboard", "wandb": "wandb"}
CHECKPOINT_PREFIX = "checkpoint-"
METRICS_FILE = "metrics.jsonl"
LR_SCHEDULERS: tuple[str, ...] = (
    "linear",
    "cosine",
    "cosine_with_restarts",
    "polynomial",
    "constant",
    "constant_with_warmup",
)
# The maps whose validation PSNR is averaged into `val/mean_psnr` (height follows from the normal).
VALIDATION_MAPS: tuple[str, ...] = ("basecolor", "normal", "roughness", "metalness")


def build_parser() -> argparse.ArgumentParser:
    from ..evaluation.benchmark import LIGHTINGS, TEST_SEEDS
    from ..pipelines.chord.pipeline_chord import GRID_SEARCH_VIEWS, PADDING_MODES
    from .losses import PAPER_PERCEPTUAL_WEIGHT, PAPER_RENDER_LIGHTS

    parser = argparse.ArgumentParser(
        prog="chord train",
        description="Train the Chord estimator (pre-training or single-step phase) with accelerate.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    init = parser.add_argument_group("initialisation (exactly one)")
    init.add_argument(
        "--pretrained_model_name_or_path",
        default=None,
        help="Stable Diffusion 2.x in the diffusers layout (hub id or folder) to initialise from, e.g. SD 2.1-base.",
    )
    init.add_argument("--revision", default=None, help="Revision of --pretrained_model_name_or_path.")
    init.add_argument("--variant", default=None, help="Weight variant of --pretrained_model_name_or_path (fp16).")
    init.add_argument(
        "--chord_checkpoint",
        default=None,
        help="Fine-tune a Chord model: a ChordPipeline folder (or checkpoint-N), or an official-layout .safetensors "
        "file / hub reference.",
    )
    init.add_argument("--base_config", default=None, help="Config folder for an official-layout --chord_checkpoint.")
    init.add_argument(
        "--model_config",
        default=None,
        help='Random initialisation: \'tiny\' or a JSON file {"unet": ..., "vae": ...}.',
    )

    phase = parser.add_argument_group("phase and chain")
    phase.add_argument("--phase", choices=PHASES, default="single_step", help="Training phase (paper section 4.2).")
    phase.add_argument("--padding", choices=PADDING_MODES, default="seamless", help="Convolution padding (pipeline).")
    phase.add_argument("--grid_search_view", choices=GRID_SEARCH_VIEWS, default="perspective")
    phase.add_argument(
        "--chain_gradients",
        action="store_true",
        help="Back-propagate later steps' losses into earlier steps through the encoded conditioning images.",
    )

    loss = parser.add_argument_group("single-step loss (paper eq. 9; 0 switches a term off)")
    loss.add_argument("--pixel_weight", type=float, default=1.0, help="L1 on basecolor, roughness, metalness.")
    loss.add_argument("--normal_weight", type=float, default=1.0, help="1 - cosine on normals.")
    loss.add_argument("--perceptual_weight", type=float, default=PAPER_PERCEPTUAL_WEIGHT, help="VGG-16 on the maps.")
    loss.add_argument("--render_weight", type=float, default=1.0, help="L1 on renderings.")
    loss.add_argument(
        "--render_perceptual_weight", type=float, default=PAPER_PERCEPTUAL_WEIGHT, help="VGG-16 on renderings."
    )
    loss.add_argument("--num_render_lights", type=int, default=PAPER_RENDER_LIGHTS, help="Random lights per step.")
    loss.add_argument(
        "--vgg16_weights",
        default=None,
        help="Safetensors file of torchvision's VGG-16 (default: $CHORD_VGG16_WEIGHTS, else timm/vgg16.tv_in1k).",
    )

    data = parser.add_argument_group("data")
    data.add_argument("--train_data", default="procedural", help="'procedural' or a folder of material folders.")
    data.add_argument("--resolution", type=int, default=512, help="Training crop size (paper: 512).")
    data.add_argument("--num_procedural_materials", type=int, default=10000, help="Procedural items per epoch.")
    data.add_argument("--procedural_families", nargs="+", default=None, help="Procedural families (default: all).")
    data.add_argument(
        "--procedural_render_size", type=int, default=None, help="Size procedural materials are made at before crops."
    )
    data.add_argument("--material_scale", type=float, default=None, help="Resize factor for folder materials.")
    data.add_argument("--wrap_crops", action="store_true", help="Wrap-around crops (tileable folder materials).")
    data.add_argument("--no_augment", action="store_true", help="Centre crops, no rotations or mirror images.")
    data.add_argument("--dataloader_num_workers", type=int, default=0)

    val = parser.add_argument_group("validation (the real ChordPipeline, paper metrics)")
    val.add_argument("--validation_data", default="procedural", help="'procedural' (held-out seeds) or a folder.")
    val.add_argument("--validation_resolution", type=int, default=256)
    val.add_argument("--validation_seeds", type=int, nargs="+", default=list(TEST_SEEDS))
    val.add_argument("--validation_families", nargs="+", default=None, help="Procedural families (default: all).")
    val.add_argument("--num_validation_materials", type=int, default=8, help="At most this many materials.")
    val.add_argument("--validation_lighting", choices=LIGHTINGS, default="chord")
    val.add_argument("--validation_steps", type=int, default=500, help="Validate every N steps (0: start/end only).")
    val.add_argument("--skip_initial_validation", action="store_true", help="No validation before the first step.")

    train = parser.add_argument_group("optimisation")
    train.add_argument("--output_dir", default="chord-estimator")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--train_batch_size", type=int, default=4, help="Per device.")
    train.add_argument("--num_train_epochs", type=int, default=20, help="Paper: 20 single-step, 5 pre-training.")
    train.add_argument("--max_train_steps", type=int, default=None, help="Overrides --num_train_epochs.")
    train.add_argument("--gradient_accumulation_steps", type=int, default=1)
    train.add_argument("--gradient_checkpointing", action="store_true", help="Trade compute for memory.")
    train.add_argument("--learning_rate", type=float, default=3e-5)
    train.add_argument("--scale_lr", action="store_true", help="Scale the lr by batch size, processes, accumulation.")
    train.add_argument("--lr_scheduler", choices=LR_SCHEDULERS, default="constant_with_warmup")
    train.add_argument("--lr_warmup_steps", type=int, default=500)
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
    logs.add_argument(
        "--report_to",
        default="none",
        help="'tensorboard', 'wandb', 'all' or 'none' (metrics.jsonl is always written).",
    )
    logs.add_argument("--logging_dir", default="logs", help="Tracker folder, relative to --output_dir.")
    logs.add_argument(
        "--disable_progress_bar", action="store_true", help="No step progress bar (log files, notebooks)."
    )
    logs.add_argument("--tracker_project_name", default="chord-estimator")
    logs.add_argument("--checkpointing_steps", type=int, default=1000)
    logs.add_argument("--checkpoints_total_limit", type=int, default=None, help="Keep at most this many checkpoints.")
    logs.add_argument("--resume_from_checkpoint", default=None, help="A checkpoint-N folder, or 'latest'.")
    return parser


def check_args(args: argparse.Namespace) -> argparse.Namespace:
    """Validates the arguments together; raises `ValueError` naming the argument."""
    sources = [
        name for name in ("pretrained_model_name_or_path", "chord_checkpoint", "model_config") if getattr(args, name)
    ]
    if len(sources) != 1:
        raise ValueError(
            "Give exactly one of `--pretrained_model_name_or_path` (SD 2.1), `--chord_checkpoint` (fine-tune) or "
            f"`--model_config` (random), got {['--' + name for name in sources] or 'none'}."
        )
    positive = (
        "resolution",
        "num_procedural_materials",
        "validation_resolution",
        "num_validation_materials",
        "train_batch_size",
        "num_train_epochs",
        "gradient_accumulation_steps",
        "checkpointing_steps",
        "num_render_lights",
    )
    for name in positive:
        if getattr(args, name) < 1:
            raise ValueError(f"`--{name}` must be at least 1, got {getattr(args, name)}.")
    for name in ("validation_steps", "lr_warmup_steps", "dataloader_num_workers"):
        if getattr(args, name) < 0:
            raise ValueError(f"`--{name}` must be at least 0, got {getattr(args, name)}.")
    if args.max_train_steps is not None and args.max_train_steps < 1:
        raise ValueError(f"`--max_train_steps` must be at least 1, got {args.max_train_steps}.")
    if args.checkpoints_total_limit is not None and args.checkpoints_total_limit < 1:
        raise ValueError(f"`--checkpoints_total_limit` must be at least 1, got {args.checkpoints_total_limit}.")
    if not args.learning_rate > 0:
        raise ValueError(f"`--learning_rate` must be positive, got {args.learning_rate}.")
    for name in ("train_data", "validation_data"):
        value = getattr(args, name)
        if value != "procedural" and not Path(value).is_dir():
            raise ValueError(f"`--{name}` must be 'procedural' or an existing folder, got {value!r}.")
    unknown = sorted(set(_tracker_names(args.report_to)) - set(TRACKERS))
    if unknown:
        raise ValueError(f"`--report_to` must name trackers from {tuple(TRACKERS)}, 'all' or 'none', got {unknown}.")
    loss_weights(args)  # checks the weights
    return args


def parse_args(input_args: Sequence[str] | None = None) -> argparse.Namespace:
    """The training options (`chord train --help`); `input_args` defaults to the command line."""
    parser = build_parser()
    args = parser.parse_args(input_args)
    try:
        return check_args(args)
    except ValueError as error:
        parser.error(str(error))


def loss_weights(args: argparse.Namespace):
    from .losses import LossWeights

    return LossWeights(
        pixel=args.pixel_weight,
        normal=args.normal_weight,
        perceptual=args.perceptual_weight,
        render=args.render_weight,
        render_perceptual=args.render_perceptual_weight,
        num_render_lights=args.num_render_lights,
    )


# ---------------------------------------------------------------------------------------------------------- helpers


def _tracker_names(report_to: str) -> list[str]:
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
    for name in _tracker_names(report_to):
        (installed if importlib.util.find_spec(TRACKERS[name]) is not None else missing).append(name)
    return installed, missing


def derived_seed(*numbers: int) -> int:
    """A seed determined by the integers alone (hashed, so neighbouring inputs give unrelated streams)."""
    return int(np.random.SeedSequence([int(n) for n in numbers]).generate_state(1, dtype=np.uint64)[0] >> 2)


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


def build_components(args: argparse.Namespace):
    """(unet, vae, scheduler) from the initialisation the arguments name."""
    from .initialization import (
        ModelLoadError,
        load_chord_components,
        load_stable_diffusion_components,
        random_components,
    )

    if args.model_config:
        return random_components(args.model_config, seed=args.seed)
    source = args.pretrained_model_name_or_path or args.chord_checkpoint
    try:
        if args.pretrained_model_name_or_path:
            return load_stable_diffusion_components(source, args.revision, args.variant)
        return load_chord_components(source, args.base_config)
    except OSError as error:  # missing files or repositories, no network: what diffusers and the hub raise
        raise ModelLoadError(f"Could not load the model to start from, {source!r}: {error}") from error


def build_train_dataset(args: argparse.Namespace) -> torch.utils.data.Dataset:
    from ..data import MaterialFolderDataset, ProceduralMaterialDataset

    if args.train_data == "procedural":
        return ProceduralMaterialDataset(
            args.num_procedural_materials,
            size=args.resolution,
            seed=args.seed,
            families=args.procedural_families,
            augment=not args.no_augment,
            render_size=args.procedural_render_size,
        )
    return MaterialFolderDataset(
        args.train_data,
        size=args.resolution,
        seed=args.seed,
        augment=not args.no_augment,
        scale=args.material_scale,
        wrap=args.wrap_crops,
    )


def build_validation_materials(args: argparse.Namespace) -> list:
    """`(name, Material)` pairs at `--validation_resolution`: the held-out procedural test set, or the first
    materials of a folder (resized so the shorter side fits, centre-cropped)."""
    from ..data import MaterialFolderDataset
    from ..data.augment import random_crop, resize
    from ..evaluation.benchmark import procedural_test_set

    size = args.validation_resolution
    if args.validation_data == "procedural":
        materials = procedural_test_set(size=size, seeds=args.validation_seeds, families=args.validation_families)
        # Spread the kept materials over the families (the test set lists each family's seeds together).
        step = max(1, len(materials) // args.num_validation_materials)
        return materials[::step][: args.num_validation_materials]
    dataset = MaterialFolderDataset(args.validation_data, size=size, augment=False)
    materials = []
    for index in range(min(len(dataset), args.num_validation_materials)):
        material = dataset.load_material(index)
        height, width = material.size
        scale = size / min(height, width)
        material = resize(material, (max(size, round(height * scale)), max(size, round(width * scale))))
        materials.append((dataset.folders[index].name, random_crop(material, size, center=True)))
    return materials


def validate(pipeline, materials: list, lighting: str) -> dict[str, float]:
    """Runs the pipeline on the validation materials (`run_benchmark`) and returns `val/<metric>` numbers, with
    `val/mean_psnr` the mean PSNR of basecolor, normal, roughness and metalness."""
    from ..evaluation.benchmark import run_benchmark

    def estimate(image: torch.Tensor, **kwargs: Any):
        return pipeline(image, processing_resolution=0, output_type="pt", **kwargs)

    was_training = pipeline.unet.training
    pipeline.unet.eval()
    try:
        results = run_benchmark({"chord": estimate}, materials, lighting=lighting, lpips=False)
    finally:
        pipeline.unet.train(was_training)
    if results.failed:
        raise RuntimeError(f"Validation failed: {results.failed}")
    metrics = {f"val/{key}": value for key, value in results.methods["chord"].items() if isinstance(value, float)}
    metrics["val/mean_psnr"] = float(np.mean([metrics[f"val/{name}/psnr"] for name in VALIDATION_MAPS]))
    return metrics


def pretraining_noise(
    latent_shape: tuple[int, ...], num_train_timesteps: int, generator: torch.Generator
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """Per chain target: standard normal noise of `latent_shape` and uniform timesteps in [0, T), one per item."""
    from ..models.configs import CHAIN_STEPS

    noise = {target: torch.randn(latent_shape, generator=generator) for target, _ in CHAIN_STEPS}
    timesteps = {
        target: torch.randint(0, num_train_timesteps, (latent_shape[0],), generator=generator)
        for target, _ in CHAIN_STEPS
    }
    return noise, timesteps


@dataclass
class TrainingResult:
    """What `main` returns (diffusers' example scripts return nothing; this makes runs testable).

    Attributes:
        global_step: Optimizer steps done (including those before a resume).
        losses: `(step, loss)` per optimizer step of this run, the loss averaged over processes.
        local_losses: The same, for this process's batches only.
        validation: `(step, metrics)` per validation (main process only; step 0 is the initialisation).
        output_dir: Where the final pipeline and the checkpoints are.
        process_index: This process's rank.
        unet: The trained UNet (unwrapped).
    """

    global_step: int
    losses: list[tuple[int, float]] = field(default_factory=list)
    local_losses: list[tuple[int, float]] = field(default_factory=list)
    validation: list[tuple[int, dict[str, float]]] = field(default_factory=list)
    output_dir: str = ""
    process_index: int = 0
    unet: Any = None


class _MetricsLog:
    """Appends JSON lines to OUTPUT_DIR/metrics.jsonl (main process), whatever trackers are installed."""

    def __init__(self, path: Path, enabled: bool) -> None:
        self.path, self.enabled = path, enabled

    def write(self, record: dict[str, Any]) -> None:
        if self.enabled:
            with open(self.path, "a", encoding="utf-8") as handle:
                handle.write(json.dumps(record) + "\n")


# ------------------------------------------------------------------------------------------------------------- main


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


def main(args: argparse.Namespace) -> TrainingResult:
    """Trains the estimator as `args` say (see `parse_args`)."""
    from tqdm.auto import tqdm

    from ..models.lego_unet import LegoUNet2DConditionModel
    from ..pipelines.chord.pipeline_chord import ChordPipeline
    from .chain import NOISE_INPUT, DiffusionPretraining, SingleStepChain, chain_maps
    from .losses import LOSS_MAPS, random_loss_lights, single_step_loss, v_prediction_loss
    from .perceptual import PerceptualLoss, load_vgg16_features

    check_args(args)
    output_dir = Path(args.output_dir)
    accelerator, logger, trackers = setup_accelerator(args, __name__)
    if accelerator.is_main_process:
        output_dir.mkdir(parents=True, exist_ok=True)
    metrics_log = _MetricsLog(output_dir / METRICS_FILE, accelerator.is_main_process)

    # 1. The perceptual network first: a run that cannot have it stops before loading anything large.
    weights = loss_weights(args)
    perceptual = None
    if args.phase == "single_step" and weights.needs_perceptual:
        perceptual = PerceptualLoss(load_vgg16_features(args.vgg16_weights)).to(accelerator.device)

    # 2. Models. The pipeline shares the modules: it sets their padding and runs validation and saving.
    unet, vae, scheduler = build_components(args)
    vae.requires_grad_(False)
    unet.train()
    if args.phase == "single_step":
        unet.conv_ins[NOISE_INPUT].requires_grad_(False)  # used by diffusion pre-training only
    pipeline = ChordPipeline(unet=unet, vae=vae, scheduler=scheduler, padding=args.padding)
    pipeline.set_progress_bar_config(disable=True)
    if args.gradient_checkpointing:
        unet.enable_gradient_checkpointing()
        vae.enable_gradient_checkpointing()  # the decoder is differentiated through in the single-step phase
    if args.phase == "single_step":
        model = SingleStepChain(unet, vae, scheduler, args.grid_search_view, args.chain_gradients)
    else:
        model = DiffusionPretraining(unet, vae, scheduler, args.grid_search_view)

    # 3. Checkpoints are ChordPipeline folders (loadable with ChordPipeline.from_pretrained) plus accelerate's state.
    def save_model_hook(models, model_weights, folder):
        if accelerator.is_main_process:
            pipeline.save_pretrained(folder)
            for _ in models:
                model_weights.pop()

    def load_model_hook(models, folder):
        for _ in range(len(models)):
            trained = accelerator.unwrap_model(models.pop())
            loaded = LegoUNet2DConditionModel.from_pretrained(folder, subfolder="unet")
            trained.unet.load_state_dict(loaded.state_dict())
            del loaded

    accelerator.register_save_state_pre_hook(save_model_hook)
    accelerator.register_load_state_pre_hook(load_model_hook)

    # 4. Optimizer, data, schedule.
    train_dataset = build_train_dataset(args)
    schedule = training_schedule(args, accelerator, unet.parameters(), train_dataset, "training data")
    optimizer, train_dataloader, lr_scheduler = schedule.optimizer, schedule.dataloader, schedule.lr_scheduler
    updates_per_epoch, max_train_steps = schedule.updates_per_epoch, schedule.max_train_steps
    num_epochs, trainable = schedule.num_epochs, schedule.parameters
    model, optimizer, train_dataloader, lr_scheduler = accelerator.prepare(
        model, optimizer, train_dataloader, lr_scheduler
    )
    # The frozen VAE keeps its float32 weights (84 M parameters): under mixed precision accelerate's autocast runs its
    # convolutions in the low precision anyway, and checkpoints then hold the VAE exactly as it was loaded.
    validation_materials = build_validation_materials(args) if accelerator.is_main_process else []

    if accelerator.is_main_process and trackers:
        config = {key: value for key, value in vars(args).items() if isinstance(value, (int, float, str, bool))}
        accelerator.init_trackers(args.tracker_project_name, config=config)

    total_batch_size = args.train_batch_size * accelerator.num_processes * args.gradient_accumulation_steps
    logger.info("***** Running training *****")
    logger.info(f"  Phase = {args.phase}, training items = {len(train_dataset)}, epochs = {num_epochs}")
    logger.info(
        f"  Batch size per device = {args.train_batch_size}, total (parallel, accumulated) = {total_batch_size}"
    )
    logger.info(f"  Optimization steps = {max_train_steps}, loss weights = {dataclasses.asdict(weights)}")

    # 5. Resume.
    global_step, first_epoch, resume_batches = 0, 0, 0
    path = resume_checkpoint(args.resume_from_checkpoint, output_dir)
    if args.resume_from_checkpoint and path is None:
        logger.info(f"No checkpoint in {output_dir}: starting a new run.")
    if path is not None:
        logger.info(f"Resuming from {path}")
        accelerator.load_state(str(path))
        global_step = int(path.name[len(CHECKPOINT_PREFIX) :])
        first_epoch = global_step // updates_per_epoch
        resume_batches = (global_step % updates_per_epoch) * args.gradient_accumulation_steps

    result = TrainingResult(
        global_step=global_step, output_dir=str(output_dir), process_index=accelerator.process_index
    )

    def run_validation(step: int) -> None:
        if accelerator.is_main_process:
            metrics = validate(pipeline, validation_materials, args.validation_lighting)
            result.validation.append((step, metrics))
            accelerator.log(metrics, step=step)
            metrics_log.write({"step": step, **metrics})
            logger.info(f"Validation at step {step}: mean map PSNR {metrics['val/mean_psnr']:.2f} dB")

    if global_step == 0 and not args.skip_initial_validation:
        run_validation(0)

    # 6. The loop.
    progress = tqdm(
        range(max_train_steps),
        initial=global_step,
        desc="Steps",
        disable=args.disable_progress_bar or not accelerator.is_local_main_process,
    )
    latent_scale = 2 ** (len(vae.config.block_out_channels) - 1)
    started = time.perf_counter()
    micro_step = global_step * args.gradient_accumulation_steps
    for epoch in range(first_epoch, num_epochs):
        # Fresh crops, rotations and lights (and procedural materials) every epoch, determined by (seed, epoch).
        train_dataset.seed = derived_seed(args.seed, epoch)
        train_dataloader.set_epoch(epoch)
        batches = train_dataloader
        if epoch == first_epoch and resume_batches:
            batches = accelerator.skip_first_batches(train_dataloader, resume_batches)
        for batch in batches:
            generator = torch.Generator().manual_seed(derived_seed(args.seed, micro_step, accelerator.process_index))
            micro_step += 1
            with accelerator.accumulate(model):
                image = batch["image"]
                truth = {name: batch[name] for name in LOSS_MAPS}
                if args.phase == "single_step":
                    prediction = chain_maps(model(image))
                    lights = random_loss_lights(weights.num_render_lights, generator) if weights.needs_render else None
                    loss, terms = single_step_loss(prediction, truth, weights, lights, perceptual)
                else:
                    latent_shape = (image.shape[0], 4, image.shape[2] // latent_scale, image.shape[3] // latent_scale)
                    noise, timesteps = pretraining_noise(latent_shape, scheduler.config.num_train_timesteps, generator)
                    outputs = model(image, truth, noise, timesteps)
                    terms = {f"v_{target}": v_prediction_loss(*pair) for target, pair in outputs.items()}
                    loss = sum(terms.values())
                    terms = {name: value.detach() for name, value in terms.items()}
                accelerator.backward(loss)
                if accelerator.sync_gradients and args.max_grad_norm > 0:
                    accelerator.clip_grad_norm_(trainable, args.max_grad_norm)
                optimizer.step()
                lr_scheduler.step()
                optimizer.zero_grad(set_to_none=True)

            if accelerator.sync_gradients:
                global_step += 1
                progress.update(1)
                mean_loss = accelerator.gather(loss.detach().reshape(1)).mean().item()
                result.losses.append((global_step, mean_loss))
                result.local_losses.append((global_step, loss.item()))
                record = {"loss": mean_loss, "lr": lr_scheduler.get_last_lr()[0]}
                record.update({f"loss/{name}": value.item() for name, value in terms.items()})
                accelerator.log(record, step=global_step)
                metrics_log.write({"step": global_step, **record})
                progress.set_postfix(loss=f"{mean_loss:.4f}")

                if global_step % args.checkpointing_steps == 0:
                    if accelerator.is_main_process:
                        for removed in prune_checkpoints(output_dir, args.checkpoints_total_limit):
                            logger.info(f"Removed the old checkpoint {removed}")
                    accelerator.wait_for_everyone()
                    save_path = output_dir / f"{CHECKPOINT_PREFIX}{global_step}"
                    accelerator.save_state(str(save_path))
                    logger.info(f"Saved {save_path}")
                if (
                    args.validation_steps
                    and global_step % args.validation_steps == 0
                    and global_step < max_train_steps
                ):
                    run_validation(global_step)
            if global_step >= max_train_steps:
                break
        if global_step >= max_train_steps:
            break
    progress.close()
    elapsed = time.perf_counter() - started

    # 7. The final pipeline and its validation.
    accelerator.wait_for_everyone()
    if accelerator.is_main_process:
        pipeline.save_pretrained(output_dir)
        steps_done = len(result.losses)
        if steps_done:
            logger.info(f"{steps_done} steps in {elapsed:.1f} s ({elapsed / steps_done:.3f} s/step)")
    run_validation(global_step)
    accelerator.end_training()
    result.global_step = global_step
    result.unet = accelerator.unwrap_model(model).unet
    return result


if __name__ == "__main__":
    main(parse_args())
