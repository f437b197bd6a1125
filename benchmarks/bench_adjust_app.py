"""Time of one move of the app's adjust panel on a 1024x1024 result, on the CPU, by step: the preview step
(re-adjusting the source maps in memory, the 3x3 tiled and relit previews, the before/after, the gallery's
thumbnails and the 3D preview's `.glb` at the thumbnails' size: what the page shows first) and the save step that
follows (the adjusted maps saved over the result side by side with the full-size `.glb` and the zip made from them,
then the single files: `demo.material_view.save_adjustment_downloads`, what the panel runs).

A result folder is made as a job makes it (`publish_material` of a procedural material and its rendering); each
repeat then applies a different roughness level, as a slider would. Best and median wall-clock seconds per stage
and for the whole move are printed with the CPU's name.

    python benchmarks/bench_adjust_app.py [--size 1024] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the app's `demo` package, beside the library

from bench_adjust import cpu_name  # noqa: E402

from chord_pipeline.data.rendering import render_training_image  # noqa: E402
from chord_pipeline.physics.render import Lights  # noqa: E402
from chord_pipeline.procedural import generate_material  # noqa: E402
from demo.adjust_panel import (  # noqa: E402
    NEUTRAL,
    NO_PRESET,
    SLIDERS,
    AdjustCache,
    adjust_result,
    adjustment_previews,
)
from demo.context import AppContext  # noqa: E402
from demo.material_view import (  # noqa: E402
    ADJUST_PREVIEW_SIDE,
    MAP_LABELS,
    preview_lights,
    publish_material,
    save_adjustment_downloads,
)
from demo.settings import Settings  # noqa: E402

CONTROLS = (135.0, 45.0, "directional", "sphere", "gltf", "8-bit")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"CPU: {cpu_name()}; torch {torch.__version__} ({torch.get_num_threads()} threads); result {args.size} px")
    with tempfile.TemporaryDirectory() as root:
        settings = Settings.from_env({"CHORD_WORKDIR": str(Path(root) / "app"), "CHORD_ESTIMATOR": "classic"})
        context = AppContext.create(settings)
        material = generate_material("metal_plates", args.size, seed=1)
        folder = context.workspace.new_result("estimate")
        publish_material(material, folder, "benchmark", render_training_image(material, Lights.directional())[0][0])
        cache = AdjustCache()
        lights = preview_lights(*CONTROLS[:3])
        stages: dict[str, list[float]] = {"preview step": [], "save step": [], "move": []}
        for repeat in range(args.repeats + 1):  # the first move warms up (and fills the source cache)
            sliders = [(0.1 * (repeat + 1) if field == "roughness_level" else NEUTRAL[field]) for field, *_ in SLIDERS]
            start = time.perf_counter()
            path, source, adjusted = adjust_result(
                context.workspace, cache, str(folder), NO_PRESET, False, "rust_free", *sliders, None
            )
            adjustment_previews(path, source, adjusted, lights, ADJUST_PREVIEW_SIDE, CONTROLS[3], MAP_LABELS)
            shown_at = time.perf_counter()
            save_adjustment_downloads(context.workspace, cache, str(folder), *CONTROLS[3:])
            end = time.perf_counter()
            if repeat:
                stages["preview step"].append(shown_at - start)
                stages["save step"].append(end - shown_at)
                stages["move"].append(end - start)
        for name, times in stages.items():
            print(f"{name}: best {min(times):.2f} s, median {statistics.median(times):.2f} s ({len(times)} moves)")


if __name__ == "__main__":
    main()
