"""`chord generate`: a tileable texture from a text prompt with SDXL, then its PBR material, in one folder.

The texture is generated with the stock diffusers SDXL pipelines (`ChordMaterialGenerator`): text to image, or
img2img from `--reference`, inpainting of `--init` where `--mask` is white, or ControlNet following `--control`.
Its material is then estimated with Chord (or the weightless classic estimator, as in `chord estimate`). The result
is `DIR/<prompt slug>-<seed>/`: the Material folder (maps + material.json recording the prompt, seed, mode, models
and settings), `texture.png` (the generated texture) and the `--export` profiles.

Weights: SDXL base is downloaded from the Hugging Face hub on first use (~6.9 GB of fp16 weights; ControlNet
~2.5 GB, IP-Adapter ~0.7 GB, all approximate) unless --model names a local folder; HF_HUB_OFFLINE=1 uses the cache
only.

Exit codes: 0 written, 1 the generation or writing failed, 2 usage error, 3 a model could not be loaded.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import random
import re
import secrets
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from ..utils.devices import choose_device, resolve_dtype
from .common import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_NO_MODEL,
    EXIT_OK,
    EXIT_USAGE,
    UsageError,
    add_device_arguments,
    add_output_arguments,
    int_at_least,
)
from .estimate import (
    CHECKPOINT_ENV,
    EstimatorLoadError,
    _export_name,
    _failure_reason,
    _is_material_folder,
)

MODEL_ENV = "CHORD_SDXL_MODEL"
DEFAULT_MODEL = "stabilityai/stable-diffusion-xl-base-1.0"
DEFAULT_IP_ADAPTER = "h94/IP-Adapter"
IP_ADAPTER_SUBFOLDER = "sdxl_models"
IP_ADAPTER_WEIGHTS = "ip-adapter_sdxl.safetensors"
TEXTURE_NAME = "texture.png"
# Approximate download sizes, said when weights are missing.
DOWNLOAD_SIZES = {
    "sdxl": "SDXL base: ~6.9 GB of fp16 weights (UNet, VAE, two text encoders)",
    "controlnet": "an SDXL ControlNet: ~2.5 GB",
    "ip_adapter": "the SDXL IP-Adapter with its image encoder: ~0.7 GB (weights) plus the encoder",
    "lora": "a LoRA: usually 10-400 MB",
}
_MAX_SEED = 2**32 - 1
_SLUG_LENGTH = 48


class ModelLoadError(Exception):
    """SDXL, the ControlNet, a LoRA or the IP-Adapter could not be loaded (exit code 3)."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "generate",
        help="generate a tileable texture from a prompt with SDXL and estimate its PBR material",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("prompt", metavar="PROMPT", help="what the texture shows, e.g. 'mossy cobblestones'")
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="output folder; the material goes to DIR/<slug>-<seed>/"
    )
    gen = parser.add_argument_group("generation")
    gen.add_argument(
        "--model",
        metavar="ID_OR_DIR",
        help=f"SDXL hub id or local diffusers folder (default: ${MODEL_ENV}, else {DEFAULT_MODEL})",
    )
    gen.add_argument(
        "--variant",
        default="auto",
        metavar="NAME",
        help="weights variant to load, e.g. fp16; 'none' for the default files; auto = fp16 for the default SDXL "
        "model, none otherwise (default: %(default)s)",
    )
    gen.add_argument(
        "--lora",
        action="append",
        default=[],
        metavar="ID_OR_PATH",
        help="a LoRA (hub id, folder or .safetensors file) fused into the model; repeatable (needs peft)",
    )
    gen.add_argument("--lora-scale", type=float, default=1.0, metavar="S", help="LoRA strength (default: 1.0)")
    gen.add_argument("--negative-prompt", metavar="TEXT", help="default: the library's texture negative prompt")
    template = gen.add_mutually_exclusive_group()
    template.add_argument(
        "--template",
        metavar="TEXT",
        help="prompt template holding {subject} (default: the library's texture template)",
    )
    template.add_argument(
        "--no-template", action="store_true", help="use PROMPT as the full SDXL prompt, without a template"
    )
    gen.add_argument("--seed", type=int, metavar="N", help=f"0 to {_MAX_SEED} (default: drawn at random, printed)")
    gen.add_argument("--steps", type=int_at_least(1), default=30, metavar="N", help="denoising steps (default: 30)")
    gen.add_argument(
        "--guidance", type=float, default=5.0, metavar="G", help="classifier-free guidance scale (default: 5.0)"
    )
    gen.add_argument(
        "--size", type=int_at_least(1), default=1024, metavar="PX", help="texture size, multiple of 8 (default: 1024)"
    )
    gen.add_argument("--no-seamless", action="store_true", help="ordinary padding: the texture will not tile")
    modes = parser.add_argument_group("modes (at most one of --reference, --init, --control)")
    modes.add_argument("--reference", type=Path, metavar="IMAGE", help="img2img: a variation of this image")
    modes.add_argument(
        "--strength",
        type=float,
        metavar="S",
        help="in (0, 1]: how far img2img / inpainting may move from the image (default: 0.75 / 0.9999)",
    )
    modes.add_argument("--init", type=Path, metavar="IMAGE", help="inpainting: the image to repaint (with --mask)")
    modes.add_argument(
        "--mask", type=Path, metavar="MASK", help="inpainting: white = repaint, black = keep; the size of --init"
    )
    modes.add_argument("--control", type=Path, metavar="IMAGE", help="ControlNet condition image (with --controlnet)")
    modes.add_argument("--controlnet", metavar="ID_OR_DIR", help="SDXL ControlNet hub id or folder")
    modes.add_argument(
        "--control-scale", type=float, default=1.0, metavar="S", help="ControlNet conditioning scale (default: 1.0)"
    )
    modes.add_argument(
        "--ip-image", type=Path, metavar="IMAGE", help="condition on this image through an IP-Adapter (any mode)"
    )
    modes.add_argument(
        "--ip-adapter",
        default=DEFAULT_IP_ADAPTER,
        metavar="REPO",
        help=f"IP-Adapter repository or folder, with {IP_ADAPTER_SUBFOLDER}/{IP_ADAPTER_WEIGHTS} "
        "(default: %(default)s)",
    )
    modes.add_argument("--ip-scale", type=float, default=0.6, metavar="S", help="IP-Adapter scale (default: 0.6)")
    est = parser.add_argument_group("material estimation (as chord estimate)")
    est.add_argument(
        "--estimator",
        choices=("auto", "chord", "classic"),
        default="auto",
        help="chord: the Chord model (weights needed); classic: the analytic estimator (no weights, rough); auto: "
        "Chord when weights are configured or downloadable, else classic (default: auto)",
    )
    source = est.add_mutually_exclusive_group()
    source.add_argument(
        "--checkpoint",
        metavar="FILE_OR_REPO",
        help=f"Chord checkpoint: .safetensors file or 'owner/repo[/file]' (default: ${CHECKPOINT_ENV}, else the "
        "official gated repository)",
    )
    source.add_argument("--pretrained", type=Path, metavar="DIR", help="a ChordPipeline.save_pretrained folder")
    est.add_argument(
        "--resolution",
        type=int_at_least(0),
        default=1024,
        metavar="N",
        help="processing resolution of the estimation; 0 = the texture's size (default: %(default)s)",
    )
    add_device_arguments(
        parser.add_argument_group("device"),
        "weights dtype of SDXL and Chord; auto = bfloat16 on CUDA and on CPUs with native bfloat16, else float32",
    )
    add_output_arguments(
        parser,
        formats_help="map file formats: png, exr or both (default: png)",
        export_help="also write engine exports into the material folder; repeatable",
        overwrite_help="replace an existing material folder",
        quiet_help="no progress bars or notes",
    )
    # What `chord estimate`'s loader reads and this command does not expose.
    parser.set_defaults(run=run, base_config=None, padding=None, grid_search_view=None, tiled=False)


# ----------------------------------------------------------------------------------------------------- helpers


def slugify(text: str, length: int = _SLUG_LENGTH) -> str:
    """A folder-name slug of the prompt: lower-case ASCII letters and digits joined by '-', at most `length` long."""
    slug = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    if len(slug) > length:
        slug = slug[:length].rsplit("-", 1)[0] if "-" in slug[:length] else slug[:length]
    return slug.strip("-") or "texture"


def _is_local(reference: str) -> bool:
    return Path(reference).expanduser().exists() or reference.startswith((".", "/", "~")) or os.sep in reference[:1]


def _load_image_option(option: str, path: Path | None, channels: int = 3) -> Any:
    from ..io.images import load_image

    if path is None:
        return None
    if not path.is_file():
        raise UsageError(f"{option} {str(path)!r} is not a file.")
    try:
        return load_image(path, channels=channels)
    except (OSError, ValueError) as err:
        raise UsageError(f"{option} {str(path)!r} could not be read as an image: {err}") from err


def _validate(args: argparse.Namespace) -> dict[str, Any]:
    """Option checks that need no model; returns the generator's keyword arguments. Raises `UsageError`."""
    from ..pipelines.generation.prompts import TEXTURE_PROMPT_TEMPLATE, build_prompt

    if not args.prompt.strip():
        raise UsageError("PROMPT must not be empty (what the texture shows, e.g. 'mossy cobblestones').")
    template = None if args.no_template else (args.template if args.template is not None else TEXTURE_PROMPT_TEMPLATE)
    if template is not None:
        try:
            build_prompt(args.prompt, template)
        except ValueError as err:
            raise UsageError(f"--template must contain {{subject}}: {err}") from err
    if args.size % 8:
        raise UsageError(f"--size must be a multiple of 8, got {args.size}.")
    if args.guidance < 0:
        raise UsageError(f"--guidance must be non-negative, got {args.guidance}.")
    if args.seed is not None and not 0 <= args.seed <= _MAX_SEED:
        raise UsageError(f"--seed must lie in [0, {_MAX_SEED}], got {args.seed}.")
    given = [name for name in ("reference", "init", "control") if getattr(args, name) is not None]
    if len(given) > 1:
        raise UsageError(f"--{given[0]} and --{given[1]} cannot be combined: give one mode's inputs.")
    if (args.init is None) != (args.mask is None):
        raise UsageError("--init and --mask go together (inpainting needs the image and its mask).")
    if args.strength is not None:
        if args.reference is None and args.init is None:
            raise UsageError("--strength applies to --reference (img2img) or --init (inpainting).")
        if not 0 < args.strength <= 1:
            raise UsageError(f"--strength must lie in (0, 1], got {args.strength}.")
    if args.control is not None and not args.controlnet:
        raise UsageError("--control needs --controlnet (the ControlNet model to follow it with).")
    if args.controlnet and args.control is None:
        raise UsageError("--controlnet needs --control (the condition image).")
    if args.ip_scale < 0:
        raise UsageError(f"--ip-scale must be non-negative, got {args.ip_scale}.")
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {str(args.out)!r} exists and is not a folder.")
    try:
        args.device_resolved = choose_device(args.device)
        args.dtype_resolved = resolve_dtype(args.dtype, args.device_resolved)
    except ValueError as err:
        raise UsageError(str(err)) from err
    args.formats = list(dict.fromkeys(args.formats))
    args.export = list(dict.fromkeys(args.export))

    kwargs: dict[str, Any] = {
        "negative_prompt": args.negative_prompt,
        "template": template,
        "num_inference_steps": args.steps,
        "guidance_scale": args.guidance,
        "height": args.size,
        "width": args.size,
        "seamless": not args.no_seamless,
    }
    if args.strength is not None:
        kwargs["strength"] = args.strength
    if args.reference is not None:
        kwargs["reference_image"] = _load_image_option("--reference", args.reference)
    if args.init is not None:
        init = _load_image_option("--init", args.init)
        mask = _load_image_option("--mask", args.mask, channels=1)
        if tuple(mask.shape[-2:]) != tuple(init.shape[-2:]):
            raise UsageError(
                f"--mask must have the size of --init ({init.shape[-1]}x{init.shape[-2]} px), got "
                f"{mask.shape[-1]}x{mask.shape[-2]} px."
            )
        kwargs.update(init_image=init, mask=mask[0, 0])
    if args.control is not None:
        control = _load_image_option("--control", args.control)
        if tuple(control.shape[-2:]) != (args.size, args.size):
            from ..pipelines.generation.pipeline_generation import _resize

            control = _resize(control, args.size, args.size)
        kwargs.update(control_image=control, controlnet_conditioning_scale=args.control_scale)
    if args.ip_image is not None:
        kwargs.update(ip_adapter_image=_load_image_option("--ip-image", args.ip_image), ip_adapter_scale=args.ip_scale)
    return kwargs


def _missing_weights_message(what: str, reference: str, size_key: str, err: BaseException) -> str:
    offline = os.environ.get("HF_HUB_OFFLINE", "").strip().lower() in ("1", "true", "yes", "on")
    if _is_local(reference):
        return f"could not load {what} from the folder {reference!r}: {err}"
    lines = [
        f"could not load {what} {reference!r}: it is not in the local Hugging Face cache"
        + (" and HF_HUB_OFFLINE is set, so nothing is downloaded." if offline else " and could not be downloaded."),
        f"  it downloads {DOWNLOAD_SIZES[size_key]} (approximate; other models vary) on first use, into the hub cache"
        " (HF_HOME, default ~/.cache/huggingface).",
    ]
    if offline:
        lines.append("  unset HF_HUB_OFFLINE (or run once online) to download it, or pass a local folder.")
    else:
        lines.append(
            "  check the network and the id; for a gated model accept its licence on huggingface.co and log in "
            "(`hf auth login` or HF_TOKEN); or pass a local folder."
        )
    lines.append(f"  (cause: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})")
    return "\n".join(lines)


def _load_errors() -> tuple[type[BaseException], ...]:
    errors: list[type[BaseException]] = [OSError, ValueError]
    try:
        from huggingface_hub import errors as hub_errors

        errors.extend(
            getattr(hub_errors, name)
            for name in ("HfHubHTTPError", "LocalEntryNotFoundError", "OfflineModeIsEnabled")
            if isinstance(getattr(hub_errors, name, None), type)
        )
    except ImportError:  # pragma: no cover - huggingface_hub comes with diffusers
        pass
    return tuple(errors)


def load_generator(args: argparse.Namespace, estimator: Any) -> Any:
    """Loads SDXL (plus the ControlNet, LoRAs and IP-Adapter asked for). Raises `ModelLoadError`."""
    from ..pipelines.generation import ChordMaterialGenerator

    errors = _load_errors()
    device, dtype = args.device_resolved, args.dtype_resolved
    model = args.model_resolved
    variant = args.variant
    if variant == "auto":
        variant = "fp16" if model == DEFAULT_MODEL else None
    elif variant.lower() == "none":
        variant = None
    controlnet = None
    if args.controlnet:
        from diffusers import ControlNetModel

        try:
            controlnet = ControlNetModel.from_pretrained(args.controlnet, torch_dtype=dtype)
        except errors as err:
            raise ModelLoadError(
                _missing_weights_message("the ControlNet", args.controlnet, "controlnet", err)
            ) from err
    try:
        extra = {"variant": variant} if variant else {}
        generator = ChordMaterialGenerator.from_pretrained(
            model, estimator=estimator, controlnet=controlnet, torch_dtype=dtype, **extra
        )
    except errors as err:
        raise ModelLoadError(_missing_weights_message("the SDXL model", model, "sdxl", err)) from err
    base = generator.base
    if args.lora:
        if importlib.util.find_spec("peft") is None:
            raise ModelLoadError("--lora needs the peft package (pip install peft).")
        names = []
        for index, lora in enumerate(args.lora):
            name = f"lora_{index}"
            try:
                base.load_lora_weights(lora, adapter_name=name)
            except errors as err:
                raise ModelLoadError(_missing_weights_message("the LoRA", lora, "lora", err)) from err
            names.append(name)
        base.fuse_lora(adapter_names=names, lora_scale=args.lora_scale)
        base.unload_lora_weights()  # the fused weights stay; the LoRA layers go
    if args.ip_image is not None:
        try:
            base.load_ip_adapter(args.ip_adapter, subfolder=IP_ADAPTER_SUBFOLDER, weight_name=IP_ADAPTER_WEIGHTS)
        except errors as err:
            raise ModelLoadError(
                _missing_weights_message("the IP-Adapter", args.ip_adapter, "ip_adapter", err)
            ) from err
    base.to(device)
    if controlnet is not None:
        generator.controlnet = controlnet.to(device)
    generator.set_progress_bar_config(disable=args.quiet, leave=False)
    return generator


def write_generation(result: Any, destination: Path, name: str, args: argparse.Namespace) -> None:
    """The material folder with texture.png and the exports, all or nothing (staged, then published)."""
    from ..io.export import export_material
    from ..io.gltf import export_glb
    from ..material import publish_folder

    staging = destination.with_name(f".{destination.name}.partial-{secrets.token_hex(6)}")
    try:
        result.material.save(staging, formats=tuple(args.formats))
        result.texture.save(staging / TEXTURE_NAME)
        for profile in args.export:
            if profile == "glb":
                export_glb(result.material, staging / f"{name}.glb")
            else:
                export_material(result.material, staging / profile, profile=profile, name=_export_name(name))
        publish_folder(staging, destination)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


# ------------------------------------------------------------------------------------------------------- run


def run(args: argparse.Namespace) -> int:
    from .. import __version__
    from ..models.official_checkpoint import ChordCheckpointError, ChordWeightsNotFoundError
    from .estimate import load_estimator

    started = time.perf_counter()

    def note(message: str) -> None:
        if not args.quiet:
            print(message, file=sys.stderr)

    def error(message: str) -> None:
        print(f"chord generate: error: {message}", file=sys.stderr)

    try:
        kwargs = _validate(args)
    except UsageError as err:
        error(str(err))
        return EXIT_USAGE
    args.model_resolved = args.model or os.environ.get(MODEL_ENV) or DEFAULT_MODEL
    seed = args.seed if args.seed is not None else random.SystemRandom().randint(0, _MAX_SEED)
    name = f"{slugify(args.prompt)}-{seed}"
    destination: Path = args.out / name
    if destination.exists() or destination.is_symlink():
        if not args.overwrite:
            error(f"{str(destination)!r} exists (pass --overwrite to replace it).")
            return EXIT_USAGE
        if not _is_material_folder(destination):
            error(f"{str(destination)!r} exists and is not a material folder; not replaced.")
            return EXIT_USAGE

    try:
        estimator = load_estimator(args)
    except (ChordWeightsNotFoundError, ChordCheckpointError, EstimatorLoadError) as err:
        error(str(err))
        return EXIT_NO_MODEL
    if estimator.model["name"] == "classic":
        print(
            "chord generate: using the classic estimator (no weights; an analytic estimate, not Chord's quality): "
            f"{estimator.model['why']}",
            file=sys.stderr,
        )
    if args.resolution and args.resolution % estimator.size_multiple:
        error(
            f"--resolution must be 0 or a multiple of {estimator.size_multiple} for this model, got {args.resolution}."
        )
        return EXIT_USAGE
    try:
        generator = load_generator(args, estimator.pipe)
    except ModelLoadError as err:
        error(str(err))
        return EXIT_NO_MODEL

    note(f"generating {name!r} with {args.model_resolved} ({args.steps} steps, {args.size} px, seed {seed})")
    estimator_kwargs = {
        "processing_resolution": estimator.settings["processing_resolution"],
        "tiled": estimator.settings["tiled"],
        "grid_search_view": estimator.settings["grid_search_view"],
    }
    try:
        result = generator(prompt=args.prompt, seed=seed, estimator_kwargs=estimator_kwargs, **kwargs)
        models = {
            "sdxl": args.model_resolved,
            "variant": args.variant if args.variant != "auto" else None,
            "loras": list(args.lora),
            "lora_scale": args.lora_scale if args.lora else None,
            "controlnet": args.controlnet,
            "ip_adapter": args.ip_adapter if args.ip_image is not None else None,
            "estimator": estimator.model,
        }
        result.material.metadata.update(
            name=name,
            subject=args.prompt,
            texture=TEXTURE_NAME,
            generator="chord generate",
            models=models,
            estimation_settings=estimator.settings,
            library_version=__version__,
        )
        args.out.mkdir(parents=True, exist_ok=True)
        write_generation(result, destination, name, args)
    except KeyboardInterrupt:
        print("interrupted; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:  # reported in one line, without a traceback
        error(f"generation failed: {_failure_reason(err)}")
        return EXIT_FAILED
    print(f"written {destination} (mode {result.mode}, seed {seed}) in {time.perf_counter() - started:.1f} s")
    return EXIT_OK
