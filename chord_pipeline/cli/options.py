"""The option groups the `chord` commands share, and their checks: argument types, device, model, output, and the
corrections of the maps (`--adjust`)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from .common import UsageError

# How the output options read for a command that writes one material folder per input, or a single one.
OUTPUT_HELP: dict[bool, dict[str, str]] = {
    True: {
        "formats": "map file formats of the material folder: png, exr or both (default: png)",
        "export": "also write engine exports into DIR/<name>/<profile>/ (glb: DIR/<name>/<name>.glb); repeatable",
        "overwrite": "replace existing material folders",
        "quiet": "no progress bar or notes; only failures and summary",
    },
    False: {
        "formats": "map file formats: png, exr or both (default: png)",
        "export": "also write engine exports into the material folder; repeatable",
        "overwrite": "replace an existing material folder",
        "quiet": "no progress bars or notes",
    },
}


def command_parser(subparsers: argparse._SubParsersAction, name: str, help_text: str, description: str):
    """A subcommand's parser whose `--help` shows `description` (the module docstring) as written."""
    return subparsers.add_parser(
        name, help=help_text, description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )


def int_at_least(minimum: int):
    """An argparse type: an integer no smaller than `minimum`."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value

    return parse


def float_at_least(minimum: float):
    """An argparse type: a finite number no smaller than `minimum`."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        if not math.isfinite(value) or value < minimum:
            raise argparse.ArgumentTypeError(f"must be a finite number of at least {minimum:g}, got {text}")
        return value

    return parse


def export_choices() -> tuple[str, ...]:
    """Engine export profiles plus `glb` (a lone `.glb` file)."""
    from ..materials.export import EXPORT_PROFILES

    return (*EXPORT_PROFILES, "glb")


def add_device_arguments(group, dtype_help: str, device_help: str | None = None) -> None:
    """`--device` and `--dtype` (auto: bfloat16 on CUDA and on CPUs with native bfloat16, else float32)."""
    from ..utils.devices import DTYPES

    group.add_argument(
        "--device",
        default="auto",
        help=device_help or "auto, cpu, cuda, cuda:N, mps, ... (default: %(default)s = cuda, mps, cpu)",
    )
    group.add_argument(
        "--dtype", choices=("auto", *DTYPES), default="auto", help=f"{dtype_help} (default: %(default)s)"
    )


def add_output_arguments(parser, per_input: bool) -> None:
    """The `output` group of the commands that write material folders: formats, exports, overwrite, quiet.

    `per_input`: the command writes one folder per input (`chord estimate`) rather than one (`chord generate`).
    """
    help_text = OUTPUT_HELP[per_input]
    output = parser.add_argument_group("output")
    output.add_argument(
        "--formats", nargs="+", choices=("png", "exr"), default=["png"], metavar="FORMAT", help=help_text["formats"]
    )
    choices = export_choices()
    output.add_argument(
        "--export",
        action="append",
        choices=choices,
        default=[],
        metavar="PROFILE",
        help=f"{', '.join(choices)}: {help_text['export']}",
    )
    output.add_argument("--overwrite", action="store_true", help=help_text["overwrite"])
    output.add_argument("--quiet", action="store_true", help=help_text["quiet"])


def add_estimator_arguments(group, resolution_help: str) -> None:
    """`--estimator`, `--checkpoint` / `--pretrained`, `--resolution` and `--ao-strength`: which estimator makes the
    material, and how."""
    from ..physics.occlusion import DEFAULT_AMBIENT_OCCLUSION_STRENGTH
    from ..utils.hub import CHECKPOINT_ENV, ESTIMATOR_CHOICES

    group.add_argument(
        "--estimator",
        choices=ESTIMATOR_CHOICES,
        default="auto",
        help="chord: the Chord model (weights needed); classic: the analytic estimator (no weights, CPU, rough); "
        "auto: Chord when weights are configured or downloadable, else classic, said in the output (default: auto)",
    )
    source = group.add_mutually_exclusive_group()
    source.add_argument(
        "--checkpoint",
        metavar="FILE_OR_REPO",
        help=f"Chord checkpoint: a local .safetensors file or a hub reference 'owner/repo[/file]' (default: "
        f"${CHECKPOINT_ENV}, else the official gated repository)",
    )
    source.add_argument(
        "--pretrained", type=Path, metavar="DIR", help="a folder written by ChordPipeline.save_pretrained"
    )
    group.add_argument(
        "--resolution",
        type=int_at_least(0),
        default=1024,
        metavar="N",
        help=f"{resolution_help} (default: %(default)s)",
    )
    group.add_argument(
        "--ao-strength",
        type=float_at_least(0.0),
        default=DEFAULT_AMBIENT_OCCLUSION_STRENGTH,
        metavar="X",
        help="strength of the ambient occlusion map computed from the height (not estimated by the network); "
        "0 = no ambient occlusion map (default: %(default)s)",
    )


def check_output_options(args: argparse.Namespace) -> None:
    """The checks of `--out`, `--device`, `--dtype`, `--formats` and `--export` (see `add_output_arguments`) that
    need no model; resolves the device and dtype (`resolve_device_options`). Raises `UsageError`."""
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {str(args.out)!r} exists and is not a folder.")
    resolve_device_options(args)
    args.formats = list(dict.fromkeys(args.formats))
    args.export = list(dict.fromkeys(args.export))


def resolve_device_options(args: argparse.Namespace) -> None:
    """Resolves `--device` / `--dtype` into `args.device_resolved` / `args.dtype_resolved`. Raises `UsageError`."""
    from ..utils.devices import choose_device, resolve_dtype

    try:
        args.device_resolved = choose_device(args.device)
        args.dtype_resolved = resolve_dtype(args.dtype, args.device_resolved)
    except ValueError as err:
        raise UsageError(str(err)) from err


def add_adjustment_arguments(group, settings_option: str = "--adjust-settings") -> None:
    """`--adjust KEY=VALUE` (repeatable) and `settings_option FILE` (a JSON object of settings, or a material.json
    whose recorded adjustments are taken): the corrections `chord_pipeline.materials.adjust.adjust_material` makes."""
    from ..materials.adjust import MaterialAdjustments

    group.add_argument(
        "--adjust",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a correction of the maps, repeatable (e.g. roughness_level=-0.2, metalness=rust_free, "
        f"normal_strength=2); keys: {', '.join(MaterialAdjustments.field_names())}",
    )
    group.add_argument(
        settings_option,
        type=Path,
        metavar="FILE",
        help="corrections from a JSON file: an object of KEY: VALUE, or a material.json (its recorded adjustments); "
        "--adjust values override it",
    )


def read_adjustment_file(path: Path, option: str) -> dict:
    """The settings of an adjustments file (see `add_adjustment_arguments`), checked; a `UsageError` naming `option`
    otherwise."""
    import json

    from ..materials.adjust import MaterialAdjustments
    from ..materials.folder import SIDECAR_FORMAT

    try:
        settings = json.loads(path.expanduser().read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise UsageError(f"{option} {str(path)!r} is not a readable JSON file: {err}") from None
    if isinstance(settings, dict) and settings.get("format") == SIDECAR_FORMAT:
        settings = (settings.get("metadata") or {}).get("adjustments") or {}
        settings = {key: value for key, value in settings.items() if key != "metal_mask"}
    if not isinstance(settings, dict):
        raise UsageError(f"{option} {str(path)!r} must hold a JSON object of settings, got {type(settings).__name__}.")
    try:
        MaterialAdjustments.from_dict(settings)
    except ValueError as err:
        raise UsageError(f"{option} {str(path)!r}: {err}") from None
    return settings


def parse_adjust_options(strings: list[str]) -> dict:
    """The settings of the `--adjust KEY=VALUE` options; a `UsageError` naming `--adjust` for a bad one."""
    from ..materials.adjust import MaterialAdjustments, parse_adjustment_strings

    try:
        settings = parse_adjustment_strings(strings)
        MaterialAdjustments.from_dict(settings)
    except ValueError as err:
        raise UsageError(f"--adjust: {err}") from None
    return settings


def adjustments_from_args(args: argparse.Namespace, settings_option: str = "--adjust-settings"):
    """The `MaterialAdjustments` of `--adjust` and the settings file (the `--adjust` values win), or `None` when
    neither is given. Raises `UsageError`."""
    from ..materials.adjust import MaterialAdjustments

    path = getattr(args, settings_option.lstrip("-").replace("-", "_"))
    if not args.adjust and path is None:
        return None
    settings = read_adjustment_file(path, settings_option) if path is not None else {}
    settings.update(parse_adjust_options(args.adjust))
    try:
        return MaterialAdjustments.from_dict(settings)
    except ValueError as err:
        raise UsageError(f"--adjust and {settings_option} together: {err}") from None
