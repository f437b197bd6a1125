"""Time of one offline Estimate request in the app, in process, and where it goes.

Runs the Estimate tab's job (`demo.context.JobRunner.run` on `demo.estimate.estimate_material`, the classic
estimator, no weights) on a procedural 512x512 texture, as a request of the app does, and reports per request:

- `estimate`: the classic estimator (`LoadedEstimator.estimate`, the tiling judgement included);
- `png`: every image encoded (the result folder's maps, the texture, the tiled and relit previews, the previewed
  `.glb`'s and the zip's textures), at the zlib level `--png-levels` sets
  (`chord_pipeline.io.images.PNG_COMPRESSION_LEVEL`, 1 by default; Pillow's own default is 6);
- `job`: the whole request's work, from the upload's path to the view's values.

What Gradio adds (queue, the copies of the outputs into its cache, the client's downloads) is not in it:
`tests/test_app_load.py` measures a burst of requests against `make run`'s server.

    python benchmarks/bench_app_request.py                     # level 1, then Pillow's default 6
    python benchmarks/bench_app_request.py --repeats 5 --png-levels 1 3 6 --size 1024
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
CONTROLS = (135.0, 45.0, "directional", "sphere", "gltf", "8-bit")  # the view's defaults


class _View:
    """The material view without its components: `show` is the real one (it only reads the result folder)."""

    outputs = list(range(9))

    @staticmethod
    def show(*args, **kwargs):
        from demo.material_view import result_values

        return result_values(*args, **kwargs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=512, help="texture and processing size in pixels")
    parser.add_argument("--repeats", type=int, default=3, help="timed requests per level (after one warm-up)")
    parser.add_argument(
        "--png-levels", type=int, nargs="+", default=[1, 6], choices=range(10), help="zlib levels (0-9) to compare"
    )
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()
    sys.path.insert(0, str(REPO_ROOT))

    import torch
    from bench_pipeline import timed

    import chord_pipeline.io.images as images
    import chord_pipeline.loading as loading
    import chord_pipeline.materials.gltf as gltf
    from chord_pipeline.data.rendering import render_training_image
    from chord_pipeline.physics.render import Lights
    from chord_pipeline.procedural import generate_material
    from demo import estimate
    from demo.context import AppContext
    from demo.settings import Settings

    root = Path(tempfile.mkdtemp(prefix="chord-bench-app-"))
    settings = Settings.from_env(
        {},
        workdir=root / "app",
        estimator="classic",
        allow_downloads=False,
        processing_resolution=args.size,
        max_resolution=max(2048, args.size),
    )
    context = AppContext.create(settings, extra_roots=(root / "uploads",))
    material = generate_material("bricks", args.size, seed=3)
    upload = images.save_image(
        root / "uploads" / "bricks.png", render_training_image(material, Lights.directional())[0][0]
    )

    png, estimated = [], []
    images.encode_image = timed(images.encode_image, png)  # what save_image calls
    gltf.encode_image = images.encode_image  # gltf imported it by name
    loading.LoadedEstimator.estimate = timed(loading.LoadedEstimator.estimate, estimated)

    def request() -> float:
        started = time.perf_counter()
        context.jobs.run(
            "estimate",
            lambda token, progress: estimate.estimate_material(context, str(upload), args.size, token),
            _View(),
            CONTROLS,
            None,
        )
        return time.perf_counter() - started

    print(
        f"Estimate request, classic estimator, {args.size}x{args.size}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads"
    )
    figures = []
    for level in args.png_levels:
        images.PNG_COMPRESSION_LEVEL = level
        request()  # warm-up
        png.clear()
        estimated.clear()
        jobs = [request() for _ in range(args.repeats)]
        row = {
            "png_level": level,
            "job_s": statistics.median(jobs),
            "estimate_s": statistics.median(estimated),
            "png_s": sum(png) / args.repeats,
            "png_files": len(png) // args.repeats,
        }
        figures.append(row)
        print(
            f"  png level {level}: job {row['job_s']:.2f} s (runs {', '.join(f'{t:.2f}' for t in jobs)}), "
            f"estimate {row['estimate_s']:.2f} s, png {row['png_s']:.2f} s for {row['png_files']} images"
        )
    if args.json:
        args.json.write_text(json.dumps({"size": args.size, "figures": figures}, indent=2))


if __name__ == "__main__":
    main()
