"""What every `chord` subcommand's run shares: exit codes, the usage and command errors, its messages, and loading
the estimator from the model options (the options themselves are built in `cli/options.py`)."""

from __future__ import annotations

import argparse
import enum
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..loading import LoadedEstimator


class ExitCode(enum.IntEnum):
    """The exit status of every `chord` command."""

    OK = 0
    FAILED = 1  # some inputs failed (the others were written)
    USAGE = 2  # bad options or nothing to do
    NO_MODEL = 3  # a model could not be loaded
    INTERRUPTED = 130


EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_NO_MODEL, EXIT_INTERRUPTED = (
    ExitCode.OK,
    ExitCode.FAILED,
    ExitCode.USAGE,
    ExitCode.NO_MODEL,
    ExitCode.INTERRUPTED,
)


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


def estimator_from_args(args: argparse.Namespace, prog: str, **options) -> LoadedEstimator:
    """`load_estimator` from the model options; says so when the classic estimator is used (even with `--quiet`).

    `options` are the further `load_estimator` arguments the command has (padding, tiled, ...); those of
    `add_estimator_arguments` (`--estimator`, `--checkpoint`, `--pretrained`, `--resolution`, `--ao-strength`) are
    read here.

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
            ambient_occlusion_strength=args.ao_strength,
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
