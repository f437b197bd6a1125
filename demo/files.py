"""The app's files: one folder per result, bounded in number and age, and uploads checked before they are read.

Only three places are ever read: the result folders this module creates, the app's example folder, and Gradio's
own upload folder. A path from anywhere else is refused, whatever a client sends.
"""

from __future__ import annotations

import logging
import os
import shutil
import threading
import time
import uuid
from pathlib import Path

import gradio as gr
import numpy as np
import torch
from PIL import Image

from chord_pipeline.io.images import load_image, probe_image
from chord_pipeline.utils.image_ops import resize_periodic
from chord_pipeline.utils.validation import MIN_TEXTURE_SIDE, size_problem

from .settings import Settings

logger = logging.getLogger(__name__)


class InputError(ValueError):
    """An upload or a value from the UI the app cannot use; the message is shown to the user as it is."""


# A result folder's layout: the material (its maps and material.json) and the texture it was estimated from.
MATERIAL_DIR = "material"
TEXTURE_FILE = "texture.png"

NOT_AN_IMAGE = "this file is not an image the app can read (PNG, JPEG, WebP, TIFF, BMP or EXR)."


_EXTENSIONS = "PNG, JPEG, WebP, TIFF, BMP or EXR"


def limits_line(limits: str) -> gr.Markdown:
    """The upload limits in a line under the input (placed where it is called, in the current Blocks)."""
    return gr.Markdown(f"<small>Accepted: {limits}.</small>", elem_classes="upload-limits")


def upload_limits(settings: Settings, downscaled: bool = False) -> str:
    """The limits of an upload, as the line under the input states them before anyone uploads."""
    if downscaled:
        return (
            f"{_EXTENSIONS}; larger than {settings.max_resolution} px a side is downscaled to it; "
            f"up to {settings.max_file_mb} MB"
        )
    return f"{_EXTENSIONS}; up to {settings.max_resolution} px a side and {settings.max_file_mb} MB"


# How much larger than the largest side shown (`max_resolution`) an input that is downscaled may be: the limit on
# what is decoded at all (memory), not on what is accepted.
DOWNSCALE_FACTOR = 4


def check_upload_file(path: Path, argument: str, settings: Settings, downscaled: bool = False) -> str | None:
    """What is wrong with the uploaded file at `path` (a message naming `argument`, never the server's path), or
    `None` when the app can use it. `downscaled`: the caller downscales a larger image to `max_resolution` (up to
    `DOWNSCALE_FACTOR` times as large is decoded)."""
    if path.stat().st_size > settings.max_file_size:
        return f"{argument}: the file is over the {settings.max_file_mb} MB limit."
    try:
        header = probe_image(path, verify=True)  # EXR files too: their size is checked like the others'
    except ValueError:
        return f"{argument}: {NOT_AN_IMAGE}"
    width, height = header.width, header.height
    problem = size_problem(width, height)
    if problem is not None:
        return f"{argument}: the image {problem}."
    limit = settings.max_resolution * (DOWNSCALE_FACTOR if downscaled else 1)
    if max(width, height) > limit:
        return (
            f"{argument}: the image is {width}x{height}; the largest side allowed here is {limit} px. Resize it, or "
            "use the `chord estimate` command line (no limit, tiled mode)."
        )
    return None


def _has_transparency(path: Path) -> bool:
    try:
        with Image.open(path) as image:
            if image.mode in ("RGBA", "LA", "PA") or "transparency" in image.info:
                return image.convert("RGBA").getchannel("A").getextrema()[0] < 255
    except (OSError, ValueError):
        return False
    return False


def image_upload(settings: Settings, label: str, downscaled: bool = False, **kwargs) -> gr.Image:
    """A `gr.Image` input with its limits in a line under it, that checks an upload as soon as it arrives (a file that
    is not an image, too small or too large is cleared with a message; dropped transparency is said), and whose
    failure to decode at run time reads as a clear message naming the input instead of Gradio's generic error.
    `downscaled`: the tab works on larger images downscaled (`Workspace.load_image(..., downscale=True)`)."""
    component = gr.Image(label=label, **kwargs)  # short: the box's toolbar covers the end of a long label
    limits_line(upload_limits(settings, downscaled))
    preprocess = component.preprocess

    def checked_preprocess(payload):
        try:
            return preprocess(payload)
        except FileNotFoundError:
            raise gr.Error(
                f"{label}: the upload expired before the job ran (uploads are kept for a while only); "
                "please upload it again.",
                title="Please check the input",
                print_exception=False,
            ) from None
        except (OSError, ValueError, Image.DecompressionBombError) as err:
            logger.info("could not decode an upload for %r: %s", label, err)
            raise gr.Error(f"{label}: {NOT_AN_IMAGE}", title="Please check the input", print_exception=False) from None

    def on_upload(payload):
        path = payload.get("path") if isinstance(payload, dict) else None
        return gr.skip() if upload_arrived(path, label, settings, downscaled) else None  # None clears the box

    component.preprocess = checked_preprocess
    # Queued: Gradio shows `gr.Warning` and `gr.Info` only for queued events.
    # No progress overlay: the box stays as uploaded (and paintable) while the check runs.
    component.upload(
        on_upload, component, component, preprocess=False, api_visibility="private", show_progress="hidden"
    )
    return component


def upload_arrived(path: str | None, label: str, settings: Settings, downscaled: bool = False) -> bool:
    """Checks a file as soon as it is uploaded: `False` (after a warning that says why) when the app cannot use it,
    so the caller clears the input instead of showing a broken image; `True` otherwise (said: dropped alpha)."""
    if not path or not Path(path).is_file():
        return True  # nothing arrived yet (or a clear): nothing to say
    problem = check_upload_file(Path(path), label, settings, downscaled)
    if problem is not None:
        gr.Warning(problem, title="Please check the input", duration=15)
        return False
    if _has_transparency(Path(path)):
        gr.Info(f"{label}: the image has transparency; it is dropped (maps are estimated from the RGB colour).")
    return True


def editor_upload(settings: Settings, label: str, argument: str, **kwargs) -> gr.ImageEditor:
    """A `gr.ImageEditor` with its limits in a line under it, whose uploaded background is checked as soon as it
    arrives, as `image_upload` checks its image: a file that is not an image, too small or too large is cleared
    with a message naming `argument` (before anyone paints on it, not after a run)."""
    component = gr.ImageEditor(label=label, **kwargs)
    limits_line(upload_limits(settings))

    def on_upload(payload):
        background = payload.get("background") if isinstance(payload, dict) else None
        path = background.get("path") if isinstance(background, dict) else None
        return gr.skip() if upload_arrived(path, argument, settings) else None

    component.upload(
        on_upload, component, component, preprocess=False, api_visibility="private", show_progress="hidden"
    )
    return component


def upload_limit_script(settings: Settings) -> str:
    """A `<script>` for the page's head that refuses, in the browser, a file over the server's upload limit with a
    message naming the file and the limit (the server would answer 413, which the page shows nowhere), and a file
    chosen for an image input that is not an image (the image editor would show it as a blank canvas)."""
    return UPLOAD_LIMIT_SCRIPT.replace("LIMIT_BYTES", str(settings.max_file_size)).replace(
        "LIMIT_MB", str(settings.max_file_mb)
    )


UPLOAD_LIMIT_SCRIPT = """<script>
(() => {
  const limit = LIMIT_BYTES;
  // What the browser can decode itself, checked before the upload; TIFF and EXR go to the server's check.
  const decodable = /\\.(png|jpe?g|webp|bmp|gif)$/i;
  const serverChecked = /\\.(tiff?|exr)$/i;
  function show(text) {
    let box = document.getElementById("chord-upload-limit");
    if (!box) {
      box = document.createElement("div");
      box.id = "chord-upload-limit";
      box.setAttribute("role", "alert");
      box.style.cssText = "position:fixed;top:16px;right:16px;z-index:10000;max-width:440px;padding:12px 16px;" +
        "border-radius:8px;background:#fff4e5;color:#663c00;border:1px solid #f0b429;font:14px sans-serif;" +
        "box-shadow:0 2px 8px rgba(0,0,0,.2)";
      document.body.appendChild(box);
    }
    box.textContent = text;
    box.hidden = false;
    clearTimeout(box.chordTimer);
    box.chordTimer = setTimeout(() => { box.hidden = true; }, 15000);
  }
  function refuse(event, files) {
    const file = Array.from(files || []).find((item) => item.size > limit);
    if (!file) return false;
    event.stopImmediatePropagation();
    event.preventDefault();
    const size = Math.round(file.size / 1048576);
    show(`${file.name}: the file is ${size} MB; uploads here are limited to LIMIT_MB MB. ` +
      "Use a smaller file (a PNG or JPEG of the texture), or the chord command line, which has no limit.");
    return true;
  }
  function notAnImage(file) {
    if (serverChecked.test(file.name)) return Promise.resolve(false);
    if (!decodable.test(file.name)) return Promise.resolve(true);
    return createImageBitmap(file).then((bitmap) => { bitmap.close(); return false; }, () => true);
  }
  document.addEventListener("change", (event) => {
    const input = event.target;
    if (!(input instanceof HTMLInputElement) || input.type !== "file" || input.chordChecked) return;
    if (refuse(event, input.files)) { input.value = ""; return; }
    if (!(input.accept || "").includes("image") || !input.files || !input.files.length) return;
    // An image input: the files are decoded first (a text file would otherwise become a blank canvas).
    event.stopImmediatePropagation();
    const files = Array.from(input.files);
    Promise.all(files.map(notAnImage)).then((verdicts) => {
      const bad = files.find((file, index) => verdicts[index]);
      if (bad) {
        input.value = "";
        show(`${bad.name}: this file is not an image the app can read (PNG, JPEG, WebP, TIFF, BMP or EXR).`);
        return;
      }
      input.chordChecked = true;
      input.dispatchEvent(new Event("change", { bubbles: true }));
      input.chordChecked = false;
    });
  }, true);
  document.addEventListener("drop", (event) => refuse(event, event.dataTransfer && event.dataTransfer.files), true);
})();
</script>"""


def gradio_upload_folder() -> Path:
    """Where Gradio stores uploads (`GRADIO_TEMP_DIR`, by default `<tmp>/gradio`)."""
    try:
        from gradio.utils import get_upload_folder

        return Path(get_upload_folder()).resolve()
    except ImportError:  # pragma: no cover - the app always has gradio
        return (Path(os.environ.get("GRADIO_TEMP_DIR") or Path(os.sep, "tmp", "gradio"))).resolve()


def _is_inside(path: Path, folder: Path) -> bool:
    try:
        path.relative_to(folder)
    except ValueError:
        return False
    return True


class Workspace:
    """Result folders under `settings.results_dir`, and the rules for which files may be read.

    Args:
        settings: Supplies the folders and the limits (`max_results`, `result_ttl`).
        extra_roots: More folders uploads may come from (tests; Gradio's upload folder is always allowed).
    """

    def __init__(self, settings: Settings, extra_roots: tuple[Path, ...] = ()):
        self.settings = settings
        self.results = settings.results_dir
        self.examples = settings.examples_dir
        self.results.mkdir(parents=True, exist_ok=True)
        self.examples.mkdir(parents=True, exist_ok=True)
        self._extra_roots = tuple(Path(root).resolve() for root in extra_roots)
        self._lock = threading.Lock()

    @property
    def readable_roots(self) -> tuple[Path, ...]:
        return (self.results.resolve(), self.examples.resolve(), gradio_upload_folder(), *self._extra_roots)

    def new_result(self, kind: str) -> Path:
        """A fresh, empty folder for one job's files (older folders beyond the limits are removed first)."""
        self.prune()
        folder = self.results / f"{time.strftime('%Y%m%d-%H%M%S')}-{kind}-{uuid.uuid4().hex[:8]}"
        folder.mkdir(parents=True)
        return folder

    def result_folders(self) -> list[Path]:
        """The result folders, oldest first."""
        folders = [path for path in self.results.iterdir() if path.is_dir()]
        return sorted(folders, key=lambda path: path.stat().st_mtime)

    def prune(self, keep: int | None = None) -> int:
        """Deletes result folders older than the TTL and the oldest beyond `keep` (default `max_results - 1`, leaving
        room for the folder about to be made). Returns how many were deleted."""
        keep = self.settings.max_results - 1 if keep is None else keep
        with self._lock:
            folders = self.result_folders()
            now = time.time()
            expired = [path for path in folders if now - path.stat().st_mtime > self.settings.result_ttl]
            remaining = [path for path in folders if path not in expired]
            excess = remaining[: max(0, len(remaining) - keep)]
            for path in expired + excess:
                shutil.rmtree(path, ignore_errors=True)
            return len(expired) + len(excess)

    def check_readable(self, path: str | os.PathLike, argument: str) -> Path:
        """`path` resolved, if it lies in a folder the app may read from; else `InputError`."""
        resolved = Path(path).resolve()
        if not any(_is_inside(resolved, root) for root in self.readable_roots):
            raise InputError(f"{argument}: this file cannot be read through the app (it was not uploaded to it).")
        if not resolved.is_file():
            raise InputError(f"{argument}: the uploaded file is gone; please upload it again.")
        return resolved

    def check_result(self, folder: str | os.PathLike | None) -> Path:
        """A result folder of this workspace that still exists; else `InputError`."""
        if not folder:
            raise InputError("There is no material yet: run one of the tabs first.")
        resolved = Path(folder).resolve()
        if resolved.parent != self.results.resolve() or not resolved.is_dir():
            raise InputError("This material has expired (results are kept for a while only); please run again.")
        return resolved

    def load_image(
        self, path: str | os.PathLike | None, argument: str, channels: int = 3, downscale: bool = False
    ) -> torch.Tensor:
        """Loads an uploaded image as `[1, C, H, W]` in [0, 1], within the size limits, or raises `InputError`.
        `downscale`: an image larger than `max_resolution` (up to `DOWNSCALE_FACTOR` times) is resized to it, its
        aspect kept (periodically: a tileable image stays tileable)."""
        if path is None or path == "":
            raise InputError(f"{argument}: please upload an image.")
        resolved = self.check_readable(path, argument)
        problem = check_upload_file(resolved, argument, self.settings, downscale)
        if problem is not None:
            raise InputError(problem)
        try:
            tensor = load_image(resolved, channels=channels, min_size=MIN_TEXTURE_SIDE)
        except (OSError, ValueError) as err:
            # The message may name the file; the user knows it by its name, never by the server's path.
            reason = str(err).replace(str(resolved), resolved.name).replace(str(path), resolved.name)
            raise InputError(f"{argument}: this file could not be read as an image ({reason}).") from None
        limit = self.settings.max_resolution
        height, width = tensor.shape[-2:]
        if max(height, width) > limit and downscale:
            scale = limit / max(height, width)
            size = (max(MIN_TEXTURE_SIDE, round(height * scale)), max(MIN_TEXTURE_SIDE, round(width * scale)))
            return resize_periodic(tensor, size, "bilinear").clamp(0, 1)
        if max(height, width) > limit:
            raise InputError(f"{argument}: the largest side allowed here is {limit} px.")
        return tensor


def mask_from_editor(value: dict | None, size: tuple[int, int], argument: str = "Mask") -> torch.Tensor:
    """The painted strokes of a Gradio `ImageEditor` value as a `[H, W]` 0/1 mask of the image's `size`.

    Raises `InputError` when nothing is painted or the layers do not match the image.
    """
    if not value or not value.get("layers"):
        raise InputError(f"{argument}: paint the region to change over the texture first.")
    height, width = size
    mask = np.zeros((height, width), dtype=bool)
    for layer in value["layers"]:
        array = np.asarray(Image.open(layer) if isinstance(layer, (str, os.PathLike)) else layer)
        if array.shape[:2] != (height, width):
            raise InputError(
                f"{argument}: the painted layer is {array.shape[1]}x{array.shape[0]} but the texture is "
                f"{width}x{height}; paint on the texture shown in the editor, without resizing it."
            )
        alpha = (
            array[..., 3] if array.ndim == 3 and array.shape[2] == 4 else (array.reshape(height, width, -1).max(-1))
        )
        mask |= alpha > 0
    if not mask.any():
        raise InputError(f"{argument}: paint the region to change over the texture first.")
    return torch.from_numpy(mask.astype(np.float32))
