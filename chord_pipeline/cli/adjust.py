"""`chord adjust`: correct a saved material's maps, re-editable: base colour, normal and height, roughness, metalness.

    chord adjust FOLDER [--adjust KEY=VALUE ...] [--settings FILE.json] [--preset NAME] [--metal-mask IMAGE]
                        [--reset] [--out OUT [--overwrite]]

The corrections are applied to the material's unadjusted maps: its `source/` sub-folder when an earlier adjustment
(`chord adjust`, `chord estimate --adjust`) wrote one, else the folder's own maps. The settings recorded in its
material.json are kept and the new ones change them (`--reset` starts from no correction: with nothing else, the
folder goes back to its unadjusted maps). In order, later ones winning: the recorded settings, `--settings FILE`
(a JSON object of KEY: VALUE, or another material's material.json), `--preset NAME`, then each `--adjust KEY=VALUE`
(`KEY=default` undoes one setting).

Settings (see `chord_pipeline.materials.adjust.MaterialAdjustments`):
  delighting 0..1, brightness -3..3 (stops), saturation 0..2       base colour
  normal_strength 0..8, flip_green true|false                      normal map
  height_contrast 0..16 (S-curve), height_scale 0..1000          height (the normal follows it)
  roughness_level -1..1, roughness_contrast 0..4, roughness_range LOW,HIGH
  metalness estimate|none|all|rust_free, metal_threshold 0..1|none
  ambient_occlusion_strength 0..4
  preset NAME|none                                                 sets roughness_range and metalness

The material is written in place, atomically (into a hidden folder beside it that then replaces it; an error
leaves the old one), or with `--out OUT` into a new material folder. In place, other files of the folder (engine
exports, a generated texture) are kept as they are, and listed: they were made from the maps before this change.

Exit codes: 0 written, 1 the folder could not be read or written, 2 usage error (a bad setting, naming it).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from .common import Console, ExitCode, UsageError
from .options import command_parser, parse_adjust_options, read_adjustment_file

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from ..materials.adjust import SURFACE_PRESETS, MaterialAdjustments

    summary = "correct a saved material's maps (roughness, metalness, normal strength, base colour shading, ...)"
    parser = command_parser(subparsers, "adjust", summary, __doc__)
    parser.add_argument("folder", type=Path, metavar="FOLDER", help="a material folder (with material.json)")
    parser.add_argument(
        "--adjust",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"a setting, repeatable; keys: {', '.join(MaterialAdjustments.field_names())}",
    )
    parser.add_argument(
        "--settings", type=Path, metavar="FILE.json", help="settings from a JSON object, or from a material.json"
    )
    parser.add_argument(
        "--preset", metavar="NAME", help=f"a surface preset: {', '.join(SURFACE_PRESETS)}, or none (no preset)"
    )
    parser.add_argument(
        "--metal-mask",
        type=Path,
        metavar="IMAGE",
        help="a painted mask of the material's size: metal where white (replaces a recorded one)",
    )
    parser.add_argument("--reset", action="store_true", help="start from no correction instead of the recorded ones")
    parser.add_argument("--out", type=Path, metavar="OUT", help="write a new material folder here instead of in place")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out material folder")
    parser.add_argument("--quiet", action="store_true", help="no notes")
    parser.set_defaults(run=run)


def _check_folders(args: argparse.Namespace) -> tuple[Path, Path]:
    """The material folder and the destination, checked. Raises `UsageError`."""
    from ..materials.folder import SIDECAR_NAME
    from .writing import is_material_folder

    folder = args.folder.expanduser()
    if not folder.is_dir() or not (folder / SIDECAR_NAME).is_file():
        raise UsageError(f"FOLDER {str(args.folder)!r} is not a material folder (a folder with a {SIDECAR_NAME}).")
    if args.overwrite and args.out is None:
        raise UsageError("--overwrite applies to --out (without --out the folder is adjusted in place).")
    if args.out is None:
        return folder, folder
    out = args.out.expanduser()
    if out.resolve() == folder.resolve():
        return folder, folder
    if folder.resolve() in out.resolve().parents:
        raise UsageError(f"--out {str(args.out)!r} is inside FOLDER; choose a folder outside it.")
    if out.exists() or out.is_symlink():
        if not args.overwrite:
            raise UsageError(f"--out {str(args.out)!r} exists; pass --overwrite to replace it.")
        if not is_material_folder(out):
            raise UsageError(f"--out {str(args.out)!r} exists and is not a material folder; not replaced.")
    return folder, out


def _settings(args: argparse.Namespace, folder: Path):
    """The merged `MaterialAdjustments` (recorded, file, preset, --adjust). Raises `UsageError`."""
    from ..materials.adjust import SURFACE_PRESETS, MaterialAdjustments, recorded_adjustments

    settings: dict = {}
    if not args.reset:
        try:
            settings.update(recorded_adjustments(folder))
            MaterialAdjustments.from_dict(settings)
        except ValueError as err:
            raise UsageError(
                f"FOLDER {str(args.folder)!r} records unusable adjustments ({err}); pass --reset."
            ) from None
    if args.settings is not None:
        settings.update(read_adjustment_file(args.settings, "--settings"))
    if args.preset is not None:
        if args.preset.lower() not in (*SURFACE_PRESETS, "none"):
            raise UsageError(f"--preset must be one of {', '.join(SURFACE_PRESETS)} or none, got {args.preset!r}.")
        settings["preset"] = None if args.preset.lower() == "none" else args.preset.lower()
    settings.update(parse_adjust_options(args.adjust))
    try:
        return MaterialAdjustments.from_dict(settings)
    except ValueError as err:
        raise UsageError(f"the settings together: {err}") from None


def _kept_entries(folder: Path) -> list[Path]:
    """The entries of a material folder that are not its maps, its material.json or its source: exports and other
    files, which an in-place adjustment keeps."""
    from ..materials.folder import SIDECAR_NAME, SOURCE_FOLDER, read_sidecar

    sidecar = read_sidecar(folder)
    ours = {SIDECAR_NAME, SOURCE_FOLDER}
    for entry in sidecar.get("maps", {}).values():
        ours.update(file["file"] for file in entry.get("files", {}).values())
    return [path for path in sorted(folder.iterdir()) if path.name not in ours and not path.name.startswith(".")]


def _write_options(folder: Path) -> dict:
    """`Material.save`'s formats and bit depths as the folder's material.json records them."""
    from ..materials.folder import read_sidecar

    sidecar = read_sidecar(folder)
    options: dict = {"formats": tuple(sidecar.get("formats") or ("png",))}
    for name in ("height", "normal"):
        png = sidecar.get("maps", {}).get(name, {}).get("files", {}).get("png")
        if png is not None and png.get("bit_depth") in (8, 16):
            options[f"{name}_bit_depth"] = png["bit_depth"]
    return options


def run(args: argparse.Namespace) -> int:
    from ..materials.adjust import adjust_material, load_metal_mask, load_source_material
    from ..utils.files import staged_folder

    console = Console("chord adjust", args.quiet)
    try:
        folder, destination = _check_folders(args)
        adjustments = _settings(args, folder)
    except UsageError as err:
        console.error(str(err))
        return ExitCode.USAGE
    try:
        source = load_source_material(folder)
        options = _write_options(folder)
        kept = _kept_entries(folder) if destination == folder else []
        mask = None
        if args.metal_mask is not None:
            from ..io.images import load_image

            try:
                mask = load_image(args.metal_mask.expanduser(), channels=1, min_size=1)[0]
                material = adjust_material(source, adjustments, metal_mask=mask)
            except ValueError as err:
                raise UsageError(f"--metal-mask {str(args.metal_mask)!r}: {err}") from None
        else:
            if not args.reset:
                mask = load_metal_mask(folder)
            material = adjust_material(source, adjustments, metal_mask=mask)
        with staged_folder(destination) as staging:
            material.save(staging, overwrite=True, **options)  # the empty staging folder
            for path in kept:
                if path.is_dir() and not path.is_symlink():
                    shutil.copytree(path, staging / path.name, symlinks=True)
                else:
                    shutil.copy2(path, staging / path.name, follow_symlinks=False)
    except UsageError as err:
        console.error(str(err))
        return ExitCode.USAGE
    except (ValueError, OSError) as err:
        console.error(f"{str(args.folder)!r}: {err}")
        return ExitCode.FAILED
    settings = material.metadata.get("adjustments")
    if kept:
        console.note(
            f"note: kept {', '.join(path.name for path in kept)} as they were: made from the maps before this "
            "adjustment (export them again to update them)"
        )
    recorded = json.dumps(settings) if settings else "none (the unadjusted maps)"
    print(f"wrote {destination} with adjustments: {recorded}")
    return ExitCode.OK
