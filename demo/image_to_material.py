"""Image to Material tab: a reference image guides SDXL (as an img2img start or through an IP-Adapter), and the
tileable result is estimated. Needs SDXL (and the IP-Adapter for the style mode); the tab says how to get them.

Offline (no SDXL) the reference itself becomes the material: made tileable when it does not tile
(`chord_pipeline.materials.tiling.make_tileable`, no weights) and estimated, so a phone photo of a wall gives a
seamless material. To estimate an existing texture exactly as it is, use the Estimate tab."""

import gradio as gr
import torch

from chord_pipeline.io.images import load_image
from chord_pipeline.materials import Material

from .context import AppContext, CancelToken, connect_job, progress_step
from .files import InputError, image_upload
from .material_view import create_material_view, result_note
from .models import describe_estimator, estimator_details
from .text_to_material import check_seed

NAME = "image"
TITLE = "Image to Material"
BACKENDS = ("SDXL + Chord", "Offline: the reference, made tileable")
MODES = ("Variation (img2img)", "Style (IP-Adapter)")


def reference_material(
    context: AppContext, image: torch.Tensor, progress: gr.Progress | None = None
) -> tuple[Material, str, torch.Tensor]:
    """The offline path: the reference made tileable when it does not tile, then estimated."""
    progress_step(progress, 0.05, "Loading the estimator")
    estimator = context.models.estimator()
    progress_step(progress, 0.1, "Making the reference tileable and estimating it")
    decision = estimator.tiling_decision(image, make_tileable=True)
    material = estimator.estimate(
        image, {"name": "from_reference", "source": "reference"}, make_tileable=True, decision=decision
    )
    tiling = material.metadata["tiling"]
    texture = decision.image  # the image that was estimated
    what = "made tileable" if tiling["made_tileable"] else "already tileable"
    note = result_note(
        "Offline: the reference as a material",
        describe_estimator(estimator),
        {
            "reference": f"{what} (seam score {tiling['input_seam_score']:.2f})",
            "size": f"{image.shape[-1]}x{image.shape[-2]}",
        },
        "The offline path generates nothing: the reference itself was made seamless (its border strips "
        "replaced by its centre along minimum-error cuts) and estimated. " + estimator_details(estimator),
    )
    return material, note, texture


def image_to_material(
    context: AppContext,
    reference: str | None,
    prompt: str | None,
    backend: str,
    mode: str,
    strength: float,
    seed: float | None,
    steps: float,
    token: CancelToken,
    progress: gr.Progress | None = None,
) -> tuple[Material, str, torch.Tensor]:
    image = context.workspace.load_image(reference, "Reference image")
    if backend not in BACKENDS:
        raise InputError(f"Backend must be one of {BACKENDS}, got {backend!r}.")
    if backend == BACKENDS[1]:
        return reference_material(context, image, progress)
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
        estimator_details(context.models.estimator()),
    )
    return result.material, note, load_image(result.texture)[0]


INTRO = (
    "Give a reference photo or texture: **Variation** starts SDXL from it (strength = how much changes), "
    "**Style** keeps its look through an IP-Adapter (strength = adapter scale). The result tiles."
)
# SDXL's controls are hidden while it is absent: the intro names only what the tab does then.
INTRO_OFFLINE = (
    "Give a reference photo or texture: it is made tileable and estimated into a material. With SDXL loaded, "
    "this tab also makes variations of it and new textures in its style."
)


def build(context: AppContext) -> None:
    ready = context.models.generation_ready()
    gr.Markdown(INTRO if ready else INTRO_OFFLINE)
    gr.Markdown(f"Generation: {context.models.generation_label()}")
    with gr.Row():
        with gr.Column(scale=1):
            reference = image_upload(context.settings, "Reference image", type="filepath", format="png")
            # Offline the reference is made tileable and estimated: the SDXL controls have nothing to act on.
            prompt = gr.Textbox(
                "", label="Prompt (optional, SDXL)", placeholder="e.g. weathered oak planks", visible=ready
            )
            backend = gr.Radio(
                list(BACKENDS), value=BACKENDS[0] if ready else BACKENDS[1], label="Backend", visible=ready
            )
            mode = gr.Radio(list(MODES), value=MODES[0], label="Mode (SDXL)", visible=ready)
            strength = gr.Slider(0.05, 1.0, value=0.75, step=0.05, label="Strength", visible=ready)
            with gr.Accordion("Settings", open=False, visible=ready):
                seed = gr.Number(label="Seed (-1 = random)", value=-1, precision=0)
                steps = gr.Slider(1, 100, value=context.settings.generation_steps, step=1, label="Steps")
            with gr.Row():
                run = gr.Button("Generate material", variant="primary", elem_id=f"{NAME}-run")
                cancel = gr.Button("Cancel", variant="stop", elem_id=f"{NAME}-cancel")
        with gr.Column(scale=3):
            view = create_material_view(context.workspace, NAME)

    connect_job(
        context,
        NAME,
        image_to_material,
        {
            "reference": reference,
            "prompt": prompt,
            "backend": backend,
            "mode": mode,
            "strength": strength,
            "seed": seed,
            "steps": steps,
        },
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
