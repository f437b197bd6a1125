"""The material view every tab ends in: the five maps, a 3x3 tiled preview, relighting, a 3D preview and downloads.

A job saves its material into a fresh result folder with `publish_material`, and the view shows that folder; the
controls (light, shape, export profile) re-read it, so the session holds only the folder's path, never tensors.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

import gradio as gr
import torch

from chord_pipeline.io.images import save_image
from chord_pipeline.maps import MAP_PROPERTIES
from chord_pipeline.materials import MAP_NAMES, Material
from chord_pipeline.materials.export import EXPORT_PROFILES, zip_material
from chord_pipeline.materials.gltf import export_glb
from chord_pipeline.materials.preview import relit_tiling
from chord_pipeline.physics.lighting import CHORD_LIGHT_AZIMUTH
from chord_pipeline.physics.render import Lights, relight

from .adjust_panel import (
    AdjustCache,
    AdjustPanel,
    adjust_result,
    adjustment_previews,
    create_adjust_panel,
    preset_controls,
    reset_values,
    save_adjustment,
    values_for_result,
)
from .files import MATERIAL_DIR, TEXTURE_FILE, InputError, Workspace

# The gallery's captions: each map's label, with what a download needs to know about the normal, the height and AO.
MAP_LABELS = {name: MAP_PROPERTIES[name].label for name in MAP_NAMES} | {
    "normal": "Normal (DirectX)",
    "height": f"Height ({MAP_PROPERTIES['height'].png_bit_depth}-bit)",
    "ambient_occlusion": "AO (computed)",
}
LIGHT_KINDS = ("directional", "point")
SHAPES = ("plane", "sphere")
BIT_DEPTHS = ("8-bit", "16-bit")
DEFAULT_AZIMUTH = CHORD_LIGHT_AZIMUTH  # Chord's light, from the top-left
DEFAULT_ELEVATION = 45.0
# The tiled preview's largest side: 384 px a tile, worth the image's fullscreen button (a result's and a light's
# preview are made at it; an adjustment's quick preview at `ADJUST_PREVIEW_SIDE`, its tiles 256 px).
PREVIEW_SIDE = 1152
ADJUST_PREVIEW_SIDE = 768
POINT_LIGHT_DISTANCE = 8.0  # in the renderer's units (the material spans 10 x 10)


# --- pure helpers (no UI) ---------------------------------------------------------------------------------------


def preview_lights(azimuth: float, elevation: float, kind: str) -> Lights:
    """The light of the relight control: directional from (azimuth, elevation), or a point light that far along it."""
    if kind not in LIGHT_KINDS:
        raise InputError(f"Light type must be one of {LIGHT_KINDS}, got {kind!r}.")
    directional = Lights.from_angles(float(azimuth), float(elevation))
    if kind == "directional":
        return directional
    return Lights.point(directional.vectors * POINT_LIGHT_DISTANCE)


def render_preview(
    material: Material, azimuth: float, elevation: float, kind: str
) -> tuple[torch.Tensor, torch.Tensor]:
    """The relit material `[3, H, W]` and the 3x3 tiled material relit `[3, 3H', 3W']` (at most `PREVIEW_SIDE`).

    The tiling is of the material, rendered once under the one light (`relit_tiling`), not of the relit picture: a
    point light's or a perspective highlight then falls across the tiles as it would on a tiled floor, and a
    material that tiles shows no seam."""
    lights = preview_lights(azimuth, elevation, kind)
    image = relight(material, lights)[0].clamp(0, 1)
    tiled = relit_tiling(material, lights, repeats=3, max_side=PREVIEW_SIDE)[0].clamp(0, 1)
    return image, tiled


def publish_material(material: Material, folder: Path, note: str, texture: torch.Tensor) -> None:
    """Writes a job's result into its `folder`: the texture the material comes from, its maps and the note. The
    previews, `.glb` files and zips are made from them when the view first asks for each."""
    save_image(folder / TEXTURE_FILE, texture.reshape(-1, *texture.shape[-2:]).clamp(0, 1))
    material.save(folder / MATERIAL_DIR, overwrite=True)
    (folder / "note.md").write_text(note, encoding="utf-8")


def check_shape(shape: str) -> str:
    """`shape` if it is one of the 3D preview's `SHAPES`."""
    if shape not in SHAPES:
        raise InputError(f"Preview shape must be one of {SHAPES}, got {shape!r}.")
    return shape


def glb_file(folder: Path, material: Material, shape: str) -> str:
    """The result's `.glb` on `shape` (`"plane"` or `"sphere"`), written on first request."""
    path = folder / f"{check_shape(shape)}.glb"
    if not path.is_file():
        export_glb(material, path, mesh=shape)
    return str(path)


def load_result(workspace: Workspace, folder: str | None) -> tuple[Path, Material]:
    path = workspace.check_result(folder)
    return path, Material.load(path / MATERIAL_DIR)


def relit_files(folder: Path, material: Material, azimuth: float, elevation: float, kind: str) -> tuple[str, str]:
    image, tiled = render_preview(material, azimuth, elevation, kind)
    tag = f"{kind}_{azimuth:.0f}_{elevation:.0f}"
    relit = save_image(folder / "previews" / f"relit_{tag}.png", image)
    tiles = save_image(folder / "previews" / f"tiled_{tag}.png", tiled)
    return str(tiles), str(relit)


def export_zip(folder: Path, material: Material, profile: str, bits: str) -> str:
    if profile not in EXPORT_PROFILES:
        raise InputError(f"Export profile must be one of {tuple(EXPORT_PROFILES)}, got {profile!r}.")
    if bits not in BIT_DEPTHS:
        raise InputError(f"Bit depth must be one of {BIT_DEPTHS}, got {bits!r}.")
    name = material.metadata.get("name") or "chord_material"
    path = folder / "exports" / f"{name}_{profile}_{bits.split('-')[0]}bit.zip"
    if not path.is_file():
        zip_material(material, path, profile=profile, bit_depth=int(bits.split("-")[0]), name=name)
    return str(path)


def saved_maps(folder: Path) -> dict[str, Path]:
    """The map PNGs the result in `folder` has (AO only when it was computed), by map name, in `MAP_NAMES` order."""
    paths = {name: folder / MATERIAL_DIR / f"{name}.png" for name in MAP_NAMES}
    return {name: path for name, path in paths.items() if path.is_file()}


def map_files(folder: Path, glb: str) -> list[str]:
    """The single files offered for download: every map PNG of the result (the normal named by its convention,
    `normal_directx.png`, as the zips' are by their engine's), and the `.glb` being previewed."""
    files = []
    for name, path in saved_maps(folder).items():
        if name == "normal":
            named = folder / "downloads" / "normal_directx.png"
            if not named.is_file():
                named.parent.mkdir(exist_ok=True)
                shutil.copyfile(path, named)
            path = named
        files.append(str(path))
    return files + [glb]


def result_values(
    folder: Path,
    azimuth: float,
    elevation: float,
    kind: str,
    shape: str,
    profile: str,
    bits: str,
    material: Material | None = None,
) -> list[Any]:
    """What the view shows for the result in `folder`, in `MaterialView.outputs` order: the folder, the note, the
    texture, the maps with captions, the tiled and relit previews, the glb of `shape`, the zip, the single files.
    `material` is the folder's material when the caller has it in memory already."""
    material = Material.load(folder / MATERIAL_DIR) if material is None else material
    tiled, relit = relit_files(folder, material, azimuth, elevation, kind)
    gallery, glb, archive, files = download_values(folder, shape, profile, bits, material)
    return [
        str(folder),
        (folder / "note.md").read_text(encoding="utf-8"),
        str(folder / TEXTURE_FILE),
        gallery,
        tiled,
        relit,
        glb,
        archive,
        files,
    ]


def made_downloads(folder: Path, material: Material, shape: str, profile: str, bits: str) -> tuple[str, str]:
    """The `.glb` of `shape` and the zip of the result in `folder`, made from its `material` side by side (their PNG
    encoders release the GIL)."""
    with ThreadPoolExecutor(max_workers=2) as pool:
        glb = pool.submit(glb_file, folder, material, shape)
        archive = pool.submit(export_zip, folder, material, profile, bits)
        return glb.result(), archive.result()


def saved_gallery(folder: Path) -> list[tuple[str, str]]:
    """The saved maps of the result in `folder`, with their captions."""
    return [(str(path), MAP_LABELS[name]) for name, path in saved_maps(folder).items()]


def save_adjustment_downloads(
    workspace: Workspace, cache: AdjustCache, folder: str | None, shape: str, profile: str, bits: str
) -> tuple[list[tuple[str, str]], str, list[str]] | None:
    """The adjust panel's save step: the latest adjustment of the result in `folder` saved over its maps, side by
    side with the full-size `.glb` of `shape` and the zip made from it; returns the saved maps with captions, the zip
    and the single files (the `.glb` among them); None when there is nothing new to save (a later move saves its
    own). The previews, the 3D one included, come with the preview step."""
    downloads = partial(made_downloads, shape=shape, profile=profile, bits=bits)
    saved = save_adjustment(workspace, cache, folder, alongside=downloads)
    if saved is None:
        return None
    path, _, (glb, archive) = saved
    return saved_gallery(path), archive, map_files(path, glb)


def download_values(folder: Path, shape: str, profile: str, bits: str, material: Material) -> list[Any]:
    """The saved maps with captions, the `.glb` of `shape`, the zip and the single files of the result in `folder`
    (what follows a change of its maps), from its `material` in memory."""
    glb, archive = made_downloads(folder, material, shape, profile, bits)
    return [saved_gallery(folder), glb, archive, map_files(folder, glb)]


# --- the UI ---------------------------------------------------------------------------------------------------------


@dataclasses.dataclass
class MaterialView:
    """The view's components. A job fills `outputs` with the values of `MaterialView.show`."""

    workspace: Workspace
    result: gr.State
    note: gr.Markdown
    texture: gr.Image
    maps: gr.Gallery
    tiled: gr.Image
    relit: gr.Image
    azimuth: gr.Slider
    elevation: gr.Slider
    light_kind: gr.Radio
    shape: gr.Radio
    model3d: gr.Model3D
    profile: gr.Dropdown
    bits: gr.Radio
    archive: gr.File
    files: gr.File
    adjust: AdjustPanel
    sources: AdjustCache = dataclasses.field(default_factory=AdjustCache)

    @property
    def outputs(self) -> list[gr.components.Component]:
        return [
            self.result,
            self.note,
            self.texture,
            self.maps,
            self.tiled,
            self.relit,
            self.model3d,
            self.archive,
            self.files,
        ]

    def show(self, folder: Path, *controls: Any, material: Material | None = None) -> list[Any]:
        """The values of `outputs` for the result in `folder` (see `result_values`)."""
        return result_values(folder, *controls, material=material)

    def controls(self) -> list[gr.components.Component]:
        return [self.azimuth, self.elevation, self.light_kind, self.shape, self.profile, self.bits]

    def wire(self) -> None:
        """Connects the light, shape and export controls (cheap: they re-read the result folder)."""

        def update_light(folder, azimuth, elevation, kind):
            try:
                path, material = load_result(self.workspace, folder)
                return relit_files(path, material, azimuth, elevation, kind)
            except InputError as err:
                raise gr.Error(str(err)) from None

        def update_shape(folder, shape):
            try:
                path, material = load_result(self.workspace, folder)
                glb = glb_file(path, material, shape)
            except InputError as err:
                raise gr.Error(str(err)) from None
            return glb, map_files(path, glb)

        def update_archive(folder, profile, bits):
            try:
                path, material = load_result(self.workspace, folder)
                return export_zip(path, material, profile, bits)
            except InputError as err:
                raise gr.Error(str(err)) from None

        # `input` fires on every user change (dragging, typing a value and Enter, arrow keys); "always_last" renders
        # only the latest light once the render in progress is done.
        gr.on(
            [self.azimuth.input, self.elevation.input, self.light_kind.change],
            update_light,
            [self.result, self.azimuth, self.elevation, self.light_kind],
            [self.tiled, self.relit],
            api_visibility="private",
            queue=False,
            trigger_mode="always_last",
        )
        self.shape.change(
            update_shape, [self.result, self.shape], [self.model3d, self.files], api_visibility="private", queue=False
        )
        for control in (self.profile, self.bits):
            control.change(
                update_archive,
                [self.result, self.profile, self.bits],
                self.archive,
                api_visibility="private",
                queue=False,
            )
        self.wire_adjust()

    def wire_adjust(self) -> None:
        """Connects the adjust panel: any change re-applies every setting and refreshes the maps, the previews, the
        before/after, the `.glb` and the downloads (only the latest change is applied once one is in progress)."""
        panel = self.adjust

        def preview(folder, *values):
            own, controls = values[: len(panel.controls)], values[len(panel.controls) :]
            try:
                path, source, adjusted = adjust_result(self.workspace, self.sources, folder, *own)
                lights = preview_lights(*controls[:3])
                tiled, relit, before_after, gallery, model = adjustment_previews(
                    path, source, adjusted, lights, ADJUST_PREVIEW_SIDE, check_shape(controls[3]), MAP_LABELS
                )
            except InputError as err:
                gr.Warning(str(err), title="Please check the adjustment", duration=15)
                return [gr.skip()] * 6
            return [gallery, tiled, relit, before_after, model, "Adjusted; saving the maps and the downloads..."]

        def save(folder, *controls):
            try:
                saved = save_adjustment_downloads(self.workspace, self.sources, folder, *controls[3:])
                if saved is None:  # a later move saves its own
                    return [gr.skip()] * 4
                gallery, archive, files = saved
            except InputError as err:
                gr.Warning(str(err), title="Please check the adjustment", duration=15)
                return [gr.skip()] * 4
            return [gallery, archive, files, "Adjusted: the maps and the downloads are up to date."]

        inputs = [self.result, *panel.controls, *self.controls()]
        shown = [self.maps, self.tiled, self.relit, panel.before_after, self.model3d, panel.status]
        saved = [self.maps, self.archive, self.files, panel.status]
        # The views keep the last adjustment visible while the next is made (a runtime display, no spinner over them).
        options = {"api_visibility": "private", "trigger_mode": "always_last", "show_progress": "minimal"}

        def then_save(event: Any) -> None:
            event.then(save, [self.result, *self.controls()], saved, **options)

        def chain(event: Any) -> None:
            then_save(event.then(preview, inputs, shown, **options))

        triggers = [slider.release for slider in panel.sliders.values()]
        # The brush applies on its button: a new result sets the brush's background, and that must not adjust.
        triggers += [panel.flip_green.input, panel.metalness.input, panel.apply_brush.click]
        then_save(gr.on(triggers, preview, inputs, shown, **options))
        chain(
            panel.preset.input(
                preset_controls,
                panel.preset,
                [panel.metalness, panel.sliders["roughness_low"], panel.sliders["roughness_high"]],
                api_visibility="private",
                queue=False,
            )
        )
        chain(
            panel.reset.click(
                partial(reset_values, self.workspace), self.result, panel.panel_outputs, api_visibility="private"
            )
        )

    def after_result(self, event: Any) -> None:
        """After `event` shows a new result: the panel takes the result's recorded settings (a Text to Material
        preset picked by the prompt, say) and its texture for the brush."""
        event.success(
            partial(values_for_result, self.workspace),
            self.result,
            self.adjust.panel_outputs,
            api_visibility="private",
        )


def create_material_view(workspace: Workspace, name: str) -> MaterialView:
    """Lays out the material view in the current Blocks context; `name` prefixes its element ids (`<name>-maps`,
    `<name>-zip`, ...), which must be unique in the page."""
    result = gr.State(None)
    note = gr.Markdown(elem_id=f"{name}-note")
    with gr.Row():
        with gr.Column(scale=3):
            texture = gr.Image(
                label="Texture (the image behind the maps)", type="filepath", interactive=False, height=256
            )
            maps = gr.Gallery(
                label="Maps (click one to see it large)",
                columns=3,
                height="auto",
                object_fit="contain",
                elem_id=f"{name}-maps",
            )
            with gr.Row():
                tiled = gr.Image(
                    label="3x3 tiled preview (relit)",  # its fullscreen button enlarges it
                    type="filepath",
                    interactive=False,
                    elem_id=f"{name}-tiled",
                )
                relit = gr.Image(label="Relit", type="filepath", interactive=False, elem_id=f"{name}-relit")
            with gr.Row():
                azimuth = gr.Slider(
                    0,
                    360,
                    value=DEFAULT_AZIMUTH,
                    step=5,
                    label="Light azimuth (deg, 135 = top-left)",
                    elem_id=f"{name}-azimuth",
                )
                elevation = gr.Slider(
                    5, 90, value=DEFAULT_ELEVATION, step=5, label="Light elevation (deg)", elem_id=f"{name}-elevation"
                )
                light_kind = gr.Radio(
                    list(LIGHT_KINDS), value="directional", label="Light type", elem_id=f"{name}-light"
                )
        with gr.Column(scale=2):
            model3d = gr.Model3D(label="3D preview (.glb)", height=360, clear_color=(0.12, 0.12, 0.12, 1.0))
            shape = gr.Radio(list(SHAPES), value="sphere", label="Preview shape", elem_id=f"{name}-shape")
            with gr.Row():
                profile = gr.Dropdown(list(EXPORT_PROFILES), value="gltf", label="Export profile")
                bits = gr.Radio(list(BIT_DEPTHS), value="8-bit", label="Map bit depth (height is 16-bit)")
            archive = gr.File(label="Download (zip)", interactive=False, elem_id=f"{name}-zip")
            files = gr.File(
                label="Single maps and .glb", file_count="multiple", interactive=False, elem_id=f"{name}-files"
            )
    view = MaterialView(
        workspace,
        result,
        note,
        texture,
        maps,
        tiled,
        relit,
        azimuth,
        elevation,
        light_kind,
        shape,
        model3d,
        profile,
        bits,
        archive,
        files,
        create_adjust_panel(name),
    )
    view.wire()
    return view


def result_note(title: str, backend: str, details: dict[str, Any] | None = None, more: str | None = None) -> str:
    """The Markdown shown above a result: what ran (one line), the settings that matter, and `more` (why this
    backend, what it means) behind a disclosure."""
    lines = [f"**{title}** - {backend}"]
    if details:
        lines.append("")
        lines.append(
            " · ".join(
                f"{key}: `{json.dumps(value) if not isinstance(value, str) else value}`"
                for key, value in details.items()
            )
        )
    if more:
        lines += ["", "<details><summary>About this result</summary>", "", more, "", "</details>"]
    return "\n".join(lines)
