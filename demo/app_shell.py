"""Building and launching a Blocks app: the queue, its limits, the files it may serve, and the printed URL."""

from __future__ import annotations

import os
from collections.abc import Callable

import gradio as gr

from .context import AppContext
from .files import upload_limit_script
from .zerogpu import on_zerogpu

HEADER = """# Chord: PBR materials from texture images
Generate a tileable texture (SDXL, circular padding), then estimate its basecolor, normal, height, roughness and
metalness with Chord's chain of single-step diffusion predictions. Without weights the app runs offline on its
embedded defaults: the classic estimator and procedural materials, labelled as such.
"""


def models_panel(context: AppContext) -> None:
    """A closed panel listing the app's models and where each stands (decided once, quickly), with a button that
    checks again (after a download, or once the network is back)."""
    with gr.Accordion("Models on this server", open=False):
        status = gr.Markdown(context.models.status_markdown(), elem_id="models-status")
        again = gr.Button("Check again", size="sm", elem_id="models-recheck")
    again.click(context.models.recheck, None, status, api_visibility="private")


def prepare(demo: gr.Blocks, context: AppContext) -> gr.Blocks:
    """Sets the queue: a size limit; jobs that run a model share one concurrency group (see `ACCELERATOR`). On
    ZeroGPU the available models are loaded now, at start-up, as ZeroGPU expects."""
    if on_zerogpu():
        context.models.preload()
    demo.queue(max_size=context.settings.queue_size, default_concurrency_limit=context.settings.concurrency)
    demo.chord_context = context  # for launch() and for tests
    return demo


def standalone(title: str, build: Callable[[AppContext], None], context: AppContext | None = None) -> gr.Blocks:
    """One tab as an app of its own."""
    context = context or AppContext.create()
    ttl = context.settings.result_ttl
    with gr.Blocks(title=f"Chord - {title}", delete_cache=(ttl, ttl)) as demo:
        gr.Markdown(f"# Chord - {title}")
        models_panel(context)
        build(context)
    return prepare(demo, context)


def launch_kwargs(context: AppContext) -> dict:
    """Launch options that keep the app's file access to its own folders, with the upload limit."""
    return {
        "allowed_paths": [str(context.settings.workdir)],
        "max_file_size": context.settings.max_file_size,
        "head": upload_limit_script(context.settings),  # a file over the limit is refused with a message
        "server_name": os.environ.get("GRADIO_SERVER_NAME") or "127.0.0.1",
        "show_error": True,
    }


def launch(demo: gr.Blocks, **kwargs) -> None:
    """Launches `demo` and prints its local URL (Gradio prints it too, but this line is stable for scripts)."""
    context: AppContext = demo.chord_context
    options = {**launch_kwargs(context), **kwargs}
    demo.launch(prevent_thread_lock=True, **options)
    print(f"Chord app running at {demo.local_url}", flush=True)
    demo.block_thread()
