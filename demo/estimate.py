"""Estimate tab: upload a texture, get its PBR material (Chord with its weights, else the classic estimator)."""

import dataclasses
from functools import partial
from pathlib import Path
from typing import Any

import gradio as gr
import torch

from chord_pipeline.io.images import probe_image
from chord_pipeline.materials import Material
from chord_pipeline.materials.tiling import TILEABLE_THRESHOLD, tileability
from chord_pipeline.pipelines.classic import MAP_NOTES

from .context import AppContext, CancelToken, connect_job, progress_step
from .examples import example_textures
from .files import InputError, image_upload
from .material_view import create_material_view, result_note
from .models import describe_estimator, estimator_details

NAME = "estimate"
MAKE_TILEABLE_LABEL = "Make tileable first"
TITLE = "Estimate"
DESCRIPTION = (
    "Upload a top-down, evenly lit texture (ideally tileable, lit from the top-left as Chord's generator makes them) "
    "and get its base colour, normal, height, roughness and metalness."
)


def estimate_material(
    context: AppContext,
    image: str | None,
    resolution: float,
    token: CancelToken,
    progress: gr.Progress | None = None,
    make_tileable: bool | None = None,
) -> tuple[Material, str, torch.Tensor]:
    """The tab's work: load the upload (a larger one downscaled to the largest side shown), make it tileable when
    asked (`None`: as the estimator's options say), run the estimator, describe what ran. The texture returned is the
    image estimated (made tileable or not)."""
    original = probe_size(context, image)
    tensor = context.workspace.load_image(image, "Texture", downscale=True)
    resolution = int(resolution or 0)
    progress_step(progress, 0.05, "Loading the estimator")
    estimator = context.models.estimator()
    token.check()
    if resolution and resolution % estimator.size_multiple:
        resolution = max(
            estimator.size_multiple, round(resolution / estimator.size_multiple) * estimator.size_multiple
        )
    estimator = dataclasses.replace(estimator, settings={**estimator.settings, "processing_resolution": resolution})
    progress_step(progress, 0.1, "Estimating the material")
    make_tileable = None if make_tileable is None else bool(make_tileable)
    # Decided here, so that the texture shown is the image estimated (the tileable one when it was made tileable).
    decision = estimator.tiling_decision(tensor, make_tileable=make_tileable)
    material = estimator.estimate(
        tensor,
        {"source": Path(image).name, "name": Path(image).stem[:48] or "material"},
        make_tileable=make_tileable,  # (recorded in the options)
        decision=decision,
        callback_on_step_end=token.chain_callback(),
    )
    height, width = material.size
    details = {"size": f"{width}x{height}", "processing resolution": processing_note(estimator, resolution, tensor)}
    if original is not None and original != (width, height):
        details["size"] += f" (downscaled from {original[0]}x{original[1]}; `chord estimate` keeps full size)"
    tiling = material.metadata.get("tiling", {})
    if "input_seam_score" in tiling:
        if tiling.get("made_tileable"):
            verdict = "did not tile; made tileable first"
        else:
            verdict = "tiles" if material.tileable else "does not tile (estimated without wrap-around)"
        details["input"] = f"{verdict}, seam score {tiling['input_seam_score']:.2f}"
    note = result_note("Estimated material", describe_estimator(estimator), details, estimator_details(estimator))
    return material, note, decision.image


def processing_note(estimator: Any, resolution: int, image: torch.Tensor) -> str:
    """What the processing resolution was for this image: the classic estimator never upsamples (an image smaller
    than the setting is estimated at its own size), Chord runs at the setting whatever the image's size."""
    side = max(image.shape[-2:])
    if not resolution:
        return f"native ({side} px)"
    if estimator.model.get("name") == "classic" and resolution > side:
        return f"native ({side} px; the setting {resolution} is above the image's size, which is not upsampled)"
    return f"{resolution} px (longer side)"


def estimate_job(
    context: AppContext,
    image: str | None,
    resolution: float,
    make_tileable: bool,
    token: CancelToken,
    progress: gr.Progress | None = None,
) -> tuple[Material, str, torch.Tensor]:
    """The Run button's job: `estimate_material` with the tab's make-tileable box."""
    return estimate_material(context, image, resolution, token, progress, make_tileable=bool(make_tileable))


def probe_size(context: AppContext, image: str | None) -> tuple[int, int] | None:
    """The upload's own `(width, height)`, read from its header, or None when there is no readable upload."""
    if not image:
        return None
    try:
        header = probe_image(context.workspace.check_readable(image, "Texture"))
    except (InputError, ValueError):
        return None  # `load_image` says what is wrong
    return header.width, header.height


def tiling_hint(context: AppContext, image: str | None) -> dict:
    """The make-tileable checkbox for a new upload: ticked when its seam score says it does not tile, the score in
    its label."""
    if not image:
        return gr.update(value=False, label=MAKE_TILEABLE_LABEL)
    try:
        tensor = context.workspace.load_image(image, "Texture", downscale=True)
    except InputError:
        return gr.update()
    score = tileability(tensor)
    tiles = score < TILEABLE_THRESHOLD
    verdict = "tiles" if tiles else "does not tile"
    return gr.update(value=not tiles, label=f"{MAKE_TILEABLE_LABEL} (seam score {score:.2f}: it {verdict})")


def build(context: AppContext) -> None:
    """Lays out the tab in the current Blocks context."""
    gr.Markdown(DESCRIPTION)
    backend = gr.Markdown(f"Estimator: {context.models.estimator_label()}", elem_id=f"{NAME}-backend")
    with gr.Accordion("What the classic estimator's maps are good for", open=False):
        gr.Markdown("\n".join(f"- **{name.replace('_', ' ')}**: {note}" for name, note in MAP_NOTES.items()))
    with gr.Row():
        with gr.Column(scale=1):
            image = image_upload(
                context.settings,
                "Texture",
                downscaled=True,
                type="filepath",
                format="png",
                sources=["upload", "clipboard"],
                elem_id=f"{NAME}-input",
            )
            make_tileable = gr.Checkbox(
                value=False,
                label=MAKE_TILEABLE_LABEL,
                info=(
                    "Replaces the strips along the borders so the texture tiles (the 3x3 preview then shows no seam); "
                    f"ticked for you when the upload's seam score is {TILEABLE_THRESHOLD:g} or more."
                ),
                elem_id=f"{NAME}-make-tileable",
            )
            resolution = gr.Slider(
                0,
                2048,
                value=min(context.settings.processing_resolution, 2048),
                step=64,
                label="Processing resolution (0 = the image's own)",
            )
            with gr.Row():
                run = gr.Button("Estimate material", variant="primary", elem_id=f"{NAME}-run")
                cancel = gr.Button("Cancel", variant="stop", elem_id=f"{NAME}-cancel")
            gr.Examples(
                [[str(path)] for path in example_textures(context.settings.examples_dir)],
                inputs=[image],
                label="Examples (procedural materials rendered under Chord's light)",
            )
        with gr.Column(scale=3):
            view = create_material_view(context.workspace, NAME)

    event = connect_job(
        context,
        NAME,
        estimate_job,
        {"image": image, "resolution": resolution, "make_tileable": make_tileable},
        view,
        run,
        cancel,
        NAME,
    )
    event.then(lambda: f"Estimator: {context.models.estimator_label()}", None, backend, api_visibility="private")
    image.upload(partial(tiling_hint, context), image, make_tileable, api_visibility="private")


def create_demo(context: AppContext | None = None) -> gr.Blocks:
    """The tab as an app of its own (`python -m demo.estimate`)."""
    from .app_shell import standalone

    return standalone(TITLE, build, context)


if __name__ == "__main__":
    from .app_shell import launch

    launch(create_demo())
