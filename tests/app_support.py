"""Builders for the app tests: settings in a temporary folder, the classic estimator, tiny SDXL components.

Import from a test module after `pytest.importorskip("gradio")` (the compat environment has no gradio).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
from concurrency import closed_port_url, free_port

from chord_pipeline.io.images import save_image
from chord_pipeline.models.tiny_models import (
    SIZE,
    attach_tiny_ip_adapter,
    tiny_controlnet,
    tiny_sdxl,
    write_tiny_tokenizer,
)
from chord_pipeline.pipelines.generation import ChordMaterialGenerator
from demo import estimate
from demo.context import AppContext
from demo.material_view import result_values
from demo.models import ModelManager
from demo.settings import Settings


def app_settings(root: Path, **overrides) -> Settings:
    """Offline settings for tests: classic estimator, tiny sizes, everything under `root`."""
    values = dict(
        workdir=root / "app",
        estimator="classic",
        allow_downloads=False,
        processing_resolution=0,
        generation_size=SIZE,
        generation_steps=2,
        max_resolution=256,
    )
    values.update(overrides)
    return Settings.from_env({}, **values)


def classic_context(root: Path, **overrides) -> AppContext:
    """An app context with no generator (the generation tabs must explain what they need)."""
    return AppContext.create(app_settings(root, **overrides), extra_roots=(root / "uploads",))


def tiny_context(root: Path, ip_adapter: bool = False, **overrides) -> AppContext:
    """An app context whose generator is tiny random SDXL components (plus a tiny ControlNet per kind, and with
    `ip_adapter` a tiny random IP-Adapter already loaded, as the Style mode would load the real one)."""
    settings = app_settings(root, **overrides)
    base = tiny_sdxl(write_tiny_tokenizer(root / "tokenizer"))
    controlnet = tiny_controlnet(base.unet)
    if ip_adapter:  # after the ControlNet, which is made from the UNet's config
        attach_tiny_ip_adapter(base)
    manager = ModelManager(
        settings,
        generator=ChordMaterialGenerator(base),
        controlnets={kind: controlnet for kind in settings.controlnets},
    )
    return AppContext.create(settings, manager, extra_roots=(root / "uploads",))


# The view's controls as a job passes them: light azimuth, elevation and kind, preview shape, export profile, bits.
CONTROLS = (135.0, 45.0, "directional", "sphere", "gltf", "8-bit")


class StandInView:
    """Stands in for a tab's material view in `JobRunner.run`: its nine outputs, and `show`, the real one (it only
    reads the result folder)."""

    outputs = list(range(9))
    show = staticmethod(result_values)


def estimated_result(context: AppContext, image: torch.Tensor, name: str = "t.png") -> str:
    """The result folder of one Estimate job on `image` (`[3, H, W]`) through the context's job runner."""
    path = upload(context.settings.workdir.parent, name, image)
    values = context.jobs.run(
        "estimate",
        lambda token, progress: estimate.estimate_material(context, path, 0, token),
        StandInView(),
        CONTROLS,
        None,
    )
    return values[0]


def upload(root: Path, name: str, image: torch.Tensor) -> str:
    """Writes `[3, H, W]` into the uploads folder the test contexts may read, and returns its path."""
    return str(save_image(root / "uploads" / name, image))


def texture(size: int = SIZE, seed: int = 0) -> torch.Tensor:
    """A smooth random `[3, size, size]` texture in [0, 1]."""
    noise = torch.rand(1, 3, size // 4, size // 4, generator=torch.Generator().manual_seed(seed))
    return torch.nn.functional.interpolate(noise, size=(size, size), mode="bilinear")[0]


def editor_value(image: torch.Tensor, box: tuple[int, int, int, int] | None) -> dict:
    """An `ImageEditor` value (numpy, RGBA) with the texture as background and a painted box (r0, r1, c0, c1)."""
    height, width = image.shape[-2:]
    background = np.concatenate(
        [(image.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8), np.full((height, width, 1), 255, np.uint8)],
        axis=-1,
    )
    layer = np.zeros((height, width, 4), np.uint8)
    if box is not None:
        r0, r1, c0, c1 = box
        layer[r0:r1, c0:c1] = (255, 0, 102, 255)
    return {"background": background, "layers": [layer], "composite": background}


# --- the app as a user starts it -----------------------------------------------------------------------------------

REPO_ROOT = Path(__file__).resolve().parents[1]
# The app's script, which `make run` and a Hugging Face Space run (the Space's `app_file`), under this interpreter.
APP_COMMAND = (sys.executable, str(REPO_ROOT / "app.py"))
URL_LINE = "Chord app running at "


class AppProcess:
    """The app's script (`APP_COMMAND`) in a subprocess on a free port, offline, with its folders under `root`.
    `env` adds environment variables; a value of `None` removes one (e.g. `HF_HUB_OFFLINE=None`)."""

    def __init__(self, root: Path, timeout: float = 240.0, **env: str | None):
        import os
        import subprocess
        import threading
        import time

        self.root = root
        self.workdir = root / "workdir"
        self.gradio_dir = root / "gradio"
        environment = {
            **os.environ,
            "HF_HUB_OFFLINE": "1",
            "GRADIO_ANALYTICS_ENABLED": "False",
            "GRADIO_SERVER_PORT": str(free_port()),
            "GRADIO_TEMP_DIR": str(self.gradio_dir),
            "CHORD_WORKDIR": str(self.workdir),
            "CHORD_ESTIMATOR": "classic",
            **env,
        }
        environment = {name: value for name, value in environment.items() if value is not None}
        self.process = subprocess.Popen(
            list(APP_COMMAND),
            cwd=REPO_ROOT,
            env=environment,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        found = threading.Event()

        def read() -> None:
            for line in self.process.stdout:
                self.lines.append(line)
                if line.startswith(URL_LINE):
                    found.set()

        threading.Thread(target=read, daemon=True).start()
        deadline = time.monotonic() + timeout
        while not found.wait(0.5) and self.process.poll() is None and time.monotonic() < deadline:
            pass  # an app that exits (an import error) fails at once, not after the timeout
        if not found.is_set() or self.process.poll() is not None:
            self.stop()
            raise RuntimeError("the app did not print its URL:\n" + "".join(self.lines[-40:]))
        self.url = next(line for line in self.lines if line.startswith(URL_LINE))[len(URL_LINE) :].strip()

    def stop(self) -> None:
        import subprocess

        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(30)
            except subprocess.TimeoutExpired:
                self.process.kill()


def firewalled_app(root: Path) -> AppProcess:
    """The app on a machine whose firewall blocks the hub: `HF_ENDPOINT` at a closed local port, no `HF_HUB_OFFLINE`,
    every setting at its default."""
    return AppProcess(
        root, HF_ENDPOINT=closed_port_url(), HF_HUB_OFFLINE=None, CHORD_ESTIMATOR=None, CHORD_ALLOW_DOWNLOADS=None
    )


def rendered_texture(path: Path, family: str, size: int, seed: int = 3) -> Path:
    """A procedural `family` material rendered by the reference renderer under the directional light, saved at
    `path` (an input that looks like a photographed texture)."""
    from chord_pipeline.data.rendering import render_training_image
    from chord_pipeline.physics.render import Lights
    from chord_pipeline.procedural import generate_material

    material = generate_material(family, size, seed=seed)
    return save_image(path, render_training_image(material, Lights.directional())[0][0])


def estimate_call(client, image: Path, size: int):
    """One Estimate request through `gradio_client` at processing size `size`, every other input (the view's
    controls, making it tileable) at its default; returns the endpoint's outputs."""
    from gradio_client import handle_file

    return client.predict(image=handle_file(str(image)), resolution=size, api_name="/estimate")


def at_once(call, count: int) -> tuple[list, float]:
    """`call(index)` for every index below `count`, all on threads at the same time; the results in index order and
    the wall time in seconds."""
    import concurrent.futures
    import time

    started = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(count) as pool:
        results = list(pool.map(call, range(count)))
    return results, time.perf_counter() - started
