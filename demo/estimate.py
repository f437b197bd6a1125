"""Estimate tab: upload a texture, get its PBR material (Chord with its weights, else the classic estimator)."""

import dataclasses
from pathlib import Path

import gradio as gr
import torch

from chord_pipeline.materials import Material
from chord_pipeline.pipelines.classic import MAP_NOTES

from .context import AppContext, CancelToken, connect_job, progress_step
from .examples import example_textures
from .files import image_upload
from .material_view import create_material_view, result_note
from .models import describe_estimator, estimator_details

NAME = "estimate"
TITLE = "Estimate"
DESCRIPTION = (
    "Upload a top-down, evenly lit texture (ideally tileable, lit from the top-left as Chord's generator makes them) "
    "and get its base colour, normal, height, roughness and metalness."
)


def estimate_material(
    context: AppContext, image: str | None, resolution: float, token: CancelToken, progress: gr.Progress | None = None
) -> tuple[Material, str, torch.Tensor]:
    """The tab's work: load the upload within the limits, run the estimator, describe what ran."""
    tensor = context.workspace.load_image(image, "Texture")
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
    material = estimator.estimate(
        tensor,
        {"source": Path(image).name, "name": Path(image).stem[:48] or "material"},
        callback_on_step_end=token.chain_callback(),
    )
    height, width = material.size
    details = {"size": f"{width}x{height}", "processing resolution": resolution or "native"}
    tiling = material.metadata.get("tiling", {})
    if "input_seam_score" in tiling:
        verdict = "tiles" if material.tileable else "does not tile (estimated without wrap-around)"
        details["input"] = f"{verdict}, seam score {tiling['input_seam_score']:.2f}"
    note = result_note("Estimated material", describe_estimator(estimator), details, estimator_details(estimator))
    return material, note, tensor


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
                type="filepath",
                format="png",
                sources=["upload", "clipboard"],
                elem_id=f"{NAME}-input",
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
        estimate_material,
        {"image": image, "resolution": resolution},
        view,
        run,
        cancel,
        NAME,
    )
    event.then(lambda: f"Estimator: {context.models.estimator_label()}", None, backend, api_visibility="private")


def create_demo(context: AppContext | None = None) -> gr.Blocks:
    """The tab as an app of its own (`python -m demo.estimate`)."""
    from .app_shell import standalone

    return standalone(TITLE, build, context)


if __name__ == "__main__":
    from .app_shell import launch

    launch(create_demo())
