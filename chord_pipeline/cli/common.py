"""What every `chord` subcommand's run shares: exit codes, the usage and command errors, its messages, loading
the estimator from the model options (the options themselves are built in `cli/options.py`), and the processes a
command runs as (one, or those of an `accelerate launch`)."""

from __future__ import annotations

import argparse
import enum
import os
import sys
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import torch

    from ..loading import LoadedEstimator

# Set in its processes by every form of `accelerate launch`; `WORLD_SIZE` above 1 by torchrun-style launchers.
ACCELERATE_LAUNCH_ENV: tuple[str, ...] = ("ACCELERATE_MIXED_PRECISION", "ACCELERATE_DYNAMO_BACKEND")


class ExitCode(enum.IntEnum):
    """The exit status of every `chord` command."""

    OK = 0
    FAILED = 1  # some inputs failed (the others were written)
    USAGE = 2  # bad options or nothing to do
    NO_MODEL = 3  # a model could not be loaded
    INTERRUPTED = 130


class UsageError(Exception):
    """Bad options or nothing to do (exit code 2)."""


def write_line(message: str) -> None:
    """Writes `message` and its newline to stderr in one call, then flushes.

    The processes of an `accelerate launch` share one stderr. `print` and `tqdm.write` write the text and the newline
    as two calls, which under `PYTHONUNBUFFERED` are two system calls: another process's line can land between them
    and the two run into one. One write of a line shorter than the pipe's atomic size (4096 bytes) never mixes."""
    sys.stderr.write(f"{message}\n")
    sys.stderr.flush()


class Console:
    """A command's messages on stderr: notes (silenced by `--quiet`, printed above any progress bar) and errors,
    each line written whole (`write_line`)."""

    def __init__(self, prog: str, quiet: bool = False):
        self.prog = prog
        self.quiet = quiet

    def note(self, message: str) -> None:
        if not self.quiet:
            from tqdm import tqdm

            with tqdm.external_write_mode(file=sys.stderr):
                write_line(message)

    def error(self, message: str) -> None:
        write_line(f"{self.prog}: error: {message}")


class CommandError(Exception):
    """A command stops with `code` and prints `message` as its error."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


def estimator_from_args(args: argparse.Namespace, prog: str, announce: bool = True, **options) -> LoadedEstimator:
    """`load_estimator` from the model options; says so when the classic estimator is used (even with `--quiet`),
    unless `announce` is false (the processes of a launch other than the main one).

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
        raise CommandError(ExitCode.NO_MODEL, str(err)) from err
    if estimator.name == "classic" and announce:
        # Said even with --quiet: the materials are a rough analytic estimate, not Chord's.
        write_line(
            f"{prog}: using the classic estimator (no weights; an analytic estimate, not Chord's quality): "
            f"{estimator.why}"
        )
    if args.resolution and args.resolution % estimator.size_multiple:
        multiple = estimator.size_multiple
        message = f"--resolution must be 0 or a multiple of {multiple} for this model, got {args.resolution}."
        raise CommandError(ExitCode.USAGE, message)
    return estimator


def launched_by_accelerate(environ: Mapping[str, str] | None = None) -> bool:
    """Whether this process is one started by `accelerate launch` (or a torchrun-style launcher of several).

    Args:
        environ: The environment to read (default: `os.environ`).
    """
    environ = os.environ if environ is None else environ
    if any(name in environ for name in ACCELERATE_LAUNCH_ENV):
        return True
    world_size = environ.get("WORLD_SIZE", "1")
    return world_size.isdigit() and int(world_size) > 1


class Processes:
    """The processes a command runs as: this one alone (a plain run), or those of an `accelerate launch`, each
    with its own device (accelerate's `PartialState`).

    Use `Processes.from_environment()`, which imports accelerate only under a launch. `gather` and `broadcast` are
    collective: every process must call them, in the same order.
    """

    def __init__(self, state: Any = None):
        self._state = state

    @classmethod
    def from_environment(cls) -> Processes:
        """The processes of the launch this process belongs to, or this one alone when it was not launched."""
        if not launched_by_accelerate():
            return cls()
        from accelerate import PartialState
        from accelerate.utils import parse_flag_from_env

        return cls(PartialState(cpu=parse_flag_from_env("ACCELERATE_USE_CPU")))

    @property
    def index(self) -> int:
        """This process's number, 0 for the main one."""
        return 0 if self._state is None else self._state.process_index

    @property
    def count(self) -> int:
        """How many processes run the command."""
        return 1 if self._state is None else self._state.num_processes

    @property
    def is_main(self) -> bool:
        return self.index == 0

    @property
    def label(self) -> str:
        """How this process's messages are labelled: `process I of N`."""
        return f"process {self.index} of {self.count}"

    @property
    def device(self) -> torch.device | None:
        """This process's device under a launch (`None` for a plain run)."""
        return None if self._state is None else self._state.device

    def device_for(self, name: str) -> str:
        """The device a `--device` value means in this process: under a launch, `auto` (and a bare device type
        such as `cuda`, which would put every process on the same GPU) means this process's own device; anything
        else is taken as given."""
        device = self.device
        if device is not None and name in ("auto", device.type):
            return str(device)
        return name

    def gather(self, value: Any) -> list[Any]:
        """`value` of every process, in process order (on every process). `value` must pickle."""
        if self.count == 1:
            return [value]
        from accelerate.utils import gather_object

        return gather_object([value])

    def broadcast(self, value: Any) -> Any:
        """The main process's `value`, on every process (the others' `value` is ignored). `value` must pickle."""
        if self.count == 1:
            return value
        from accelerate.utils import broadcast_object_list

        return broadcast_object_list([value])[0]

    def first_problem(self, problem: tuple[int, str] | None) -> tuple[int, str] | None:
        """The first `(exit code, message)` any process has (processes in order), the same on every process, or
        `None` when none has one: the processes stop together or go on together."""
        return next((found for found in self.gather(problem) if found is not None), None)

    def close(self) -> None:
        """Ends the launch's process group (at the end of the command; nothing to do for a plain run)."""
        if self._state is not None and self.count > 1:
            self._state.destroy_process_group()
