"""What every `chord` subcommand shares: exit codes, the usage error, argument types."""

from __future__ import annotations

import argparse

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_NO_MODEL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class UsageError(Exception):
    """Bad options or nothing to do (exit code 2)."""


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
    from ..io.export import EXPORT_PROFILES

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
