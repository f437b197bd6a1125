"""A texture LoRA for SDXL, the generation stage of Chord (paper sections 4.1 and 5.1), in the layout of diffusers'
`train_text_to_image_lora_sdxl.py` example.

The paper fine-tunes SDXL on about 1,000 materials rendered by Chord's renderer under its directional light from the
top-left, with descriptive captions. This script renders such a library first (`--train_data procedural`: the
procedural families, captioned for free; or a folder of materials, captioned by `caption.txt` files, their
material.json or their folder names) or reads one already rendered (`--train_data_dir`, an image folder with a
`metadata.jsonl` of `file_name`/`text` lines), then trains a LoRA (peft) on the UNet's attention projections with the
standard denoising loss. Captions go through the generation prompt template (`TEXTURE_PROMPT_TEMPLATE`), so the
LoRA learns the prompts `ChordMaterialGenerator` sends. The UNet and VAE pad circularly during training
(`--no_seamless` to turn it off): the textures tile, as the generation stage makes them.

    accelerate launch -m chord_pipeline.training.train_text_to_texture_lora_sdxl \\
        --pretrained_model_name_or_path stabilityai/stable-diffusion-xl-base-1.0 \\
        --train_data procedural --num_materials 1000 --resolution 1024 --output_dir chord-texture-lora
    chord train-lora ...    # the same options, one process

The result (`OUTPUT_DIR/pytorch_lora_weights.safetensors`, diffusers' LoRA format) loads into the generation
pipeline: `chord generate --lora OUTPUT_DIR ...` or `ChordMaterialGenerator.base.load_lora_weights(OUTPUT_DIR)`.
"""

from __future__ import annotations

import argparse
import functools
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .common import (
    TrainingStep,
    add_training_options,
    check_at_least,
    check_training_args,
    parse_checked,
    prepare_training,
    resume_state,
    run_training_loop,
    setup_accelerator,
    training_parser,
    training_schedule,
)

__all__ = ["LoraTrainingResult", "main", "parse_args"]

LORA_TARGET_MODULES: tuple[str, ...] = ("to_k", "to_q", "to_v", "to_out.0")
LIBRARY_FOLDER = "texture_library"
VALIDATION_FOLDER = "validation"


def build_parser() -> argparse.ArgumentParser:
    parser = training_parser(
        "chord train-lora",
        "Train an SDXL texture LoRA (the generation stage) on materials rendered under Chord's light.",
    )
    model = parser.add_argument_group("model")
    model.add_argument("--pretrained_model_name_or_path", required=True, help="SDXL (hub id or diffusers folder).")
    model.add_argument("--pretrained_vae_model_name_or_path", default=None, help="Another VAE (e.g. an fp16 fix).")
    model.add_argument("--revision", default=None)
    model.add_argument("--variant", default=None, help="Weight variant, e.g. fp16.")
    model.add_argument("--rank", type=int, default=16, help="LoRA rank (alpha = rank).")

    data = parser.add_argument_group("data")
    data.add_argument(
        "--train_data",
        help="Render a library first: 'procedural' or a folder of materials (written to OUTPUT_DIR/texture_library).",
    )
    data.add_argument("--train_data_dir", default=None, help="An already rendered library (metadata.jsonl).")
    data.add_argument("--num_materials", type=int, default=1000, help="Materials to render (paper: ~1,000).")
    data.add_argument("--procedural_families", nargs="+", default=None, help="Procedural families (default: all).")
    data.add_argument("--material_scale", type=float, default=None, help="Resize factor for folder materials.")
    data.add_argument("--resolution", type=int, default=1024, help="Training size (a multiple of 8).")
    data.add_argument(
        "--caption_template",
        default=None,
        help="Prompt template with {subject} (default: the generation template); 'none' for the bare captions.",
    )
    data.add_argument("--proportion_empty_prompts", type=float, default=0.0, help="Caption dropout (for CFG).")
    data.add_argument("--no_random_transpose", action="store_true", help="No transposes (the only light-safe flip).")
    data.add_argument("--no_seamless", action="store_true", help="Zero padding instead of circular during training.")

    val = parser.add_argument_group("validation")
    val.add_argument("--validation_prompt", default=None, help="A texture subject, e.g. 'weathered oak planks'.")
    val.add_argument("--num_validation_images", type=int, default=2)
    val.add_argument("--validation_steps", type=int, default=500, help="Validate every N steps (and at the end).")
    val.add_argument("--validation_inference_steps", type=int, default=30)

    train = add_training_options(parser, output_dir="chord-texture-lora", tracker_project_name="chord-texture-lora")
    train.add_argument("--snr_gamma", type=float, default=None, help="Min-SNR weighting (5.0 is common).")
    train.add_argument("--noise_offset", type=float, default=0.0)
    return parser


def check_args(args: argparse.Namespace) -> argparse.Namespace:
    """Validates the arguments together; raises `ValueError` naming the argument."""
    if (args.train_data is None) == (args.train_data_dir is None):
        raise ValueError("Give exactly one of `--train_data` (render a library) or `--train_data_dir` (a library).")
    if args.train_data is not None and args.train_data != "procedural" and not Path(args.train_data).is_dir():
        raise ValueError(f"`--train_data` must be 'procedural' or a folder of materials, got {args.train_data!r}.")
    if args.train_data_dir is not None and not Path(args.train_data_dir).is_dir():
        raise ValueError(f"`--train_data_dir` {args.train_data_dir!r} is not a folder.")
    if args.resolution < 8 or args.resolution % 8:
        raise ValueError(f"`--resolution` must be a positive multiple of 8, got {args.resolution}.")
    check_at_least(args, ("rank", "num_materials", "num_validation_images", "validation_inference_steps"), 1)
    check_at_least(args, ("validation_steps",), 0)
    check_training_args(args)
    if not 0.0 <= args.proportion_empty_prompts <= 1.0:
        raise ValueError(f"`--proportion_empty_prompts` must be in [0, 1], got {args.proportion_empty_prompts}.")
    if args.caption_template not in (None, "none") and "{subject}" not in args.caption_template:
        raise ValueError(
            f"`--caption_template` must contain {{subject}} (or be 'none'), got {args.caption_template!r}."
        )
    return args


def parse_args(input_args: Sequence[str] | None = None) -> argparse.Namespace:
    """The LoRA training options (`chord train-lora --help`); `input_args` defaults to the command line."""
    return parse_checked(build_parser(), check_args, input_args)


def prompt_for(caption: str, template: str | None) -> str:
    """The training prompt of a caption: the generation template filled with it (`template` None: the default
    `TEXTURE_PROMPT_TEMPLATE`; `"none"`: the caption as it is)."""
    from ..pipelines.generation.prompts import TEXTURE_PROMPT_TEMPLATE, build_prompt

    if template == "none":
        return caption
    return build_prompt(caption, template or TEXTURE_PROMPT_TEMPLATE)


def encode_captions(
    pipeline, captions: list[str], template: str | None, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor]:
    """The SDXL prompt embeddings `[B, 77, D]` and pooled embeddings `[B, D2]` of the captions' prompts
    (`prompt_for`), with the pipeline's own `encode_prompt` (frozen text encoders, no classifier-free copy)."""
    prompts = [prompt_for(caption, template) for caption in captions]
    with torch.no_grad():
        embeds, _, pooled, _ = pipeline.encode_prompt(
            prompts, device=device, num_images_per_prompt=1, do_classifier_free_guidance=False
        )
    return embeds, pooled


def sdxl_time_ids(resolution: int, batch_size: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """SDXL's micro-conditioning `(original size, crop top-left, target size)` of uncropped square textures
    (what generation asks for), `[B, 6]`."""
    ids = torch.tensor([resolution, resolution, 0, 0, resolution, resolution], device=device, dtype=dtype)
    return ids[None].expand(batch_size, -1)


def min_snr_weights(snr: torch.Tensor, gamma: float, prediction_type: str) -> torch.Tensor:
    """Min-SNR loss weights (Hang et al. 2023) per timestep: `min(SNR, gamma)`, divided by `SNR` for epsilon
    prediction and by `SNR + 1` for v-prediction, so that each weights the x0 error as `min(SNR, gamma)` does."""
    clipped = torch.minimum(snr, torch.full_like(snr, gamma))
    if prediction_type == "epsilon":
        return clipped / snr
    if prediction_type == "v_prediction":
        return clipped / (snr + 1)
    return clipped


def denoising_loss(
    args: argparse.Namespace,
    batch: dict,
    generator: torch.Generator,
    *,
    pipeline,
    unet: torch.nn.Module,
    noise_scheduler,
    weight_dtype: torch.dtype,
    device: torch.device,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The standard denoising loss of one batch (Min-SNR weighted with `--snr_gamma`), with no separate terms:
    the images encoded by the pipeline's (frozen) VAE, noised at uniform timesteps (plus `--noise_offset`), captions
    dropped with `--proportion_empty_prompts`, and the noise (or velocity) predicted by `unet`, the prepared LoRA
    UNet, from the captions' prompts. Every random number comes from `generator`."""
    from diffusers.training_utils import compute_snr

    pixels = batch["pixel_values"].to(device, dtype=pipeline.vae.dtype) * 2.0 - 1.0
    with torch.no_grad():
        latents = pipeline.vae.encode(pixels).latent_dist.sample(generator=generator)
        latents = latents * pipeline.vae.config.scaling_factor
    latents = latents.to(weight_dtype)
    noise = torch.randn(latents.shape, generator=generator).to(latents)
    if args.noise_offset:
        noise = noise + args.noise_offset * torch.randn(
            (latents.shape[0], latents.shape[1], 1, 1), generator=generator
        ).to(latents)
    batch_size = latents.shape[0]
    steps = noise_scheduler.config.num_train_timesteps
    timesteps = torch.randint(0, steps, (batch_size,), generator=generator).to(latents.device)
    noisy = noise_scheduler.add_noise(latents, noise, timesteps)
    captions = [
        "" if float(torch.rand((), generator=generator)) < args.proportion_empty_prompts else caption
        for caption in batch["caption"]
    ]
    prompt_embeds, pooled = encode_captions(pipeline, captions, args.caption_template, device)
    added = {
        "text_embeds": pooled.to(weight_dtype),
        "time_ids": sdxl_time_ids(args.resolution, batch_size, device, weight_dtype),
    }
    prediction = unet(noisy, timesteps, prompt_embeds.to(weight_dtype), added_cond_kwargs=added, return_dict=False)[0]
    if noise_scheduler.config.prediction_type == "v_prediction":
        target = noise_scheduler.get_velocity(latents, noise, timesteps)
    else:
        target = noise
    if args.snr_gamma is None:
        loss = torch.nn.functional.mse_loss(prediction.float(), target.float())
    else:
        snr = compute_snr(noise_scheduler, timesteps)
        weights = min_snr_weights(snr, args.snr_gamma, noise_scheduler.config.prediction_type)
        per_item = torch.nn.functional.mse_loss(prediction.float(), target.float(), reduction="none")
        loss = (per_item.mean(dim=(1, 2, 3)) * weights).mean()
    return loss, {}


@dataclass
class LoraTrainingResult:
    """What `main` returns: the steps done, `(step, loss)` per step (averaged over processes), the output folder,
    the saved LoRA file and the validation images written (paths)."""

    global_step: int
    losses: list[tuple[int, float]] = field(default_factory=list)
    output_dir: str = ""
    lora_file: str = ""
    validation_images: list[str] = field(default_factory=list)


def main(args: argparse.Namespace) -> LoraTrainingResult:
    """Trains the texture LoRA as `args` say (see `parse_args`)."""
    from diffusers import AutoencoderKL, DDPMScheduler, StableDiffusionXLPipeline
    from diffusers.training_utils import cast_training_params
    from diffusers.utils import convert_state_dict_to_diffusers, convert_unet_state_dict_to_peft
    from peft import LoraConfig
    from peft.utils import get_peft_model_state_dict, set_peft_model_state_dict

    from ..models.seamless import set_conv_padding
    from ..pipelines.generation.pipeline_generation import ChordMaterialGenerator
    from .data import LIBRARY_METADATA, TextureCaptionDataset, render_texture_library
    from .initialization import ModelLoadError

    check_args(args)
    output_dir = Path(args.output_dir)
    accelerator, logger, trackers = setup_accelerator(args, __name__)

    # 1. The captioned library (rendered once, by the main process).
    if args.train_data is not None:
        library = output_dir / LIBRARY_FOLDER
        # A resumed run reuses the library its first run rendered (rendering is deterministic, and slow at 1024).
        reuse = args.resume_from_checkpoint is not None and (library / LIBRARY_METADATA).is_file()
        if accelerator.is_main_process and not reuse:
            if library.exists():
                shutil.rmtree(library)
            render_texture_library(
                args.train_data,
                library,
                resolution=args.resolution,
                num_materials=args.num_materials,
                seed=args.seed,
                families=args.procedural_families,
                material_scale=args.material_scale,
            )
        accelerator.wait_for_everyone()
    else:
        library = Path(args.train_data_dir)
    dataset = TextureCaptionDataset(library, args.resolution, args.seed, not args.no_random_transpose)

    # 2. SDXL, frozen, with a LoRA on the UNet's attention projections.
    weight_dtype = {"fp16": torch.float16, "bf16": torch.bfloat16}.get(accelerator.mixed_precision, torch.float32)
    try:
        pipeline = StableDiffusionXLPipeline.from_pretrained(
            args.pretrained_model_name_or_path, revision=args.revision, variant=args.variant
        )
        vae = pipeline.vae
        if args.pretrained_vae_model_name_or_path:
            vae = AutoencoderKL.from_pretrained(args.pretrained_vae_model_name_or_path, revision=args.revision)
            pipeline.vae = vae
    except OSError as error:
        raise ModelLoadError(f"Could not load SDXL from {args.pretrained_model_name_or_path!r}: {error}") from error
    pipeline.set_progress_bar_config(disable=True)
    unet, text_encoders = pipeline.unet, (pipeline.text_encoder, pipeline.text_encoder_2)
    noise_scheduler = DDPMScheduler.from_config(pipeline.scheduler.config)
    for module in (unet, vae, *text_encoders):
        module.requires_grad_(False)
    unet.to(accelerator.device, dtype=weight_dtype)
    for encoder in text_encoders:
        encoder.to(accelerator.device, dtype=weight_dtype)
    # The SDXL VAE overflows in float16: it stays in float32 unless another VAE is given (e.g. an fp16 fix).
    vae.to(accelerator.device, dtype=weight_dtype if args.pretrained_vae_model_name_or_path else torch.float32)
    if not args.no_seamless:
        set_conv_padding(unet, "circular")
        set_conv_padding(vae, "circular", hand_pad=True)
    unet.add_adapter(
        LoraConfig(
            r=args.rank, lora_alpha=args.rank, init_lora_weights="gaussian", target_modules=list(LORA_TARGET_MODULES)
        )
    )
    if weight_dtype != torch.float32:
        cast_training_params(unet, dtype=torch.float32)  # the LoRA's weights train in float32
    if args.gradient_checkpointing:
        unet.enable_gradient_checkpointing()

    def lora_layers(model) -> dict[str, torch.Tensor]:
        return convert_state_dict_to_diffusers(get_peft_model_state_dict(accelerator.unwrap_model(model)))

    def save_model_hook(models, weights, folder):
        if accelerator.is_main_process:
            for model in models:
                StableDiffusionXLPipeline.save_lora_weights(folder, unet_lora_layers=lora_layers(model))
                weights.pop()

    def load_model_hook(models, folder):
        model = accelerator.unwrap_model(models.pop())
        state_dict, _ = StableDiffusionXLPipeline.lora_state_dict(folder)
        unet_state = {key[len("unet.") :]: value for key, value in state_dict.items() if key.startswith("unet.")}
        set_peft_model_state_dict(model, convert_unet_state_dict_to_peft(unet_state), adapter_name="default")
        if weight_dtype != torch.float32:
            cast_training_params(model, dtype=torch.float32)

    accelerator.register_save_state_pre_hook(save_model_hook)
    accelerator.register_load_state_pre_hook(load_model_hook)

    # 3. Optimizer, data, schedule.
    schedule = training_schedule(args, accelerator, unet.parameters(), dataset, "texture library")
    unet, schedule = prepare_training(args, accelerator, unet, schedule, trackers)
    logger.info(
        f"***** LoRA training: {len(dataset)} textures, {schedule.num_epochs} epochs, "
        f"{schedule.max_train_steps} steps *****"
    )
    start = resume_state(args, accelerator, logger, schedule.updates_per_epoch)
    result = LoraTrainingResult(global_step=start.global_step, output_dir=str(output_dir))
    validation_dir = output_dir / VALIDATION_FOLDER

    def run_validation(generator_pipeline, step: int) -> None:
        if not (accelerator.is_main_process and args.validation_prompt):
            return
        validation_dir.mkdir(parents=True, exist_ok=True)
        generator = ChordMaterialGenerator(generator_pipeline)
        # The prompt as training saw it: the default template, another template, or none ("none").
        template = {} if args.caption_template is None else {"template": None}
        if args.caption_template not in (None, "none"):
            template["template"] = args.caption_template
        for index in range(args.num_validation_images):
            texture = generator.generate_texture(
                args.validation_prompt,
                **template,
                seed=args.seed + index,
                num_inference_steps=args.validation_inference_steps,
                height=args.resolution,
                width=args.resolution,
            )
            path = validation_dir / f"step-{step}-{index}.png"
            texture.save(path)
            result.validation_images.append(str(path))

    def on_step(step: TrainingStep) -> None:
        result.losses.append((step.global_step, step.loss))

    global_step = run_training_loop(
        args,
        accelerator,
        logger,
        unet,
        schedule,
        dataset,
        start,
        compute_loss=functools.partial(
            denoising_loss,
            args,
            pipeline=pipeline,
            unet=unet,
            noise_scheduler=noise_scheduler,
            weight_dtype=weight_dtype,
            device=accelerator.device,
        ),
        on_step=on_step,
        validate=functools.partial(run_validation, pipeline),
    )

    # 4. Save the LoRA the diffusers way; validate by loading it into a fresh generation pipeline.
    accelerator.wait_for_everyone()
    if accelerator.is_main_process:
        StableDiffusionXLPipeline.save_lora_weights(output_dir, unet_lora_layers=lora_layers(unet))
        result.lora_file = str(output_dir / "pytorch_lora_weights.safetensors")
    del unet, vae, text_encoders, pipeline, schedule
    accelerator.free_memory()
    if accelerator.is_main_process:
        if args.validation_prompt:
            # `torch_dtype` only when it is not the default (diffusers 0.4x renames the argument).
            dtype_kwargs = {"torch_dtype": weight_dtype} if weight_dtype != torch.float32 else {}
            fresh = StableDiffusionXLPipeline.from_pretrained(
                args.pretrained_model_name_or_path, revision=args.revision, variant=args.variant, **dtype_kwargs
            )
            if args.pretrained_vae_model_name_or_path:
                fresh.vae = AutoencoderKL.from_pretrained(args.pretrained_vae_model_name_or_path, **dtype_kwargs)
            fresh.load_lora_weights(output_dir)
            fresh.set_progress_bar_config(disable=True)
            run_validation(fresh.to(accelerator.device), global_step)
    accelerator.end_training()
    result.global_step = global_step
    return result


if __name__ == "__main__":
    main(parse_args())
