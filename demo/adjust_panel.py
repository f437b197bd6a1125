"""The adjust panel under every result: an artist's corrections of the maps, applied live.

The sliders, the surface presets and the metal brush are `chord_pipeline.materials.adjust`'s settings. Each change
re-applies them to the result's unadjusted maps (kept in the material folder's `source/`), saves the adjusted maps
over the result's, and refreshes what the view shows from them: the maps, the relit and tiled previews, a
before/after of the relit preview, the `.glb` and the downloads (exports always use the adjusted maps).
"""

from __future__ import annotations

import dataclasses
import shutil
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import gradio as gr
import torch

from chord_pipeline.io.images import save_image
from chord_pipeline.materials import Material
from chord_pipeline.materials.adjust import (
    METALNESS_MODES,
    SURFACE_PRESETS,
    MaterialAdjustments,
    adjust_material,
    load_metal_mask,
    load_source_material,
    recorded_adjustments,
)
from chord_pipeline.materials.gltf import export_glb
from chord_pipeline.materials.preview import relit_tiling
from chord_pipeline.physics.render import Lights

from .files import MATERIAL_DIR, TEXTURE_FILE, InputError, Workspace, mask_from_editor

T = TypeVar("T")

NO_PRESET = "none"
PRESET_CHOICES = [("None (as estimated)", NO_PRESET)] + [
    (preset.label, name) for name, preset in SURFACE_PRESETS.items()
]
METALNESS_LABELS = {
    "estimate": "as estimated",
    "none": "none",
    "all": "all metal",
    "rust_free": "metal except rust",
}
# The sliders, in the order of `AdjustPanel.sliders`: (field, label, minimum, maximum, step).
SLIDERS: tuple[tuple[str, str, float, float, float], ...] = (
    ("delighting", "Remove shading from the base colour", 0.0, 1.0, 0.05),
    ("brightness", "Base colour brightness (stops)", -3.0, 3.0, 0.1),
    ("saturation", "Base colour saturation", 0.0, 2.0, 0.05),
    ("normal_strength", "Normal strength", 0.0, 4.0, 0.05),
    ("height_contrast", "Height contrast (the normal follows)", 0.25, 4.0, 0.05),
    ("height_scale", "Height scale (the normal follows)", 0.1, 10.0, 0.1),
    ("roughness_level", "Roughness level", -1.0, 1.0, 0.02),
    ("roughness_contrast", "Roughness contrast", 0.0, 4.0, 0.05),
    ("roughness_low", "Roughness range: low", 0.0, 1.0, 0.01),
    ("roughness_high", "Roughness range: high", 0.0, 1.0, 0.01),
    ("metal_threshold", "Metal where the estimate exceeds (0 = off)", 0.0, 1.0, 0.01),
    ("ambient_occlusion_strength", "AO strength", 0.0, 4.0, 0.05),
)
NEUTRAL = {
    "delighting": 0.0,
    "brightness": 0.0,
    "saturation": 1.0,
    "normal_strength": 1.0,
    "height_contrast": 1.0,
    "height_scale": 1.0,
    "roughness_level": 0.0,
    "roughness_contrast": 1.0,
    "roughness_low": 0.0,
    "roughness_high": 1.0,
    "metal_threshold": 0.0,
    "ambient_occlusion_strength": 1.0,
}
_CACHE_SIZE = 4  # unadjusted materials kept in memory (the results being adjusted)
THUMBNAIL_SIDE = 512  # the largest side of the maps and of the relit preview while an adjustment is previewed


def settings_from_controls(
    preset: str | None, flip_green: bool, metalness: str, values: dict[str, float]
) -> dict[str, Any]:
    """The `adjust_material` settings of the panel's controls (checked: a bad value is an `InputError`)."""
    low, high = float(values["roughness_low"]), float(values["roughness_high"])
    if low > high:
        raise InputError(f"Roughness range: the low end ({low:g}) must not be above the high end ({high:g}).")
    if metalness not in METALNESS_MODES:
        raise InputError(f"Metalness must be one of {METALNESS_MODES}, got {metalness!r}.")
    threshold = float(values["metal_threshold"])
    settings: dict[str, Any] = {
        "preset": None if preset in (None, "", NO_PRESET) else preset,
        "flip_green": bool(flip_green),
        "roughness_range": (low, high),
        "metalness": metalness,
        "metal_threshold": threshold if threshold > 0 and metalness in ("estimate", "rust_free") else None,
    }
    # The sliders that are settings as they are (the roughness range and the threshold are made above).
    for name in NEUTRAL.keys() - {"roughness_low", "roughness_high", "metal_threshold"}:
        settings[name] = float(values[name])
    try:
        MaterialAdjustments(**settings)
    except ValueError as err:
        raise InputError(f"Adjustments: {err}") from None
    return settings


def controls_from_settings(recorded: dict[str, Any]) -> tuple[str, bool, str, dict[str, float]]:
    """The panel's control values for recorded settings (neutral where a setting is not recorded): the inverse of
    `settings_from_controls`. A preset's roughness range and metalness show on their controls."""
    preset = recorded.get("preset") or NO_PRESET
    given = SURFACE_PRESETS[preset].settings if preset in SURFACE_PRESETS else {}
    merged = {**given, **{key: value for key, value in recorded.items() if value is not None}}
    low, high = merged.get("roughness_range") or (0.0, 1.0)
    values = {name: float(merged.get(name, NEUTRAL[name])) for name in NEUTRAL}
    values.update(roughness_low=float(low), roughness_high=float(high))
    values["metal_threshold"] = float(merged.get("metal_threshold") or 0.0)
    return preset, bool(merged.get("flip_green", False)), merged.get("metalness") or "estimate", values


class AdjustCache:
    """For the results being adjusted (a few, the least recently used dropped), by material folder: the unadjusted
    material, so a slider move does not decode the source maps again, and the latest adjustment, which the preview
    step makes and the save step then writes."""

    def __init__(self, size: int = _CACHE_SIZE):
        self._sources: OrderedDict[Path, Material] = OrderedDict()
        self._adjusted: dict[Path, Material] = {}
        self._size = size
        self._lock = threading.Lock()

    def source(self, folder: Path) -> Material:
        with self._lock:
            if folder in self._sources:
                self._sources.move_to_end(folder)
                return self._sources[folder]
        material = load_source_material(folder)
        with self._lock:
            self._sources[folder] = material
            while len(self._sources) > self._size:
                dropped, _ = self._sources.popitem(last=False)
                self._adjusted.pop(dropped, None)
        return material

    def keep(self, folder: Path, adjusted: Material) -> None:
        with self._lock:
            self._adjusted[folder] = adjusted

    def take(self, folder: Path) -> Material | None:
        """The latest adjustment of `folder` not yet saved (None when it is saved already)."""
        with self._lock:
            return self._adjusted.pop(folder, None)


def _forget_derived_files(folder: Path) -> None:
    """Removes what was made from the result's maps (exports, `.glb` files, renamed downloads), so that each is made
    again from the adjusted maps when the view asks for it (previews are rendered for each request anyway)."""
    for derived in ("exports", "downloads"):
        shutil.rmtree(folder / derived, ignore_errors=True)
    for glb in folder.glob("*.glb"):
        glb.unlink(missing_ok=True)


def metal_mask_tensor(value: dict | None, size: tuple[int, int]) -> torch.Tensor | None:
    """The painted metal mask `[H, W]` of the brush, or None where nothing is painted."""
    if not value or not value.get("layers"):
        return None
    try:
        return mask_from_editor(value, size, "Metal brush")
    except InputError as err:
        if "paint the region" in str(err):
            return None  # nothing painted
        raise


@dataclasses.dataclass
class AdjustPanel:
    """The panel's components."""

    preset: gr.Dropdown
    sliders: dict[str, gr.Slider]
    flip_green: gr.Checkbox
    metalness: gr.Radio
    brush: gr.ImageEditor
    apply_brush: gr.Button
    reset: gr.Button
    before_after: gr.ImageSlider
    status: gr.Markdown

    @property
    def controls(self) -> list[gr.components.Component]:
        """The inputs of an adjustment, in `apply`'s order after the result folder."""
        return [self.preset, self.flip_green, self.metalness, *self.sliders.values(), self.brush]

    @property
    def settings_controls(self) -> list[gr.components.Component]:
        """The controls a result's recorded settings set."""
        return [self.preset, self.flip_green, self.metalness, *self.sliders.values()]

    @property
    def panel_outputs(self) -> list[gr.components.Component]:
        """What a new result or Reset sets (`values_for_result`, `reset_values`)."""
        return [*self.settings_controls, self.brush, self.before_after, self.status]


NOTHING_TO_ADJUST = "*Nothing to adjust yet: the panel adjusts this tab's result once there is one.*"


def create_adjust_panel(name: str) -> AdjustPanel:
    """Lays out the panel in the current Blocks context; `name` prefixes its element ids."""
    with gr.Accordion("Adjust the maps (applied live; exports use the adjusted maps)", open=True):
        status = gr.Markdown(NOTHING_TO_ADJUST, elem_id=f"{name}-adjust-status")  # a result's values replace it
        with gr.Row():
            preset = gr.Dropdown(
                PRESET_CHOICES, value=NO_PRESET, label="Surface preset", elem_id=f"{name}-adjust-preset"
            )
            metalness = gr.Radio(
                [(label, mode) for mode, label in METALNESS_LABELS.items()],
                value="estimate",
                label="Metalness",
                elem_id=f"{name}-adjust-metalness",
            )
            flip_green = gr.Checkbox(value=False, label="Flip the normal's green", elem_id=f"{name}-adjust-flip")
        sliders: dict[str, gr.Slider] = {}
        for row in (SLIDERS[0:3], SLIDERS[3:6], SLIDERS[6:10], SLIDERS[10:]):
            with gr.Row():
                for field, label, low, high, step in row:
                    sliders[field] = gr.Slider(
                        low,
                        high,
                        value=NEUTRAL[field],
                        step=step,
                        label=label,
                        elem_id=f"{name}-adjust-{field.replace('_', '-')}",
                    )
        with gr.Row():
            brush = gr.ImageEditor(
                label="Metal brush (paint metal areas)",
                type="numpy",
                image_mode="RGBA",
                sources=(),
                brush=gr.Brush(colors=["#33ccff"], color_mode="fixed", default_size=24),
                transforms=(),
                layers=False,
                elem_id=f"{name}-adjust-brush",
            )
            before_after = gr.ImageSlider(
                label="Relit: before | after", type="filepath", interactive=False, elem_id=f"{name}-adjust-compare"
            )
        with gr.Row():
            apply_brush = gr.Button("Apply the metal brush", size="sm", elem_id=f"{name}-adjust-brush-apply")
            reset = gr.Button("Reset the adjustments", size="sm", elem_id=f"{name}-adjust-reset")
    return AdjustPanel(preset, sliders, flip_green, metalness, brush, apply_brush, reset, before_after, status)


def adjust_result(
    workspace: Workspace,
    cache: AdjustCache,
    folder: str | None,
    preset: str | None,
    flip_green: bool,
    metalness: str,
    *rest: Any,
) -> tuple[Path, Material, Material]:
    """Applies the panel's settings to the unadjusted maps of the result in `folder`, in memory (kept in `cache`
    for `save_adjustment`). `rest` is the sliders' values in `SLIDERS` order, then the brush. Returns the result
    folder, the unadjusted and the adjusted material."""
    path = workspace.check_result(folder)
    values = dict(zip((field for field, *_ in SLIDERS), rest[: len(SLIDERS)], strict=True))
    brush = rest[len(SLIDERS)]
    settings = settings_from_controls(preset, flip_green, metalness, values)
    source = cache.source(path / MATERIAL_DIR)
    mask = metal_mask_tensor(brush, source.size)
    if mask is None and brush is None:
        mask = load_metal_mask(path / MATERIAL_DIR)  # the brush was not shown yet: keep the saved strokes
    adjusted = adjust_material(source, metal_mask=mask, **settings)
    cache.keep(path, adjusted)
    return path, source, adjusted


def save_adjustment(
    workspace: Workspace,
    cache: AdjustCache,
    folder: str | None,
    alongside: Callable[[Path, Material], T] | None = None,
) -> tuple[Path, Material, T | None] | None:
    """Saves the latest adjustment of the result in `folder` over its maps (the unadjusted ones in `source/`), once
    the files made from the old maps (exports, `.glb`, renamed downloads) are forgotten; `alongside(folder,
    adjusted)` (the downloads of the adjusted material, say) runs side by side with the save, in this thread.
    Returns the result folder, the saved material and what `alongside` returned; None when there is nothing new to
    save (a later move already saved it)."""
    path = workspace.check_result(folder)
    adjusted = cache.take(path)
    if adjusted is None:
        return None
    _forget_derived_files(path)
    with ThreadPoolExecutor(max_workers=1) as pool:
        saving = pool.submit(adjusted.save, path / MATERIAL_DIR, overwrite=True)
        made = alongside(path, adjusted) if alongside is not None else None
        saving.result()
    return path, adjusted, made


def map_thumbnails(
    path: Path, material: Material, labels: dict[str, str], side: int = THUMBNAIL_SIDE
) -> list[tuple[str, str]]:
    """The gallery of an adjustment being previewed: each map at most `side` pixels (8-bit), captioned by `labels`,
    written under the result's `previews/` (the full maps follow with `save_adjustment`)."""
    folder = path / "previews" / f"maps_{time.monotonic_ns()}"
    small = material.downscaled(side)
    return [(str(save_image(folder / f"{name}.png", tensor)), labels[name]) for name, tensor in small.maps.items()]


def relit_small(material: Material, lights: Lights, side: int = THUMBNAIL_SIDE) -> torch.Tensor:
    """The material relit, at most `side` pixels (the maps area-averaged first, as the tiled preview's are)."""
    return relit_tiling(material, lights, repeats=1, max_side=side)[0].clamp(0, 1)


def adjustment_previews(
    path: Path,
    source: Material,
    adjusted: Material,
    lights: Lights,
    tiled_side: int,
    shape: str,
    labels: dict[str, str],
) -> tuple[str, str, tuple[str, str], list[tuple[str, str]], str]:
    """The previews of an adjustment, quick to make: the 3x3 tiled preview (at most `tiled_side`), then, of the
    adjusted material at most `THUMBNAIL_SIDE`, the relit preview and the before/after of it, the maps' thumbnails
    (captioned by `labels`) and the 3D preview on `shape` (a `.glb`; the full-size one comes with the downloads),
    all written under the result's `previews/`. Returns the tiled and relit files, the before/after, the gallery
    and the `.glb`."""
    stamp = time.monotonic_ns()
    small = adjusted.downscaled(THUMBNAIL_SIDE)
    tiled = relit_tiling(adjusted, lights, repeats=3, max_side=tiled_side)[0].clamp(0, 1)
    after = relit_small(small, lights)
    tag = "_".join(f"{value:.3f}" for value in lights.vectors.flatten().tolist())
    before_file = path / "previews" / f"before_{tag}.png"
    if not before_file.is_file():
        save_image(before_file, relit_small(source, lights))
    tiled_file = save_image(path / "previews" / f"tiled_adjusted_{stamp}.png", tiled)
    after_file = save_image(path / "previews" / f"relit_adjusted_{stamp}.png", after)
    gallery = map_thumbnails(path, small, labels)
    glb = export_glb(small, path / "previews" / f"{shape}_adjusted_{stamp}.glb", mesh=shape)
    return str(tiled_file), str(after_file), (str(before_file), str(after_file)), gallery, str(glb)


def values_for_result(workspace: Workspace, folder: str | None) -> list[Any]:
    """The panel's control values for a new result (its recorded settings, neutral if none) and the brush's
    background (the result's texture), in `settings_controls` order, then the brush, the before/after and the
    status."""
    try:
        path = workspace.check_result(folder)
    except InputError:
        return [gr.skip()] * (3 + len(SLIDERS) + 3)
    preset, flip, metalness, values = controls_from_settings(recorded_adjustments(path / MATERIAL_DIR))
    brush = _brush_value(path)
    applied = preset != NO_PRESET and f"the **{SURFACE_PRESETS[preset].label}** preset"
    status = f"Adjusted with {applied} (from the prompt's words)." if applied else ""
    return [preset, flip, metalness, *(values[field] for field, *_ in SLIDERS), brush, None, status]


def preset_controls(preset: str | None) -> tuple[str, float, float]:
    """The metalness mode and roughness range a chosen preset puts on their controls (neutral for none)."""
    given = SURFACE_PRESETS[preset].settings if preset in SURFACE_PRESETS else {}
    low, high = given.get("roughness_range", (0.0, 1.0))
    return given.get("metalness", "estimate"), float(low), float(high)


def neutral_controls() -> list[Any]:
    """The panel's controls at their neutral values, in `settings_controls` order."""
    return [NO_PRESET, False, "estimate", *(NEUTRAL[field] for field, *_ in SLIDERS)]


def _brush_value(path: Path) -> dict:
    """The brush with the result's texture as its background and no strokes."""
    return {"background": str(path / TEXTURE_FILE), "layers": [], "composite": None}


def reset_values(workspace: Workspace, folder: str | None) -> list[Any]:
    """Reset: the neutral controls and a brush without strokes, in `panel_outputs` order."""
    try:
        path = workspace.check_result(folder)
    except InputError:
        return [*neutral_controls(), gr.skip(), gr.skip(), ""]
    return [*neutral_controls(), _brush_value(path), None, ""]
