"""Edit tab: paint a mask over a texture and regenerate that region; the rest of the material stays bit-identical.

With SDXL the masked region is repainted by the (seamless) inpainting pipeline and re-estimated
(`chord_pipeline.pipelines.generation.edit_material`). Offline, a labelled fallback pastes a procedural material
chosen from the prompt's keywords into the region (`composite_materials`), with the same feathered seam.
"""

import gradio as gr
import numpy as np
import torch

from chord_pipeline.data.rendering import render_training_image
from chord_pipeline.materials import Material
from chord_pipeline.physics.render import Lights
from chord_pipeline.pipelines.generation.editing import composite_materials, edit_material, feather_mask
from chord_pipeline.procedural import generate_material
from chord_pipeline.utils.validation import size_problem

from .context import AppContext, CancelToken, connect_job, progress_step
from .files import InputError, editor_upload, mask_from_editor
from .material_view import create_material_view, result_note
from .models import describe_estimator
from .text_to_material import check_prompt, check_seed, offline_match

NAME = "edit"
TITLE = "Edit"
BACKENDS = ("SDXL inpainting + Chord", "Procedural (offline)")
SIZE_MULTIPLE = 8  # SDXL's VAE


def editor_texture(context: AppContext, value: dict | None) -> torch.Tensor:
    """The editor's background as `[1, 3, H, W]` in [0, 1], within the size limit."""
    background = None if not value else value.get("background")
    if background is None:
        raise InputError("Texture: upload the texture to edit into the editor first.")
    array = np.asarray(background)
    if array.ndim != 3 or array.shape[2] not in (3, 4):
        raise InputError(f"Texture: expected an RGB image, got an array of shape {array.shape}.")
    height, width = array.shape[:2]
    limit = context.settings.max_resolution
    if max(height, width) > limit:
        raise InputError(f"Texture: the image is {width}x{height}; the largest side allowed here is {limit} px.")
    problem = size_problem(width, height)
    if problem is not None:
        raise InputError(f"Texture: the image {problem}.")
    return torch.from_numpy(array[..., :3].astype(np.float32) / 255.0).permute(2, 0, 1)[None].contiguous()


def edit_region(
    context: AppContext,
    value: dict | None,
    prompt: str | None,
    backend: str,
    feather: float,
    seed: float | None,
    steps: float,
    token: CancelToken,
    progress: gr.Progress | None = None,
) -> tuple[Material, str, torch.Tensor]:
    prompt = check_prompt(prompt)
    if backend not in BACKENDS:
        raise InputError(f"Backend must be one of {BACKENDS}, got {backend!r}.")
    match = offline_match(prompt) if backend == BACKENDS[1] else None  # says first what offline cannot paint
    texture = editor_texture(context, value)
    height, width = texture.shape[-2:]
    mask = mask_from_editor(value, (height, width))
    seed_value = check_seed(seed)
    if backend == BACKENDS[0] and (height % SIZE_MULTIPLE or width % SIZE_MULTIPLE):
        raise InputError(f"Texture: SDXL needs sides that are multiples of 8, got {width}x{height}; crop it first.")
    progress_step(progress, 0.05, "Estimating the texture's material")
    estimator = context.models.estimator()
    original = estimator.estimate(
        texture, {"name": "edited", "source": "edit tab"}, callback_on_step_end=token.chain_callback()
    )
    token.check()
    if match is not None:
        patch = generate_material(match.family, (height, width), seed=seed_value or 0, **match.params)
        material = composite_materials(original, patch, mask, feather=float(feather))
        weight = feather_mask(mask, float(feather), size=(height, width))[0]
        rendered = render_training_image(patch, Lights.directional())[0][0]
        shown = texture[0] * (1 - weight) + rendered * weight
        note = result_note(
            "Offline fallback: procedural patch",
            f"{match.describe()}, pasted into the mask over the material estimated by "
            f"{describe_estimator(estimator)} Outside the mask every map is unchanged.",
        )
        return material, note, shown
    progress_step(progress, 0.1, "Loading SDXL inpainting")
    generator = context.models.generator()
    result = edit_material(
        generator,
        original,
        texture,
        mask,
        prompt,
        feather=float(feather),
        seed=seed_value,
        num_inference_steps=int(steps),
        callback_on_step_end=token.diffusers_callback(),
    )
    token.check()
    note = result_note(
        "Edited material",
        f"SDXL inpainting `{generator.model_id}` + {describe_estimator(estimator)}; outside the mask every map is "
        "unchanged",
        {"seed": result.seed, "feather": float(feather), "steps": int(steps)},
    )
    return result.material, note, torch.from_numpy(np.asarray(result.texture).copy()).permute(2, 0, 1) / 255.0


def build(context: AppContext) -> None:
    sdxl = context.models.generation_ready()
    gr.Markdown(
        "Upload a texture, paint over the region to change, say what should be there. Only that region changes (the "
        "seam is feathered); every map outside it stays exactly as it was."
    )
    gr.Markdown(f"Generation: {context.models.generation_label()}")
    with gr.Row():
        with gr.Column(scale=1):
            editor = editor_upload(
                context.settings,
                "Texture and mask",
                "Texture",
                elem_id=f"{NAME}-editor",
                type="numpy",
                image_mode="RGBA",
                sources=["upload", "clipboard"],
                brush=gr.Brush(colors=["#ff0066"], color_mode="fixed", default_size=24),
                transforms=(),
                layers=False,
            )
            prompt = gr.Textbox(
                label="What to paint there", placeholder="e.g. mossy cobblestones", elem_id=f"{NAME}-prompt"
            )
            backend = gr.Radio(
                list(BACKENDS), value=BACKENDS[0] if sdxl else BACKENDS[1], label="Backend", visible=sdxl
            )
            feather = gr.Slider(0, 32, value=4, step=1, label="Feather (px)")
            with gr.Accordion("Settings", open=False):
                seed = gr.Number(label="Seed (-1 = random)", value=-1, precision=0)
                steps = gr.Slider(1, 100, value=context.settings.generation_steps, step=1, label="Steps", visible=sdxl)
            with gr.Row():
                run = gr.Button("Regenerate region", variant="primary", elem_id=f"{NAME}-run")
                cancel = gr.Button("Cancel", variant="stop", elem_id=f"{NAME}-cancel")
        with gr.Column(scale=3):
            view = create_material_view(context.workspace, NAME)

    connect_job(
        context,
        NAME,
        edit_region,
        {"editor": editor, "prompt": prompt, "backend": backend, "feather": feather, "seed": seed, "steps": steps},
        view,
        run,
        cancel,
        "edit",
    )


def create_demo(context: AppContext | None = None) -> gr.Blocks:
    """The tab as an app of its own (`python -m demo.edit`)."""
    from .app_shell import standalone

    return standalone(TITLE, build, context)


if __name__ == "__main__":
    from .app_shell import launch

    launch(create_demo())
