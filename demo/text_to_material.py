"""Text to Material tab: a prompt becomes a tileable texture (SDXL, circular padding), then its PBR material.

Offline (no SDXL on the server) the tab offers a labelled fallback: a procedural material chosen from the prompt's
keywords (`chord_pipeline.procedural.prompts`), estimated like any texture, so the whole view still works.
"""

import gradio as gr
import torch

from chord_pipeline.data.rendering import render_training_image
from chord_pipeline.io.images import load_image
from chord_pipeline.materials import Material
from chord_pipeline.materials.adjust import adjust_material, preset_for_prompt
from chord_pipeline.physics.render import Lights
from chord_pipeline.pipelines.generation.prompts import DEFAULT_NEGATIVE_PROMPT
from chord_pipeline.procedural.prompts import PromptMatch, match_prompt, repertoire

from .context import AppContext, CancelToken, connect_job, progress_step
from .examples import EXAMPLE_PROMPTS
from .files import InputError
from .material_view import create_material_view, result_note
from .models import describe_estimator

NAME = "text"
TITLE = "Text to Material"
BACKENDS = ("SDXL + Chord", "Procedural (offline)")
MAX_SEED = 2**32 - 1


def check_prompt(prompt: str | None) -> str:
    prompt = (prompt or "").strip()
    if not prompt:
        raise InputError("Prompt: describe the material, e.g. 'mossy cobblestones'.")
    if len(prompt) > 500:
        raise InputError("Prompt: keep it under 500 characters (SDXL reads 77 tokens).")
    return prompt


def check_seed(seed: float | None) -> int | None:
    if seed is None or int(seed) < 0:
        return None
    if int(seed) > MAX_SEED:
        raise InputError(f"Seed: use -1 (random) or an integer up to {MAX_SEED}.")
    return int(seed)


def offline_match(prompt: str) -> PromptMatch:
    """The procedural family for `prompt`, or an `InputError` that says no family matches and lists what the
    offline painter can paint (it never paints something else without saying so)."""
    match = match_prompt(prompt)
    if not match.matched:
        words = ", ".join(repr(word) for word in match.ignored) or repr(prompt)
        raise InputError(
            f"Prompt: offline, the procedural painter cannot paint {words}: no procedural material matches. "
            f"It can paint: {repertoire()}. A word in brackets changes the material before it and paints nothing "
            "alone: 'mossy cobblestones' works, 'moss' does not."
        )
    return match


def procedural_texture(prompt: str, size: int, seed: int | None) -> tuple[Material, torch.Tensor, str]:
    """The offline fallback: a procedural material for the prompt, its rendering under Chord's light, and what
    was matched."""
    from chord_pipeline.procedural import generate_material

    match = offline_match(prompt)
    material = generate_material(match.family, size, seed=seed or 0, **match.params)
    texture = render_training_image(material, Lights.directional())[0][0]
    return material, texture, match.describe()


def text_to_material(
    context: AppContext,
    prompt: str,
    backend: str,
    negative_prompt: str,
    seed: float | None,
    steps: float,
    guidance: float,
    token: CancelToken,
    progress: gr.Progress | None = None,
) -> tuple[Material, str, torch.Tensor]:
    prompt = check_prompt(prompt)
    seed_value = check_seed(seed)
    size = context.models.generation_size
    if backend not in BACKENDS:
        raise InputError(f"Backend must be one of {BACKENDS}, got {backend!r}.")
    if backend == BACKENDS[1]:
        progress_step(progress, 0.1, "Building the procedural material")
        material, texture, matched = procedural_texture(prompt, min(size, 1024), seed_value)
        material.metadata.update({"prompt": prompt, "name": material.metadata.get("family", "procedural")})
        note = result_note(
            "Offline fallback: procedural material",
            f"{matched}. Exact procedural maps (the texture shows them under Chord's light); this is not SDXL, "
            "see above for what real text-to-material needs.",
        )
        return material, note, texture
    progress_step(progress, 0.02, "Loading SDXL")
    generator = context.models.generator()
    token.check()
    result = generator(
        prompt,
        negative_prompt=negative_prompt if negative_prompt is not None else DEFAULT_NEGATIVE_PROMPT,
        seed=seed_value,
        num_inference_steps=int(steps),
        guidance_scale=float(guidance),
        height=size,
        width=size,
        callback_on_step_end=token.diffusers_callback(),
        estimator_kwargs={"processing_resolution": context.settings.processing_resolution},
    )
    token.check()
    material = result.material
    material.metadata["name"] = "generated"
    preset = preset_for_prompt(prompt)
    if preset is not None:  # the estimate's roughness and metalness, steered by what the prompt says it is
        material = adjust_material(material, preset=preset)
    note = result_note(
        "Generated material",
        f"SDXL `{generator.model_id}` + {describe_estimator(context.models.estimator())}",
        {
            "seed": result.seed,
            "steps": int(steps),
            "guidance": float(guidance),
            "size": context.models.size_note(),
            "surface preset": preset or "none (no finish word in the prompt)",
        },
    )
    return material, note, load_image(result.texture)[0]


def build(context: AppContext) -> None:
    sdxl = context.models.generation_ready()
    gr.Markdown(
        "Describe a material; SDXL (circular padding, so it tiles) paints a top-down texture lit from the top-left "
        "and Chord estimates its maps."
    )
    gr.Markdown(f"Generation: {context.models.generation_label()}", elem_id="text-backend")
    with gr.Row():
        with gr.Column(scale=1):
            prompt = gr.Textbox(
                label="Prompt", placeholder="e.g. mossy cobblestones", lines=2, elem_id=f"{NAME}-prompt"
            )
            backend = gr.Radio(
                list(BACKENDS),
                value=BACKENDS[0] if sdxl else BACKENDS[1],
                label="Backend",
                info="Procedural: offline stand-in from the prompt's keywords (bricks, tiles, wood, metal, ...).",
                visible=sdxl,  # offline there is one backend: nothing to choose
            )
            with gr.Accordion("Settings", open=False):
                negative = gr.Textbox(label="Negative prompt", value=DEFAULT_NEGATIVE_PROMPT, lines=2, visible=sdxl)
                seed = gr.Number(label="Seed (-1 = random)", value=-1, precision=0)
                steps = gr.Slider(1, 100, value=context.settings.generation_steps, step=1, label="Steps", visible=sdxl)
                guidance = gr.Slider(0.0, 15.0, value=5.0, step=0.5, label="Guidance scale", visible=sdxl)
            with gr.Row():
                run = gr.Button("Generate material", variant="primary", elem_id=f"{NAME}-run")
                cancel = gr.Button("Cancel", variant="stop", elem_id=f"{NAME}-cancel")
            gr.Examples([[text] for text in EXAMPLE_PROMPTS], inputs=[prompt], label="Example prompts")
        with gr.Column(scale=3):
            view = create_material_view(context.workspace, NAME)

    connect_job(
        context,
        NAME,
        text_to_material,
        {
            "prompt": prompt,
            "backend": backend,
            "negative": negative,
            "seed": seed,
            "steps": steps,
            "guidance": guidance,
        },
        view,
        run,
        cancel,
        "text_to_material",
    )


def create_demo(context: AppContext | None = None) -> gr.Blocks:
    """The tab as an app of its own (`python -m demo.text_to_material`)."""
    from .app_shell import standalone

    return standalone(TITLE, build, context)


if __name__ == "__main__":
    from .app_shell import launch

    launch(create_demo())
