"""The Gradio app's tabs, one module each (`demo.<tab>.create_demo()` runs a tab on its own), and what they share.

- `settings`: environment-driven limits and model ids; `models`: the lazy, shared model manager;
- `files`: result folders and upload checks; `context`: the job runner every tab goes through;
- `material_view`: the view every tab ends in; `app_shell`: queue, launch and the printed URL.
"""
