"""The Chord app: every tab of `demo/` in one Gradio app (`python app.py`, `make run`, or a Hugging Face Space).

Configured by environment variables (see `demo/settings.py`); with no weights it runs offline on the classic
estimator and procedural materials.
"""

from __future__ import annotations

import gradio as gr

from demo import edit, estimate, image_to_material, structure, text_to_material
from demo.app_shell import HEADER, launch, models_panel, prepare
from demo.context import AppContext

TABS = (text_to_material, image_to_material, structure, edit, estimate)


def create_app(context: AppContext | None = None) -> gr.Blocks:
    """All tabs sharing one settings object, workspace, model manager and queue."""
    context = context or AppContext.create()
    ttl = context.settings.result_ttl  # Gradio's copies of results go when the results do
    with gr.Blocks(title="Chord: PBR materials", delete_cache=(ttl, ttl)) as demo:
        gr.Markdown(HEADER)
        models_panel(context)
        with gr.Tabs():
            for tab in TABS:
                with gr.Tab(tab.TITLE, id=tab.__name__.split(".")[-1]):
                    tab.build(context)
    return prepare(demo, context)


if __name__ == "__main__":
    launch(create_app())
