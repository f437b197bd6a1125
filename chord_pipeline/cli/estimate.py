"""`chord estimate`: PBR materials from texture images with the Chord model, one material folder per image.

Inputs are image files, folders (their images; `--recursive` descends) and glob patterns (quoted patterns are
expanded here, `**` included). Each image becomes `DIR/<image name>/` in the Material layout (maps + material.json
recording the source, model and settings), plus the engine exports asked for with `--export`.

Tiling: each input's own seam score is measured (about 1 for a texture that tiles, well above for a photo or crop
that does not). An input that does not tile is estimated without wrap-around and its material.json says
`"tileable": false`; `--make-tileable` makes it tileable first instead, so its material tiles. `--tileable yes|no`
says for every input whether it tiles instead of measuring it.

Corrections: `--adjust KEY=VALUE` (repeatable) and `--adjust-settings FILE` correct each material before it is
written (`chord adjust --help` lists the settings); the folder then also keeps the unadjusted maps in `source/`,
so that `chord adjust` can change the corrections later.

Several processes or GPUs: `accelerate launch [accelerate options] -m chord_pipeline estimate IMAGES --out DIR ...`
(the usual accelerate config, e.g. `--multi_gpu --num_processes 4`, or several machines sharing the folders; on
CPUs `ACCELERATE_USE_CPU=1 accelerate launch --multi_gpu --num_processes 2 -m chord_pipeline estimate ...`). The
main process lists the inputs (without opening them) and names the outputs as a single run would; process i of n
then reads and estimates inputs i, i+n, i+2n, ... of the sorted list with the model loaded once on its own device
(`--device auto` is the process's device). Instead of a progress bar each process prints a line per input it is
done with, labelled `process I of N`; the main process prints one summary of all of them, and every process exits
with the code of the whole batch. Plain `chord estimate` runs as one process and does not use accelerate.

Exit codes: 0 all written (or skipped because they exist), 1 some images failed, 2 usage error or nothing to do,
3 the model could not be loaded (weights missing or not a Chord checkpoint).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .common import CommandError, Console, ExitCode, Processes, UsageError, estimator_from_args
from .inputs import INPUT_EXTENSIONS, Inputs, collect_images, name_clashes, output_names, process_share
from .options import (
    add_adjustment_arguments,
    add_device_arguments,
    add_estimator_arguments,
    add_output_arguments,
    adjustments_from_args,
    check_output_options,
    command_parser,
)

__all__ = [
    "INPUT_EXTENSIONS",
    "Inputs",
    "ShareReport",
    "add_parser",
    "batch_summary",
    "collect_images",
    "output_names",
    "run",
]

PADDING_CHOICES: tuple[str, ...] = ("seamless", "zeros", "circular")
GRID_SEARCH_VIEW_CHOICES: tuple[str, ...] = ("perspective", "orthographic")
# `--tileable` and the `tileable` setting of `load_estimator` it stands for.
TILEABLE_OPTIONS: dict[str, bool | str] = {"auto": "auto", "yes": True, "no": False}


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from ..materials.tiling import TILEABLE_THRESHOLD

    summary = "estimate PBR materials (basecolor, normal, height, roughness, metalness) from texture images"
    parser = command_parser(subparsers, "estimate", summary, __doc__)
    parser.add_argument(
        "images", nargs="+", metavar="IMAGES", help="image files, folders and glob patterns (quote them: '*.png')"
    )
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="DIR",
        help="output folder; one material folder DIR/<image name>/ per image",
    )
    parser.add_argument("--recursive", action="store_true", help="look for images in sub-folders of folders too")
    model = parser.add_argument_group("model and settings")
    add_estimator_arguments(model, "processing resolution (longer edge); 0 = the image's native size")
    model.add_argument(
        "--base-config",
        type=Path,
        metavar="DIR",
        help="folder of unet/vae/text_encoder configs for --checkpoint (default: SD 2.1)",
    )
    model.add_argument(
        "--tiled", action="store_true", help="estimate large images at native size in tiles of --resolution"
    )
    model.add_argument(
        "--padding",
        choices=PADDING_CHOICES,
        help="convolution padding: seamless (maps tile), zeros (the reference demo), circular (the reference "
        "ComfyUI node) (default: seamless; with --pretrained, the folder's own setting)",
    )
    model.add_argument(
        "--grid-search-view",
        choices=GRID_SEARCH_VIEW_CHOICES,
        help="camera of the roughness/metalness grid search (default: the model's, perspective)",
    )
    add_device_arguments(
        model, "weights dtype; auto = bfloat16 on CUDA and on CPUs with native bfloat16, else float32"
    )
    tiling = parser.add_argument_group("tiling (inputs that do not tile)")
    tiling.add_argument(
        "--tileable",
        choices=tuple(TILEABLE_OPTIONS),
        default="auto",
        help=f"whether the inputs tile: auto = measure each input's own seam score (it tiles below "
        f"{TILEABLE_THRESHOLD:g}); one that does "
        "not is estimated without wrap-around (mirrored borders, or the reference's zero padding for Chord) and "
        "its material is marked not tileable; yes / no = treat every input as tiling / not tiling "
        "(default: %(default)s)",
    )
    tiling.add_argument(
        "--make-tileable",
        action="store_true",
        help="make an input that does not tile tileable before estimating it (a light falloff across it evened "
        "out, the detail across its borders replaced by its centre's along minimum-error seams; same size and "
        "scale), so that its material tiles",
    )
    add_adjustment_arguments(parser.add_argument_group("corrections (applied to each material before it is written)"))
    add_output_arguments(parser, per_input=True)
    parser.set_defaults(run=run)


def _validate(args: argparse.Namespace) -> None:
    """Option checks that need no model; sets `device_resolved`, `dtype_resolved`. Raises `UsageError`."""
    if args.tiled and args.resolution == 0:
        raise UsageError("--tiled needs a tile size: give --resolution N > 0 (0 means the native size, untiled).")
    if args.pretrained is not None and args.base_config is not None:
        raise UsageError("--base-config applies to --checkpoint; a --pretrained folder carries its own configs.")
    if args.base_config is not None and not args.base_config.expanduser().is_dir():
        raise UsageError(f"--base-config {str(args.base_config)!r} is not a folder.")
    if args.make_tileable and args.tileable == "yes":
        raise UsageError("--make-tileable does nothing with --tileable yes (every input is taken to tile already).")
    args.adjustments_resolved = adjustments_from_args(args)
    check_output_options(args)


def tiling_note(name: str, tiling: dict) -> str | None:
    """What to tell the user about how an input's tiling was handled (`material.metadata["tiling"]`), if anything."""
    score = f"seam score {tiling['input_seam_score']:.1f}"
    if tiling["made_tileable"]:
        return f"{name}: does not tile ({score}); made tileable before estimating it"
    if not tiling["input_tileable"]:
        measured = tiling["judged"] == "measured"
        judged = f"does not tile ({score})" if measured else f"taken not to tile (--tileable no, {score})"
        return (
            f"{name}: {judged}: estimated without wrap-around, material not tileable (--make-tileable makes it "
            "tileable)"
        )
    if tiling["judged"] == "given" and tiling["input_seam_score"] >= tiling["threshold"]:
        return f"{name}: taken to tile (--tileable yes), though its {score} says it does not"
    return None


@dataclass
class ShareReport:
    """What one process did with its share of the inputs; the inputs are numbered in the sorted list."""

    process: int = 0
    written: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)  # their folder exists (no --overwrite)
    failed: list[tuple[int, str]] = field(default_factory=list)  # (input, reason)
    not_tiling: int = 0  # written inputs that did not tile; of those, made tileable:
    made_tileable: int = 0
    interrupted: bool = False

    def counts(self) -> str:
        """`N written, N skipped, N failed`."""
        return f"{len(self.written)} written, {len(self.skipped)} skipped, {len(self.failed)} failed"


def batch_failures(inputs: Inputs, reports: Sequence[ShareReport]) -> list[tuple[str, str]]:
    """`(source, reason)` of every failure: the arguments naming nothing, then the failed inputs in sorted order."""
    failed = sorted(failure for report in reports for failure in report.failed)
    missing = [(argument, "no such file or folder") for argument in inputs.missing]
    return missing + [(str(inputs.images[index]), reason) for index, reason in failed]


def batch_summary(inputs: Inputs, reports: Sequence[ShareReport], out: Path, elapsed: float) -> str:
    """The summary printed at the end of the batch (of all processes' `reports`), failures listed."""
    failures = batch_failures(inputs, reports)
    written = sum(len(report.written) for report in reports)
    skipped = sum(len(report.skipped) for report in reports)
    not_tiling = sum(report.not_tiling for report in reports)
    made_tileable = sum(report.made_tileable for report in reports)
    summary = f"{written} written, {skipped} skipped, {len(failures)} failed in {elapsed:.1f} s; output folder: {out}"
    if not_tiling:
        summary += (
            f"; {not_tiling} did not tile ({made_tileable} made tileable, "
            f"{not_tiling - made_tileable} written as not tileable)"
        )
    if any(report.interrupted for report in reports):
        summary = f"interrupted after {summary}"
    if len(reports) > 1:
        summary += "\nby process: " + "; ".join(f"{report.process}: {report.counts()}" for report in reports)
    if failures:
        summary += "\nfailed:" + "".join(f"\n  {source}: {reason}" for source, reason in failures)
    return summary


def batch_exit_code(inputs: Inputs, reports: Sequence[ShareReport]) -> ExitCode:
    """The exit code of the batch (the same on every process)."""
    if any(report.interrupted for report in reports):
        return ExitCode.INTERRUPTED
    return ExitCode.FAILED if batch_failures(inputs, reports) else ExitCode.OK


def run(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    processes = Processes.from_environment()  # accelerate is imported only under `accelerate launch`
    try:
        return estimate_share(args, processes, started)
    finally:
        processes.close()


def estimate_share(args: argparse.Namespace, processes: Processes, started: float) -> int:
    """Runs the command in one of its `processes`: this process's share of the inputs, then (main process) the
    summary of all of them. Returns the exit code of the whole batch, the same on every process."""
    from tqdm import tqdm

    console = Console("chord estimate", args.quiet)
    several = processes.count > 1

    def share_note(message: str) -> None:
        console.note(f"{processes.label}: {message}" if several else message)

    args.device = processes.device_for(args.device)
    problem, inputs = _list_inputs(args, processes, console)
    if (code := _first_problem(processes, console, problem)) is not None:
        return code
    inputs = processes.broadcast(inputs)
    names = output_names(inputs.images)  # from the whole list, so a launch names the outputs as one process does
    if processes.is_main:
        for message in name_clashes(inputs.images, names):
            console.note(f"note: {message}")
    estimator, problem = _estimator(args, processes)
    if (code := _first_problem(processes, console, problem)) is not None:
        return code

    report = ShareReport(processes.index)
    share = process_share(range(len(inputs.images)), processes.index, processes.count)
    progress = tqdm(share, desc="estimate", unit="image", disable=args.quiet or several, file=sys.stderr, leave=False)
    try:
        for index in progress:
            image_path = inputs.images[index]
            progress.set_postfix_str(names[image_path], refresh=False)
            _estimate_input(args, estimator, image_path, names[image_path], index, report, share_note, several)
    except KeyboardInterrupt:
        report.interrupted = True
    finally:
        progress.close()

    reports = processes.gather(report)
    if processes.is_main:
        print(batch_summary(inputs, reports, args.out, time.perf_counter() - started))
    return batch_exit_code(inputs, reports)


def _first_problem(processes: Processes, console: Console, problem: tuple[ExitCode, str] | None) -> int | None:
    """The exit code of the first process's problem (every process calls this; the main one prints it), or None."""
    problem = processes.first_problem(problem)
    if problem is None:
        return None
    if processes.is_main:
        console.error(problem[1])
    return problem[0]


def _list_inputs(
    args: argparse.Namespace, processes: Processes, console: Console
) -> tuple[tuple[ExitCode, str] | None, Inputs | None]:
    """The checked arguments and (main process) the inputs, or the problem that stops the command."""
    try:
        _validate(args)
    except UsageError as err:
        return (ExitCode.USAGE, str(err)), None
    if not processes.is_main:  # the main process lists the inputs, for all of them
        return None, None
    inputs = collect_images(args.images, recursive=args.recursive, exclude=args.out)
    for message in inputs.notes:
        console.note(f"note: {message}")
    if not inputs.images:
        details = [f"no such file or folder: {missing!r}" for missing in inputs.missing] + inputs.notes
        return (ExitCode.USAGE, "no input images to process" + "".join(f"\n  {line}" for line in details)), inputs
    return None, inputs


def _estimator(args: argparse.Namespace, processes: Processes):
    """The estimator the arguments ask for, or the problem that stops the command."""
    try:
        estimator = estimator_from_args(
            args,
            "chord estimate",
            announce=processes.is_main,
            base_config=args.base_config,
            padding=args.padding,
            tiled=args.tiled,
            grid_search_view=args.grid_search_view,
            tileable=TILEABLE_OPTIONS[args.tileable],
            make_tileable=args.make_tileable,
        )
    except CommandError as err:
        return None, (err.code, str(err))
    return estimator, None


def _estimate_input(
    args: argparse.Namespace,
    estimator,
    image_path: Path,
    name: str,
    index: int,
    report: ShareReport,
    share_note: Callable[[str], None],
    several: bool,
) -> None:
    """Estimates and writes one input into `args.out / name`, recording the outcome in `report`: a failure is
    reported (with its reason) and never stops the batch."""
    from ..io.images import load_image
    from ..utils.validation import MIN_TEXTURE_SIDE
    from ..utils.version import __version__
    from .writing import destination_problem, failure_reason, write_material

    destination = args.out / name
    blocked = destination_problem(destination, args.overwrite)
    if blocked is not None:
        kind, message = blocked
        if kind == "skip":
            share_note(f"skipped {str(image_path)!r}: {message}")
            report.skipped.append(index)
        else:
            report.failed.append((index, message))
            if several:
                share_note(f"failed {str(image_path)!r}: {message}")
        return
    try:
        image = load_image(image_path, min_size=MIN_TEXTURE_SIDE)
        metadata = {
            "name": name,
            "source": str(image_path.resolve()),
            "estimator": "chord estimate",
            "model": estimator.model,
            "settings": estimator.settings,
            "library_version": __version__,
        }
        material = estimator.estimate(image, metadata)
        if args.adjustments_resolved is not None:
            from ..materials.adjust import adjust_material

            material = adjust_material(material, args.adjustments_resolved)
        args.out.mkdir(parents=True, exist_ok=True)
        write_material(material, destination, name, args.formats, args.export)
    except Exception as err:  # one bad image is reported; the others are still written
        reason = failure_reason(err)
        report.failed.append((index, reason))
        if several:
            share_note(f"failed {str(image_path)!r}: {reason}")
        return
    report.written.append(index)
    if several:
        share_note(f"wrote {str(destination)!r} from {str(image_path)!r}")
    tiling = material.metadata["tiling"]
    report.not_tiling += not tiling["input_tileable"]
    report.made_tileable += tiling["made_tileable"]
    message = tiling_note(name, tiling)
    if message is not None:
        share_note(f"note: {message}")
