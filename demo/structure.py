"""Structure tab: a layout to follow (edges, line art or depth, made from an upload by the library's periodic
preprocessors) drives SDXL through a ControlNet; the tileable result is estimated.

The control preview works offline (the preprocessors need no weights). Generating needs SDXL and the ControlNet;
offline, the material is built from the control map itself (`procedural.structure.material_from_control`: depth or
line art as height, normal from height, colours and roughness from the palette the prompt names).
"""

import gradio as gr
import torch

from chord_pipeline.data.rendering import render_training_image
from chord_pipeline.io.images import load_image, save_image
from chord_pipeline.materials import Material
from chord_pipeline.physics.render import Lights
from chord_pipeline.pipelines.generation.control import CONTROL_KINDS, CONTROL_SIGNALS, control_image
from chord_pipeline.procedural.structure import material_from_control

from .context import AppContext, CancelToken, connect_job, progress_step
from .files import InputError, image_upload
from .material_view import create_material_view, result_note
from .models import describe_estimator, estimator_details
from .text_to_material import check_prompt, check_seed

NAME = "structure"
TITLE = "Structure"
BACKENDS = ("SDXL + ControlNet + Chord", "Offline: from the control map")
KIND_HELP = {kind: signal.description for kind, signal in CONTROL_SIGNALS.items()}


def make_control(context: AppContext, source: str | None, kind: str, size: int) -> torch.Tensor:
    """The ControlNet condition `[1, 3, size, size]` of `kind` from the uploaded `source`."""
    if kind not in CONTROL_KINDS:
        raise InputError(f"Control type must be one of {CONTROL_KINDS}, got {kind!r}.")
    channels = CONTROL_SIGNALS[kind].input_channels
    image = context.workspace.load_image(source, "Structure image", channels=channels)
    return control_image(kind, image, size=(size, size))


def preview_control(context: AppContext, source: str | None, kind: str) -> str:
    control = make_control(context, source, kind, min(context.models.generation_size, 512))
    folder = context.workspace.new_result("control")
    return str(save_image(folder / f"control_{kind}.png", control[0]))


def structure_to_material(
    context: AppContext,
    source: str | None,
    kind: str,
    prompt: str | None,
    backend: str,
    scale: float,
    seed: float | None,
    steps: float,
    token: CancelToken,
    progress: gr.Progress | None = None,
) -> tuple[Material, str, torch.Tensor]:
    prompt = check_prompt(prompt)
    seed_value = check_seed(seed)
    if backend not in BACKENDS:
        raise InputError(f"Backend must be one of {BACKENDS}, got {backend!r}.")
    size = context.models.generation_size
    control = make_control(context, source, kind, size)
    if backend == BACKENDS[1]:
        progress_step(progress, 0.1, f"Building the material from the {kind} map")
        material = material_from_control(control, kind, prompt, seed=seed_value or 0)
        material.metadata["name"] = f"structure_{kind}"
        note = result_note(
            f"Offline: a material from the {kind} map",
            material.metadata.get("prompt_match", "procedural palette"),
            {"size": context.models.size_note(sdxl=False)},
            f"No generation: the {kind} map is the height (normal from its slopes), and the colours and roughness "
            "come from the procedural palette the prompt's words name. The texture shows the material under Chord's "
            "light (*Preview control map* shows the map it was built from).",
        )
        return material, note, render_training_image(material, Lights.directional())[0][0]
    progress_step(progress, 0.02, f"Loading SDXL and the {kind} ControlNet")
    generator = context.models.generator(controlnet=kind)
    token.check()
    result = generator(
        prompt,
        control_image=control,
        controlnet=context.models.controlnet(kind),
        controlnet_conditioning_scale=float(scale),
        seed=seed_value,
        num_inference_steps=int(steps),
        height=size,
        width=size,
        callback_on_step_end=token.diffusers_callback(),
        estimator_kwargs={"processing_resolution": context.settings.processing_resolution},
    )
    token.check()
    result.material.metadata["name"] = f"structure_{kind}"
    note = result_note(
        f"Material following a {kind} map",
        f"SDXL `{generator.model_id}` + ControlNet `{context.settings.controlnets[kind]}` + "
        f"{describe_estimator(context.models.estimator())}",
        {
            "seed": result.seed,
            "control scale": float(scale),
            "steps": int(steps),
            "size": context.models.size_note(),
        },
        estimator_details(context.models.estimator()),
    )
    return result.material, note, load_image(result.texture)[0]


def build(context: AppContext) -> None:
    gr.Markdown(
        "Upload a layout (a sketch, a photo, a height map), pick how to read it, check the control map, then generate "
        "a material that follows it. " + "; ".join(f"**{kind}**: {text}" for kind, text in KIND_HELP.items()) + "."
    )
    ready = context.models.generation_ready(controlnet=CONTROL_KINDS[0])
    gr.Markdown(f"Generation: {context.models.generation_label(controlnet=CONTROL_KINDS[0])}")
    with gr.Row():
        with gr.Column(scale=1):
            source = image_upload(context.settings, "Structure image", type="filepath", format="png")
            kind = gr.Radio(list(CONTROL_KINDS), value=CONTROL_KINDS[0], label="Control type")
            preview_button = gr.Button("Preview control map")
            control = gr.Image(label="Control map", type="filepath", interactive=False)
            prompt = gr.Textbox(label="Prompt", placeholder="e.g. ornate stone carving")
            backend = gr.Radio(
                list(BACKENDS), value=BACKENDS[0] if ready else BACKENDS[1], label="Backend", visible=ready
            )
            scale = gr.Slider(0.0, 2.0, value=0.8, step=0.05, label="Control strength (SDXL)", visible=ready)
            with gr.Accordion("Settings", open=False):
                seed = gr.Number(label="Seed (-1 = random)", value=-1, precision=0)
                steps = gr.Slider(
                    1, 100, value=context.settings.generation_steps, step=1, label="Steps", visible=ready
                )
            with gr.Row():
                run = gr.Button("Generate material", variant="primary", elem_id=f"{NAME}-run")
                cancel = gr.Button("Cancel", variant="stop", elem_id=f"{NAME}-cancel")
        with gr.Column(scale=3):
            view = create_material_view(context.workspace, NAME)

    def preview(source, kind):
        try:
            return preview_control(context, source, kind)
        except InputError as err:
            raise gr.Error(str(err), title="Please check the input", print_exception=False) from None

    preview_button.click(preview, [source, kind], control, api_name="control_map")

    def refresh(source, kind):  # a preview of another control type would be stale: make this one's, or clear it
        return preview(source, kind) if source else None

    kind.change(refresh, [source, kind], control, api_visibility="private")
    source.change(lambda: None, None, control, api_visibility="private", queue=False)

    connect_job(
        context,
        NAME,
        structure_to_material,
        {
            "source": source,
            "kind": kind,
            "prompt": prompt,
            "backend": backend,
            "scale": scale,
            "seed": seed,
            "steps": steps,
        },
        view,
        run,
        cancel,
        "structure_to_material",
    )


def create_demo(context: AppContext | None = None) -> gr.Blocks:
    """The tab as an app of its own (`python -m demo.structure`)."""
    from .app_shell import standalone

    return standalone(TITLE, build, context)


if __name__ == "__main__":
    from .app_shell import launch

    launch(create_demo())
