"""What every `chord` subcommand shares: exit codes, the usage and command errors, argument types, the option
groups of the model and the output, and loading the estimator from those options."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..loading import LoadedEstimator

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_NO_MODEL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class UsageError(Exception):
    """Bad options or nothing to do (exit code 2)."""


class Console:
    """A command's messages on stderr: notes (silenced by `--quiet`, printed above any progress bar) and errors."""

    def __init__(self, prog: str, quiet: bool = False):
        self.prog = prog
        self.quiet = quiet

    def note(self, message: str) -> None:
        if not self.quiet:
            from tqdm import tqdm

            tqdm.write(message, file=sys.stderr)

    def error(self, message: str) -> None:
        print(f"{self.prog}: error: {message}", file=sys.stderr)


class CommandError(Exception):
    """A command stops with `code` and prints `message` as its error."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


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


def add_output_arguments(parser, formats_help: str, export_help: str, overwrite_help: str, quiet_help: str) -> None:
    """The `output` group of the commands that write material folders: formats, exports, overwrite, quiet."""
    output = parser.add_argument_group("output")
    output.add_argument(
        "--formats", nargs="+", choices=("png", "exr"), default=["png"], metavar="FORMAT", help=formats_help
    )
    choices = export_choices()
    output.add_argument(
        "--export",
        action="append",
        choices=choices,
        default=[],
        metavar="PROFILE",
        help=f"{', '.join(choices)}: {export_help}",
    )
    output.add_argument("--overwrite", action="store_true", help=overwrite_help)
    output.add_argument("--quiet", action="store_true", help=quiet_help)


def add_estimator_arguments(group, resolution_help: str) -> None:
    """`--estimator`, `--checkpoint` / `--pretrained` and `--resolution`: which estimator makes the material."""
    from ..loading import CHECKPOINT_ENV, ESTIMATOR_CHOICES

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


def estimator_from_args(args: argparse.Namespace, prog: str, **options) -> LoadedEstimator:
    """`load_estimator` from the model options; says so when the classic estimator is used (even with `--quiet`).

    `options` are the further `load_estimator` arguments the command has (padding, tiled, ...).

    Raises:
        CommandError: The model could not be loaded (exit 3), or `--resolution` does not fit it (exit 2).
    """
    from ..loading import EstimatorLoadError, load_estimator
    from ..models.official_checkpoint import ChordCheckpointError, ChordWeightsNotFoundError

    try:
        estimator = load_estimator(
            choice=args.estimator,
            checkpoint=args.checkpoint,
            pretrained=args.pretrained,
            device=args.device_resolved,
            dtype=args.dtype_resolved,
            processing_resolution=args.resolution,
            choice_label="--estimator classic",
            **options,
        )
    except (ChordWeightsNotFoundError, ChordCheckpointError, EstimatorLoadError) as err:
        raise CommandError(EXIT_NO_MODEL, str(err)) from err
    if estimator.name == "classic":
        # Said even with --quiet: the materials are a rough analytic estimate, not Chord's.
        print(
            f"{prog}: using the classic estimator (no weights; an analytic estimate, not Chord's quality): "
            f"{estimator.why}",
            file=sys.stderr,
        )
    if args.resolution and args.resolution % estimator.size_multiple:
        multiple = estimator.size_multiple
        message = f"--resolution must be 0 or a multiple of {multiple} for this model, got {args.resolution}."
        raise CommandError(EXIT_USAGE, message)
    return estimator
