"""`chord estimate`: PBR materials from texture images with the Chord model, one material folder per image.

Inputs are image files, folders (their images; `--recursive` descends) and glob patterns (quoted patterns are
expanded here, `**` included). Each image becomes `DIR/<image name>/` in the Material layout (maps + material.json
recording the source, model and settings), plus the engine exports asked for with `--export`.

Exit codes: 0 all written (or skipped because they exist), 1 some images failed, 2 usage error or nothing to do,
3 the model could not be loaded (weights missing or not a Chord checkpoint).
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import secrets
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from ..io.images import IMAGE_EXTENSIONS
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

# Files picked from folders and glob patterns: what the library writes, plus common formats Pillow reads.
INPUT_EXTENSIONS: tuple[str, ...] = (*IMAGE_EXTENSIONS, ".webp", ".bmp")
PADDING_CHOICES: tuple[str, ...] = ("seamless", "zeros", "circular")
GRID_SEARCH_VIEW_CHOICES: tuple[str, ...] = ("perspective", "orthographic")
CHECKPOINT_ENV = "CHORD_CHECKPOINT"
_GLOB_CHARS = re.compile(r"[*?\[]")


class EstimatorLoadError(Exception):
    """The model could not be loaded for a reason other than the Chord checkpoint errors (exit code 3)."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "estimate",
        help="estimate PBR materials (basecolor, normal, height, roughness, metalness) from texture images",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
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
    model = parser.add_argument_group("model")
    source = model.add_mutually_exclusive_group()
    source.add_argument(
        "--checkpoint",
        metavar="FILE_OR_REPO",
        help=f"Chord checkpoint: a local .safetensors file or a hub reference 'owner/repo[/file]' (default: "
        f"${CHECKPOINT_ENV}, else the official gated repository)",
    )
    source.add_argument(
        "--pretrained", type=Path, metavar="DIR", help="a folder written by ChordPipeline.save_pretrained"
    )
    model.add_argument(
        "--estimator",
        choices=("auto", "chord", "classic"),
        default="auto",
        help="chord: the Chord model (weights needed); classic: the analytic estimator (no weights, CPU, rough); "
        "auto: Chord when weights are configured or downloadable, else classic, said in the output (default: auto)",
    )
    model.add_argument(
        "--base-config",
        type=Path,
        metavar="DIR",
        help="folder of unet/vae/text_encoder configs for --checkpoint (default: SD 2.1)",
    )
    settings = parser.add_argument_group("settings")
    settings.add_argument(
        "--resolution",
        type=int_at_least(0),
        default=1024,
        metavar="N",
        help="processing resolution (longer edge); 0 = the image's native size (default: %(default)s)",
    )
    settings.add_argument(
        "--tiled", action="store_true", help="estimate large images at native size in tiles of --resolution"
    )
    settings.add_argument(
        "--padding",
        choices=PADDING_CHOICES,
        help="convolution padding: seamless (maps tile), zeros (the reference demo), circular (the reference "
        "ComfyUI node) (default: seamless; with --pretrained, the folder's own setting)",
    )
    settings.add_argument(
        "--grid-search-view",
        choices=GRID_SEARCH_VIEW_CHOICES,
        help="camera of the roughness/metalness grid search (default: the model's, perspective)",
    )
    add_device_arguments(
        settings, "weights dtype; auto = bfloat16 on CUDA and on CPUs with native bfloat16, else float32"
    )
    add_output_arguments(
        parser,
        formats_help="map file formats of the material folder: png, exr or both (default: png)",
        export_help="also write engine exports into DIR/<name>/<profile>/ (glb: DIR/<name>/<name>.glb); repeatable",
        overwrite_help="replace existing material folders",
        quiet_help="no progress bar or notes; only failures and summary",
    )
    parser.set_defaults(run=run)


# ----------------------------------------------------------------------------------------------------- inputs


@dataclass
class Inputs:
    """The images to process (de-duplicated, sorted), and what could not be used."""

    images: list[Path] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # arguments naming nothing (errors)
    notes: list[str] = field(default_factory=list)  # patterns or folders that held no image (not errors)


def _is_input_image(path: Path) -> bool:
    return path.is_file() and not path.name.startswith(".") and path.suffix.lower() in INPUT_EXTENSIONS


def _inside(path: Path, folder: Path | None) -> bool:
    return folder is not None and (path == folder or folder in path.parents)


def _folder_images(folder: Path, recursive: bool, exclude: Path | None) -> list[Path]:
    if not recursive:
        return [path for path in folder.iterdir() if _is_input_image(path)]
    found = []
    for root, dirs, files in os.walk(folder):
        root_path = Path(root)
        # Hidden folders (.git, staging folders) and the output folder itself are never read as inputs.
        dirs[:] = [d for d in dirs if not d.startswith(".") and not _inside((root_path / d).resolve(), exclude)]
        found.extend(root_path / name for name in files if _is_input_image(root_path / name))
    return found


def collect_images(arguments: Sequence[str], recursive: bool = False, exclude: Path | None = None) -> Inputs:
    """Expands files, folders and glob patterns into a sorted, de-duplicated list of image files.

    Args:
        arguments: As typed on the command line. A file is taken whatever its extension; folders and patterns
            contribute the files with an image extension (`INPUT_EXTENSIONS`), hidden files excluded.
        recursive: Descend into sub-folders of folder arguments.
        exclude: A folder (the output folder) whose files are never picked from folders or patterns.
    """
    exclude = exclude.resolve() if exclude is not None else None
    inputs = Inputs()
    found: dict[Path, Path] = {}  # resolved -> as found
    for argument in arguments:
        path = Path(argument).expanduser()
        if path.is_file():
            candidates = [path]
        elif path.is_dir():
            candidates = [p for p in _folder_images(path, recursive, exclude) if not _inside(p.resolve(), exclude)]
            if not candidates:
                inputs.notes.append(f"folder {argument!r} holds no image files ({', '.join(INPUT_EXTENSIONS)})")
        elif _GLOB_CHARS.search(argument):
            matches = [Path(match) for match in glob.glob(os.path.expanduser(argument), recursive=True)]
            candidates = []
            for match in matches:
                if match.is_dir() and recursive:
                    candidates.extend(_folder_images(match, recursive, exclude))
                elif _is_input_image(match):
                    candidates.append(match)
            candidates = [p for p in candidates if not _inside(p.resolve(), exclude)]
            if not candidates:
                inputs.notes.append(f"pattern {argument!r} matched no image files")
        else:
            inputs.missing.append(argument)
            continue
        for candidate in candidates:
            found.setdefault(candidate.resolve(), candidate)
    inputs.images = [found[key] for key in sorted(found, key=lambda p: (str(p).casefold(), str(p)))]
    return inputs


def output_names(images: Sequence[Path]) -> dict[Path, str]:
    """A distinct output folder name per image: its stem, or `stem-2`, `stem-3`, ... when stems clash.

    Images are named in the given (sorted) order, so the result is deterministic; names compare case-insensitively
    (two folders `Wood` and `wood` would be one folder on macOS and Windows), and a suffixed name never takes a
    stem that another input has.
    """
    taken = {image.stem.casefold() for image in images}
    used: set[str] = set()
    names: dict[Path, str] = {}
    for image in images:
        name = image.stem
        if name.casefold() in used:
            number = 2
            while f"{image.stem}-{number}".casefold() in taken | used:
                number += 1
            name = f"{image.stem}-{number}"
        used.add(name.casefold())
        names[image] = name
    return names


def _export_name(name: str) -> str:
    """A file-name stem `export_material` accepts (letters, digits, '.', '_', '-', spaces; starting alphanumeric)."""
    safe = re.sub(r"[^A-Za-z0-9._ -]+", "_", name).strip(" .-_")
    return safe or "material"


# ------------------------------------------------------------------------------------------------ the model


@dataclass
class Estimator:
    """A loaded estimator: `estimate(image, metadata)` turns one `[1, 3, H, W]` image into a `Material`.

    `model` and `settings` go into each material's metadata. Another estimator (a classic, model-free one) can be
    returned by `load_estimator` with the same interface.
    """

    pipe: Any
    model: dict[str, Any]
    settings: dict[str, Any]
    size_multiple: int
    tileable: bool

    def estimate(self, image: torch.Tensor, metadata: dict[str, Any]) -> Any:
        output = self.pipe(
            image,
            processing_resolution=self.settings["processing_resolution"],
            tiled=self.settings["tiled"],
            grid_search_view=self.settings["grid_search_view"],
            output_type="pt",
        )
        metadata = {**metadata, "light_direction": [float(v) for v in output.light_direction[0].tolist()]}
        return output.to_materials(tileable=self.tileable, metadata=metadata)[0]


def load_estimator(args: argparse.Namespace) -> Estimator:
    """Loads the Chord pipeline named by the options, on the chosen device and dtype.

    Raises:
        ChordWeightsNotFoundError: The checkpoint cannot be found or downloaded (the message says how to get it).
        ChordCheckpointError: The file is not a Chord checkpoint.
        EstimatorLoadError: Anything else that prevents loading (a bad `--pretrained` folder, an unreadable file).
    """
    from ..models.configs import CHORD_HUB_REPO
    from ..models.official_checkpoint import ChordCheckpointError, ChordWeightsNotFoundError, resolve_checkpoint
    from ..pipelines.chord import ChordPipeline

    device = getattr(args, "device_resolved", None) or choose_device(args.device)
    dtype = getattr(args, "dtype_resolved", None) or resolve_dtype(args.dtype, device)
    estimator_choice = getattr(args, "estimator", "auto")
    configured = args.pretrained is not None or args.checkpoint or os.environ.get(CHECKPOINT_ENV)
    if estimator_choice == "classic":
        return classic_estimator(args, "--estimator classic")
    if estimator_choice == "auto" and not configured:
        # Nothing named: the official weights if the hub (or its cache) has them for this user, else the classic
        # estimator, and the output says which and why.
        try:
            resolve_checkpoint(None)
        except ChordWeightsNotFoundError as err:
            return classic_estimator(args, f"no Chord weights are configured or available ({err})")
    try:
        if args.pretrained is not None:
            folder: Path = args.pretrained.expanduser()
            if not (folder / "model_index.json").is_file():
                raise EstimatorLoadError(
                    f"--pretrained {str(folder)!r} is not a folder written by ChordPipeline.save_pretrained "
                    "(it has no model_index.json)."
                )
            pipe = ChordPipeline.from_pretrained(str(folder), torch_dtype=dtype)
            if args.padding is not None:
                pipe.set_padding(args.padding)
            model = {"name": "chord", "pretrained": str(folder.resolve())}
        else:
            reference = args.checkpoint or os.environ.get(CHECKPOINT_ENV) or None
            path = resolve_checkpoint(reference)  # before the model is built: a missing file fails fast
            pipe = ChordPipeline.from_official_checkpoint(
                path, base_config=args.base_config, torch_dtype=dtype, padding=args.padding or "seamless"
            )
            local = Path(reference).expanduser() if reference else None
            shown = str(local.resolve()) if local is not None and local.is_file() else (reference or CHORD_HUB_REPO)
            model = {"name": "chord", "checkpoint": shown}
            if args.base_config is not None:
                model["base_config"] = str(args.base_config.resolve())
    except (ChordWeightsNotFoundError, ChordCheckpointError, EstimatorLoadError):
        raise
    except Exception as err:  # a folder diffusers cannot read, a corrupt file, a failed import
        raise EstimatorLoadError(f"Could not load the Chord model: {type(err).__name__}: {err}") from err
    pipe = pipe.to(device)
    pipe.set_progress_bar_config(disable=True)
    settings = {
        "processing_resolution": args.resolution,
        "padding": pipe.config.padding,
        "tiled": args.tiled,
        "dtype": str(dtype).removeprefix("torch."),
        "device": str(device),
        "grid_search_view": args.grid_search_view or pipe.config.grid_search_view,
    }
    return Estimator(
        pipe=pipe,
        model=model,
        settings=settings,
        size_multiple=pipe.size_multiple,
        tileable=pipe.config.padding == "seamless",
    )


def classic_estimator(args: argparse.Namespace, reason: str) -> Estimator:
    """The analytic estimator (no weights), with the reason it is used recorded for the output."""
    from ..pipelines.classic import ClassicChordEstimator
    from ..pipelines.classic.estimator import MODEL_NAME

    tileable = (args.padding or "seamless") == "seamless"
    pipe = ClassicChordEstimator(tileable=tileable)
    settings = {
        "processing_resolution": args.resolution,
        "padding": "periodic" if tileable else "mirror",
        "tiled": False,
        "dtype": "float32",
        "device": "cpu",
        "grid_search_view": args.grid_search_view or "perspective",
    }
    model = {"name": "classic", "description": MODEL_NAME, "why": reason}
    return Estimator(pipe=pipe, model=model, settings=settings, size_multiple=1, tileable=tileable)


# ------------------------------------------------------------------------------------------------ writing


def _is_material_folder(path: Path) -> bool:
    from ..material import SIDECAR_NAME

    return path.is_dir() and not path.is_symlink() and ((path / SIDECAR_NAME).is_file() or not any(path.iterdir()))


def write_material(material: Any, destination: Path, name: str, args: argparse.Namespace) -> None:
    """Saves the material folder with its exports, all or nothing: everything is written to a hidden staging folder
    beside `destination`, which then replaces it (the old folder is kept if anything fails)."""
    from ..io.export import export_material
    from ..io.gltf import export_glb
    from ..material import publish_folder

    staging = destination.with_name(f".{destination.name}.partial-{secrets.token_hex(6)}")
    try:
        material.save(staging, formats=tuple(args.formats))
        export_stem = _export_name(name)
        for profile in args.export:
            if profile == "glb":
                export_glb(material, staging / f"{name}.glb")
            else:
                export_material(material, staging / profile, profile=profile, name=export_stem)
        publish_folder(staging, destination)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _failure_reason(error: BaseException) -> str:
    if isinstance(error, torch.cuda.OutOfMemoryError):
        return "out of GPU memory; try --tiled, a lower --resolution, or --device cpu"
    if isinstance(error, (ValueError, OSError)):
        return str(error) or type(error).__name__
    return f"unexpected {type(error).__name__}: {error}"


def _validate(args: argparse.Namespace) -> None:
    """Option checks that need no model; sets `device_resolved`, `dtype_resolved`. Raises `UsageError`."""
    if args.tiled and args.resolution == 0:
        raise UsageError("--tiled needs a tile size: give --resolution N > 0 (0 means the native size, untiled).")
    if args.pretrained is not None and args.base_config is not None:
        raise UsageError("--base-config applies to --checkpoint; a --pretrained folder carries its own configs.")
    if args.base_config is not None and not args.base_config.expanduser().is_dir():
        raise UsageError(f"--base-config {str(args.base_config)!r} is not a folder.")
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {str(args.out)!r} exists and is not a folder.")
    try:
        args.device_resolved = choose_device(args.device)
        args.dtype_resolved = resolve_dtype(args.dtype, args.device_resolved)
    except ValueError as err:
        raise UsageError(str(err)) from err
    args.formats = list(dict.fromkeys(args.formats))
    args.export = list(dict.fromkeys(args.export))


def run(args: argparse.Namespace) -> int:
    from .. import __version__
    from ..io.images import load_image
    from ..models.official_checkpoint import ChordCheckpointError, ChordWeightsNotFoundError

    started = time.perf_counter()

    def note(message: str) -> None:
        if not args.quiet:
            from tqdm import tqdm

            tqdm.write(message, file=sys.stderr)

    def error(message: str) -> None:
        print(f"chord estimate: error: {message}", file=sys.stderr)

    try:
        _validate(args)
    except UsageError as err:
        error(str(err))
        return EXIT_USAGE
    out: Path = args.out
    inputs = collect_images(args.images, recursive=args.recursive, exclude=out)
    for message in inputs.notes:
        note(f"note: {message}")
    if not inputs.images:
        details = [f"no such file or folder: {missing!r}" for missing in inputs.missing] + inputs.notes
        error("no input images to process" + "".join(f"\n  {line}" for line in details))
        return EXIT_USAGE

    names = output_names(inputs.images)
    by_name: dict[str, list[Path]] = {}
    for image in inputs.images:
        by_name.setdefault(image.stem.casefold(), []).append(image)
    for clashing in by_name.values():
        if len(clashing) > 1:
            mapping = ", ".join(f"{str(image)!r} -> {names[image]}/" for image in clashing)
            note(f"note: {len(clashing)} inputs share the name {clashing[0].stem!r}; writing {mapping}")

    try:
        estimator = load_estimator(args)
    except (ChordWeightsNotFoundError, ChordCheckpointError, EstimatorLoadError) as err:
        error(str(err))
        return EXIT_NO_MODEL
    if estimator.model["name"] == "classic":
        # Said even with --quiet: the materials are a rough analytic estimate, not Chord's.
        print(
            "chord estimate: using the classic estimator (no weights; an analytic estimate, not Chord's quality): "
            f"{estimator.model['why']}",
            file=sys.stderr,
        )
    resolution = args.resolution
    if resolution and resolution % estimator.size_multiple:
        error(f"--resolution must be 0 or a multiple of {estimator.size_multiple} for this model, got {resolution}.")
        return EXIT_USAGE

    failures: list[tuple[str, str]] = [(missing, "no such file or folder") for missing in inputs.missing]
    written, skipped = [], []
    interrupted = False
    from tqdm import tqdm

    progress = tqdm(inputs.images, desc="estimate", unit="image", disable=args.quiet, file=sys.stderr, leave=False)
    try:
        for image_path in progress:
            name = names[image_path]
            destination = out / name
            progress.set_postfix_str(name, refresh=False)
            if destination.exists() or destination.is_symlink():
                if not args.overwrite:
                    note(f"skipped {str(image_path)!r}: {str(destination)!r} exists (pass --overwrite to replace it)")
                    skipped.append(image_path)
                    continue
                if not _is_material_folder(destination):
                    failures.append(
                        (str(image_path), f"{str(destination)!r} exists and is not a material folder; not replaced")
                    )
                    continue
            try:
                image = load_image(image_path)
                metadata = {
                    "name": name,
                    "source": str(image_path.resolve()),
                    "estimator": "chord estimate",
                    "model": estimator.model,
                    "settings": estimator.settings,
                    "library_version": __version__,
                }
                material = estimator.estimate(image, metadata)
                out.mkdir(parents=True, exist_ok=True)
                write_material(material, destination, name, args)
            except Exception as err:  # one bad image is reported; the others are still written
                failures.append((str(image_path), _failure_reason(err)))
                continue
            written.append(destination)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        progress.close()

    elapsed = time.perf_counter() - started
    summary = (
        f"{len(written)} written, {len(skipped)} skipped, {len(failures)} failed in {elapsed:.1f} s; "
        f"output folder: {out}"
    )
    if interrupted:
        summary = f"interrupted after {summary}"
    print(summary)
    if failures:
        print("failed:")
        for source, reason in failures:
            print(f"  {source}: {reason}")
    if interrupted:
        return EXIT_INTERRUPTED
    return EXIT_FAILED if failures else EXIT_OK
