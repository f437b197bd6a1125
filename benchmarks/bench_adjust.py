"""Time of the adjustment round trip on a 1024x1024 material: `adjust_material` with a typical set of corrections,
and the same plus `save` to PNGs (the adjusted maps and the unadjusted source), on the CPU; the `save` of the
unadjusted material alone is timed for reference (one set of PNGs instead of two).

Each is repeated a few times; the best and the median wall-clock seconds and the best CPU seconds are printed, with
torch's default number of threads and with one thread, and the CPU's name. On a shared machine the default threads
can wait on each other (busy cores stretch them more than they stretch one thread), so both are shown.

    python benchmarks/bench_adjust.py [--size 1024] [--repeats 5]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import torch

from chord_pipeline.materials.adjust import MaterialAdjustments, adjust_material
from chord_pipeline.procedural import generate_material

# What an artist typically changes after an estimate: the shading in the base colour, the normal's strength, the
# height's contrast, a surface preset (roughness range and rust-free metal) and the ambient occlusion.
TYPICAL = MaterialAdjustments(
    delighting=0.6,
    saturation=1.1,
    normal_strength=1.5,
    height_contrast=1.5,
    roughness_level=0.05,
    roughness_contrast=1.3,
    preset="rusty_metal",
    ambient_occlusion_strength=1.5,
)


def cpu_name() -> str:
    """The CPU's model name, from lscpu where there is one."""
    try:
        listing = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        listing = ""
    for line in listing.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def timed(function, repeats: int) -> tuple[list[float], list[float]]:
    """Wall-clock and CPU seconds (this process, all its threads) of `repeats` calls of `function`, after one
    warm-up call."""
    function()
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        function()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    material = generate_material("metal_plates", args.size, seed=1)
    print(f"CPU: {cpu_name()}; torch {torch.__version__}; material {args.size}x{args.size}")
    print(f"settings: {TYPICAL.to_dict()}")
    default_threads = torch.get_num_threads()
    with tempfile.TemporaryDirectory() as folder:
        counter = iter(range(10**6))

        def adjust_and_save() -> None:
            adjust_material(material, TYPICAL).save(Path(folder) / f"m{next(counter)}")

        def save_plain() -> None:
            material.save(Path(folder) / f"m{next(counter)}")

        for threads in dict.fromkeys((default_threads, 1)):
            torch.set_num_threads(threads)
            try:
                rows = {
                    "adjust": timed(lambda: adjust_material(material, TYPICAL), args.repeats),
                    "adjust + save PNGs": timed(adjust_and_save, max(1, args.repeats // 2)),
                    "save PNGs, unadjusted (reference)": timed(save_plain, max(1, args.repeats // 2)),
                }
            finally:
                torch.set_num_threads(default_threads)
            for name, (wall, cpu) in rows.items():
                median = statistics.median(wall)
                print(
                    f"{threads} thread(s), {name}: wall best {min(wall):.3f} s, median {median:.3f} s; "
                    f"CPU best {min(cpu):.3f} s ({len(wall)} runs)"
                )


if __name__ == "__main__":
    main()
