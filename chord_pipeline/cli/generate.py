"""`chord generate`: a tileable texture from a text prompt with SDXL, then its PBR material, in one folder.

The texture is generated with the stock diffusers SDXL pipelines (`ChordMaterialGenerator`): text to image, or
img2img from `--reference`, inpainting of `--init` where `--mask` is white, or ControlNet following `--control`.
Its material is then estimated with Chord (or the weightless classic estimator, as in `chord estimate`). The result
is `DIR/<prompt slug>-<seed>/`: the Material folder (maps + material.json recording the prompt, seed, mode, models
and settings), `texture.png` (the generated texture) and the `--export` profiles. The material is marked tileable
only when the texture was generated seamless, its own seam score says it tiles, and the estimator is periodic.

Weights: SDXL base is downloaded from the Hugging Face hub on first use (~6.9 GB of fp16 weights; ControlNet
~2.5 GB, IP-Adapter ~0.7 GB, all approximate) unless --model names a local folder; HF_HUB_OFFLINE=1 uses the cache
only.

Exit codes: 0 written, 1 the generation or writing failed, 2 usage error, 3 a model could not be loaded.
"""

from __future__ import annotations

import argparse
import random
import re
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..utils.hub import DEFAULT_IP_ADAPTER, IP_ADAPTER_SUBFOLDER, IP_ADAPTER_WEIGHTS
from ..utils.hub import DEFAULT_SDXL_MODEL as DEFAULT_MODEL
from ..utils.hub import SDXL_MODEL_ENV as MODEL_ENV
from .common import CommandError, Console, ExitCode, UsageError, estimator_from_args, write_line
from .options import (
    add_device_arguments,
    add_estimator_arguments,
    add_output_arguments,
    check_output_options,
    command_parser,
    int_at_least,
)

if TYPE_CHECKING:
    import PIL.Image

    from ..materials import Material
    from ..materials.tiling import TilingDecision

TEXTURE_NAME = "texture.png"
_MAX_SEED = 2**32 - 1
_SLUG_LENGTH = 48
# The generator's argument behind each option, so that the library's checks speak in options.
OPTION_OF_ARGUMENT: dict[str, str] = {
    "prompt": "PROMPT",
    "negative_prompt": "--negative-prompt",
    "template": "--template",
    "seed": "--seed",
    "num_inference_steps": "--steps",
    "guidance_scale": "--guidance",
    "height": "--size",
    "width": "--size",
    "reference_image": "--reference",
    "strength": "--strength",
    "init_image": "--init",
    "mask": "--mask",
    "control_image": "--control",
    "controlnet_conditioning_scale": "--control-scale",
    "ip_adapter_image": "--ip-image",
    "ip_adapter_scale": "--ip-scale",
}


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    summary = "generate a tileable texture from a prompt with SDXL and estimate its PBR material"
    parser = command_parser(subparsers, "generate", summary, __doc__)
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
    add_estimator_arguments(
        parser.add_argument_group("material estimation (as chord estimate)"),
        "processing resolution of the estimation; 0 = the texture's size",
    )
    add_device_arguments(
        parser.add_argument_group("device"),
        "weights dtype of SDXL and Chord; auto = bfloat16 on CUDA and on CPUs with native bfloat16, else float32",
    )
    add_output_arguments(parser, per_input=False)
    parser.set_defaults(run=run)


# ----------------------------------------------------------------------------------------------------- helpers


def slugify(text: str, length: int = _SLUG_LENGTH) -> str:
    """A folder-name slug of the prompt: lower-case ASCII letters and digits joined by '-', at most `length` long."""
    slug = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    if len(slug) > length:
        slug = slug[:length].rsplit("-", 1)[0] if "-" in slug[:length] else slug[:length]
    return slug.strip("-") or "texture"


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


def usage_error(error: ValueError) -> UsageError:
    """The library's argument error, said in terms of this command's options (`--size` for `height`, ...)."""
    message = str(error)
    named = re.search(r"`(\w+)`", message)
    option = OPTION_OF_ARGUMENT.get(named.group(1)) if named else None
    return UsageError(f"{option}: {message}" if option else message)


def record_tiling(material: Material, texture: PIL.Image.Image, periodic_estimate: bool) -> TilingDecision:
    """Marks `material` tileable only when its maps tile (the texture was generated seamless, so the material came
    out `tileable`; the texture's own seam score says it tiles; the estimator is periodic) and records the texture's
    tiling in its metadata, as `chord estimate` records an input's. Returns the decision about the texture."""
    from ..materials.tiling import decide_tiling
    from ..utils.image_ops import to_image_tensor

    tiling = decide_tiling(to_image_tensor(texture, "texture"))
    material.tileable = material.tileable and tiling.tiles and periodic_estimate
    material.metadata["tiling"] = {**tiling.record(), "periodic_estimate": periodic_estimate}
    return tiling


def _validate(args: argparse.Namespace) -> dict[str, Any]:
    """What the generator cannot know (which options go together, readable files); returns its keyword arguments.

    The values themselves (sizes, strength, seed, the prompt template, ...) are checked by the library's
    `ChordMaterialGenerator.generate_texture`, whose errors `usage_error` turns into this command's terms.
    Raises `UsageError`.
    """
    from ..pipelines.generation.prompts import TEXTURE_PROMPT_TEMPLATE
    from ..utils.image_ops import resize_periodic

    if args.control is not None and not args.controlnet:
        raise UsageError("--control needs --controlnet (the ControlNet model to follow it with).")
    if args.controlnet and args.control is None:
        raise UsageError("--controlnet needs --control (the condition image).")
    if args.ip_scale < 0:
        raise UsageError(f"--ip-scale must be non-negative, got {args.ip_scale}.")
    check_output_options(args)

    template = None if args.no_template else (args.template if args.template is not None else TEXTURE_PROMPT_TEMPLATE)
    kwargs: dict[str, Any] = {
        "negative_prompt": args.negative_prompt,
        "template": template,
        "num_inference_steps": args.steps,
        "guidance_scale": args.guidance,
        "height": args.size,
        "width": args.size,
        "seamless": not args.no_seamless,
        "reference_image": _load_image_option("--reference", args.reference),
        "init_image": _load_image_option("--init", args.init),
        "mask": _load_image_option("--mask", args.mask, channels=1),
    }
    if kwargs["mask"] is not None:
        kwargs["mask"] = kwargs["mask"][0, 0]
    if args.strength is not None:
        kwargs["strength"] = args.strength
    if args.control is not None:
        control = _load_image_option("--control", args.control)
        kwargs.update(
            control_image=resize_periodic(control, (args.size, args.size), "bicubic").clamp(0, 1),
            controlnet_conditioning_scale=args.control_scale,
        )
    if args.ip_image is not None:
        kwargs.update(ip_adapter_image=_load_image_option("--ip-image", args.ip_image), ip_adapter_scale=args.ip_scale)
    return kwargs


# ------------------------------------------------------------------------------------------------------- run


def run(args: argparse.Namespace) -> int:
    from ..loading import load_generator, resolve_sdxl_model
    from ..utils.hub import ModelLoadError
    from ..utils.version import __version__
    from .writing import destination_problem, failure_reason, write_material

    started = time.perf_counter()
    console = Console("chord generate", args.quiet)
    note, error = console.note, console.error
    try:
        kwargs = _validate(args)
    except UsageError as err:
        error(str(err))
        return ExitCode.USAGE
    model = resolve_sdxl_model(args.model)
    seed = args.seed if args.seed is not None else random.SystemRandom().randint(0, _MAX_SEED)
    name = f"{slugify(args.prompt)}-{seed}"
    destination: Path = args.out / name
    problem = destination_problem(destination, args.overwrite)
    if problem is not None:
        error(f"{problem[1]}.")
        return ExitCode.USAGE

    try:
        estimator = estimator_from_args(args, "chord generate")
        generator = load_generator(
            model,
            estimator=estimator.pipe,
            controlnet=args.controlnet,
            loras=args.lora,
            lora_scale=args.lora_scale,
            ip_adapter=args.ip_adapter if args.ip_image is not None else None,
            variant=args.variant,
            device=args.device_resolved,
            dtype=args.dtype_resolved,
            progress_bar=not args.quiet,
        )
    except CommandError as err:
        error(str(err))
        return err.code
    except ModelLoadError as err:
        error(str(err))
        return ExitCode.NO_MODEL

    note(f"generating {name!r} with {model} ({args.steps} steps, {args.size} px, seed {seed})")
    try:
        result = generator(prompt=args.prompt, seed=seed, estimator_kwargs=estimator.call_kwargs, **kwargs)
    except ValueError as err:  # the library's argument checks
        error(str(usage_error(err)))
        return ExitCode.USAGE
    except KeyboardInterrupt:
        write_line("interrupted; nothing written")
        return ExitCode.INTERRUPTED
    except Exception as err:  # reported in one line, without a traceback
        error(f"generation failed: {failure_reason(err)}")
        return ExitCode.FAILED
    models = {
        "sdxl": model,
        "variant": args.variant if args.variant != "auto" else None,
        "loras": list(args.lora),
        "lora_scale": args.lora_scale if args.lora else None,
        "controlnet": args.controlnet,
        "ip_adapter": args.ip_adapter if args.ip_image is not None else None,
        "estimator": estimator.model,
    }
    tiling = record_tiling(result.material, result.texture, estimator.tileable)
    if not tiling.tiles:
        note(f"note: the texture does not tile (seam score {tiling.seam_score:.1f}); its material is not tileable")
    result.material.metadata.update(
        name=name,
        subject=args.prompt,
        texture=TEXTURE_NAME,
        generator="chord generate",
        models=models,
        estimation_settings=estimator.settings,
        estimation_options=estimator.options,
        library_version=__version__,
    )
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        write_material(
            result.material,
            destination,
            name,
            args.formats,
            args.export,
            extra=lambda folder: result.texture.save(folder / TEXTURE_NAME),
        )
    except KeyboardInterrupt:
        write_line("interrupted; nothing written")
        return ExitCode.INTERRUPTED
    except Exception as err:
        error(f"generation failed: {failure_reason(err)}")
        return ExitCode.FAILED
    print(f"written {destination} (mode {result.mode}, seed {seed}) in {time.perf_counter() - started:.1f} s")
    return ExitCode.OK
