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
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .common import (
    CHECKPOINT_PREFIX,
    LR_SCHEDULERS,
    TRACKERS,
    TrainingSchedule,
    TrainingStep,
    add_training_options,
    available_trackers,
    check_at_least,
    check_training_args,
    checkpoint_folders,
    derived_seed,
    parse_checked,
    prepare_training,
    prune_checkpoints,
    resume_checkpoint,
    resume_state,
    run_training_loop,
    setup_accelerator,
    training_parser,
    training_schedule,
)

__all__ = ["TrainingResult", "main", "parse_args"]
# Shared with the texture LoRA script since issue 11: defined in `common`, still importable from here.
__all__ += ["CHECKPOINT_PREFIX", "LR_SCHEDULERS", "TRACKERS", "TrainingSchedule", "available_trackers", "derived_seed"]
__all__ += ["checkpoint_folders", "prune_checkpoints", "resume_checkpoint", "setup_accelerator", "training_schedule"]

PHASES: tuple[str, ...] = ("single_step", "pretrain")
METRICS_FILE = "metrics.jsonl"
# The maps whose validation PSNR is averaged into `val/mean_psnr` (height follows from the normal).
VALIDATION_MAPS: tuple[str, ...] = ("basecolor", "normal", "roughness", "metalness")


def build_parser() -> argparse.ArgumentParser:
    from ..evaluation.benchmark import LIGHTINGS, TEST_SEEDS
    from ..pipelines.chord.estimation import GRID_SEARCH_VIEWS, PADDING_MODES
    from .losses import PAPER_PERCEPTUAL_WEIGHT, PAPER_RENDER_LIGHTS

    parser = training_parser(
        "chord train", "Train the Chord estimator (pre-training or single-step phase) with accelerate."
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

    val = parser.add_argument_group("validation (the real ChordPipeline, paper metrics)")
    val.add_argument("--validation_data", default="procedural", help="'procedural' (held-out seeds) or a folder.")
    val.add_argument("--validation_resolution", type=int, default=256)
    val.add_argument("--validation_seeds", type=int, nargs="+", default=list(TEST_SEEDS))
    val.add_argument("--validation_families", nargs="+", default=None, help="Procedural families (default: all).")
    val.add_argument("--num_validation_materials", type=int, default=8, help="At most this many materials.")
    val.add_argument("--validation_lighting", choices=LIGHTINGS, default="chord")
    val.add_argument("--validation_steps", type=int, default=500, help="Validate every N steps (0: start/end only).")
    val.add_argument("--skip_initial_validation", action="store_true", help="No validation before the first step.")

    add_training_options(
        parser,
        output_dir="chord-estimator",
        tracker_project_name="chord-estimator",
        train_batch_size=4,
        num_train_epochs=20,
        learning_rate=3e-5,
        lr_scheduler="constant_with_warmup",
        lr_warmup_steps=500,
        checkpointing_steps=1000,
        epochs_help="Paper: 20 single-step, 5 pre-training.",
        report_to_note="metrics.jsonl is always written",
    )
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
        "num_render_lights",
    )
    check_at_least(args, positive, 1)
    check_at_least(args, ("validation_steps",), 0)
    check_training_args(args)
    for name in ("train_data", "validation_data"):
        value = getattr(args, name)
        if value != "procedural" and not Path(value).is_dir():
            raise ValueError(f"`--{name}` must be 'procedural' or an existing folder, got {value!r}.")
    loss_weights(args)  # checks the weights
    return args


def parse_args(input_args: Sequence[str] | None = None) -> argparse.Namespace:
    """The training options (`chord train --help`); `input_args` defaults to the command line."""
    return parse_checked(build_parser(), check_args, input_args)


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


def main(args: argparse.Namespace) -> TrainingResult:
    """Trains the estimator as `args` say (see `parse_args`)."""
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
    model, schedule = prepare_training(args, accelerator, model, schedule, trackers)
    # The frozen VAE keeps its float32 weights (84 M parameters): under mixed precision accelerate's autocast runs its
    # convolutions in the low precision anyway, and checkpoints then hold the VAE exactly as it was loaded.
    validation_materials = build_validation_materials(args) if accelerator.is_main_process else []

    total_batch_size = args.train_batch_size * accelerator.num_processes * args.gradient_accumulation_steps
    logger.info("***** Running training *****")
    logger.info(f"  Phase = {args.phase}, training items = {len(train_dataset)}, epochs = {schedule.num_epochs}")
    logger.info(
        f"  Batch size per device = {args.train_batch_size}, total (parallel, accumulated) = {total_batch_size}"
    )
    logger.info(f"  Optimization steps = {schedule.max_train_steps}, loss weights = {dataclasses.asdict(weights)}")

    # 5. Resume.
    start = resume_state(args, accelerator, logger, schedule.updates_per_epoch)
    result = TrainingResult(
        global_step=start.global_step, output_dir=str(output_dir), process_index=accelerator.process_index
    )

    def run_validation(step: int) -> None:
        if accelerator.is_main_process:
            metrics = validate(pipeline, validation_materials, args.validation_lighting)
            result.validation.append((step, metrics))
            accelerator.log(metrics, step=step)
            metrics_log.write({"step": step, **metrics})
            logger.info(f"Validation at step {step}: mean map PSNR {metrics['val/mean_psnr']:.2f} dB")

    if start.global_step == 0 and not args.skip_initial_validation:
        run_validation(0)

    # 6. The loop: the image-space loss of the chain (single step) or the v-prediction loss of every step (pretrain).
    latent_scale = 2 ** (len(vae.config.block_out_channels) - 1)

    def compute_loss(batch: dict[str, torch.Tensor], generator: torch.Generator):
        image = batch["image"]
        truth = {name: batch[name] for name in LOSS_MAPS}
        if args.phase == "single_step":
            prediction = chain_maps(model(image))
            lights = random_loss_lights(weights.num_render_lights, generator) if weights.needs_render else None
            return single_step_loss(prediction, truth, weights, lights, perceptual)
        latent_shape = (image.shape[0], 4, image.shape[2] // latent_scale, image.shape[3] // latent_scale)
        noise, timesteps = pretraining_noise(latent_shape, scheduler.config.num_train_timesteps, generator)
        outputs = model(image, truth, noise, timesteps)
        terms = {f"v_{target}": v_prediction_loss(*pair) for target, pair in outputs.items()}
        return sum(terms.values()), {name: value.detach() for name, value in terms.items()}

    def on_step(step: TrainingStep) -> None:
        result.losses.append((step.global_step, step.loss))
        result.local_losses.append((step.global_step, step.local_loss))
        metrics_log.write({"step": step.global_step, **step.record})

    started = time.perf_counter()
    global_step = run_training_loop(
        args,
        accelerator,
        logger,
        model,
        schedule,
        train_dataset,
        start,
        compute_loss=compute_loss,
        on_step=on_step,
        validate=run_validation,
    )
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
