"""Input discovery for the commands that read images: files, folders and glob patterns -> a sorted list of files,
one distinct output name per file, and each process's share of the list. Discovery lists files; it never opens
them."""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

from ..io.images import IMAGE_EXTENSIONS
from ..utils.validation import check_int

__all__ = ["INPUT_EXTENSIONS", "Inputs", "collect_images", "name_clashes", "output_names", "process_share"]

# Files picked from folders and glob patterns: what the library writes, plus common formats Pillow reads.
INPUT_EXTENSIONS: tuple[str, ...] = (*IMAGE_EXTENSIONS, ".webp", ".bmp")
_GLOB_CHARS = re.compile(r"[*?\[]")
Item = TypeVar("Item")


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


def name_clashes(images: Sequence[Path], names: dict[Path, str]) -> list[str]:
    """One note per group of inputs sharing a stem, saying which folder each is written to."""
    by_name: dict[str, list[Path]] = {}
    for image in images:
        by_name.setdefault(image.stem.casefold(), []).append(image)
    return [
        f"{len(clashing)} inputs share the name {clashing[0].stem!r}; writing "
        + ", ".join(f"{str(image)!r} -> {names[image]}/" for image in clashing)
        for clashing in by_name.values()
        if len(clashing) > 1
    ]


def process_share(items: Sequence[Item], process_index: int, num_processes: int) -> list[Item]:
    """The items process `process_index` of `num_processes` handles: items `i, i + n, i + 2n, ...`.

    The shares of the processes are disjoint, cover `items`, differ in length by at most one and depend only on
    the order of `items` (sorted, they are the same on every process); striding spreads neighbouring files, often
    alike in size, over the processes.

    Raises:
        ValueError: `num_processes` is not a positive integer, or `process_index` is not in `[0, num_processes)`.
    """
    check_int("num_processes", num_processes, 1, expected="a positive integer")
    check_int("process_index", process_index, 0, num_processes - 1, expected=f"an integer in [0, {num_processes})")
    return list(items[process_index::num_processes])
