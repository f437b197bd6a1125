"""Image to Material tab: a reference image guides SDXL (as an img2img start or through an IP-Adapter), and the
tileable result is estimated. Needs SDXL (and the IP-Adapter for the style mode); the tab says how to get them.
To estimate an existing texture as it is, use the Estimate tab."""

import gradio as gr
import torch

from chord_pipeline.io.images import load_image
from chord_pipeline.materials import Material

from .context import AppContext, CancelToken, connect_job, progress_step
from .files import InputError, image_upload
from .material_view import create_material_view, result_note
from .models import describe_estimator
from .text_to_material import check_seed

TITLE = "Image to Material"
MODES = ("Variation (img2img)", "Style (IP-Adapter)")


def image_to_material(
    context: AppContext,
    reference: str | None,
    prompt: str | None,
    mode: str,
    strength: float,
    seed: float | None,
    steps: float,
    token: CancelToken,
    progress: gr.Progress | None = None,
) -> tuple[Material, str, torch.Tensor]:
    image = context.workspace.load_image(reference, "Reference image")
    if mode not in MODES:
        raise InputError(f"Mode must be one of {MODES}, got {mode!r}.")
    if not 0.0 < float(strength) <= 1.0:
        raise InputError(f"Strength must be in (0, 1], got {strength}.")
    prompt = (prompt or "").strip() or "texture"
    seed_value = check_seed(seed)
    size = context.models.generation_size
    progress_step(progress, 0.02, "Loading SDXL")
    style = mode == MODES[1]
    generator = context.models.generator(ip_adapter=style)
    token.check()
    kwargs = (
        {"ip_adapter_image": image, "ip_adapter_scale": float(strength)}
        if style
        else {"reference_image": image, "strength": float(strength)}
    )
    result = generator(
        prompt,
        seed=seed_value,
        num_inference_steps=int(steps),
        height=size,
        width=size,
        callback_on_step_end=token.diffusers_callback(),
        estimator_kwargs={"processing_resolution": context.settings.processing_resolution},
        **kwargs,
    )
    token.check()
    result.material.metadata["name"] = "from_reference"
    note = result_note(
        f"Material from a reference image ({mode})",
        f"SDXL `{generator.model_id}` + {describe_estimator(context.models.estimator())}",
        {"seed": result.seed, "strength": float(strength), "steps": int(steps), "size": f"{size}x{size}"},
    )
    return result.material, note, load_image(result.texture)[0]


def build(context: AppContext) -> None:
    gr.Markdown(
        "Give a reference photo or texture: **Variation** starts SDXL from it (strength = how much changes), "
        "**Style** keeps its look through an IP-Adapter (strength = adapter scale). The result tiles."
    )
    gr.Markdown(f"Generation: {context.models.generation_label()}")
    with gr.Row():
        with gr.Column(scale=1):
            reference = image_upload(label="Reference image", type="filepath", format="png")
            prompt = gr.Textbox(label="Prompt (optional)", placeholder="weathered oak planks")
            mode = gr.Radio(list(MODES), value=MODES[0], label="Mode")
            strength = gr.Slider(0.05, 1.0, value=0.75, step=0.05, label="Strength")
            with gr.Accordion("Settings", open=False):
                seed = gr.Number(label="Seed (-1 = random)", value=-1, precision=0)
                steps = gr.Slider(1, 100, value=context.settings.generation_steps, step=1, label="Steps")
            with gr.Row():
                run = gr.Button("Generate material", variant="primary")
                cancel = gr.Button("Cancel", variant="stop")
        with gr.Column(scale=3):
            view = create_material_view(context.workspace, "image")

    connect_job(
        context,
        "image",
        image_to_material,
        {"reference": reference, "prompt": prompt, "mode": mode, "strength": strength, "seed": seed, "steps": steps},
        view,
        run,
        cancel,
        "image_to_material",
    )


def create_demo(context: AppContext | None = None) -> gr.Blocks:
    """The tab as an app of its own (`python -m demo.image_to_material`)."""
    from .app_shell import standalone

    return standalone(TITLE, build, context)


if __name__ == "__main__":
    from .app_shell import launch

    launch(create_demo())
