"""Time and peak memory of the roughness/metalness grid search per resolution.

Each measurement runs in a fresh subprocess so that its peak resident memory is its own. Peak memory is reported
as the increase over the process's resident size right before the call (inputs already allocated), which is what
the search itself costs.

    python benchmarks/bench_grid_search.py                    # CPU, 256..2048
    python benchmarks/bench_grid_search.py --device cuda --dtype bfloat16
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

WORKER = r"""
import json, resource, sys, time
import torch
from chord_pipeline.physics.grid_search import search_roughness_metalness
size, device, dtype, repeats = int(sys.argv[1]), sys.argv[2], getattr(torch, sys.argv[3]), int(sys.argv[4])
g = torch.Generator().manual_seed(0)
image, basecolor, normal = (torch.rand(1, 3, size, size, generator=g).to(device, dtype) for _ in range(3))
light = torch.tensor([[-0.7, -0.7, 0.7071]], device=device, dtype=dtype)
search_roughness_metalness(image[..., :64, :64], basecolor[..., :64, :64], normal[..., :64, :64], light)  # warm-up
def rss_kib():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() // 1024
if device == "cuda":
    torch.cuda.synchronize(); torch.cuda.reset_peak_memory_stats(); base = torch.cuda.memory_allocated()
else:
    base = rss_kib()
times = []
for _ in range(repeats):
    start = time.perf_counter()
    search_roughness_metalness(image, basecolor, normal, light)
    if device == "cuda":
        torch.cuda.synchronize()
    times.append(time.perf_counter() - start)
if device == "cuda":
    peak_mib = (torch.cuda.max_memory_allocated() - base) / 2**20
else:
    peak_mib = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) / 1024
median = sorted(times)[len(times) // 2]
print(json.dumps({"size": size, "best_s": min(times), "median_s": median, "peak_mib": peak_mib}))
"""


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 512, 1024, 2048])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dtype", default="float32", choices=["float32", "bfloat16", "float16"])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    print(f"grid search (82 candidates), device={args.device}, dtype={args.dtype}, torch threads per process: default")
    print(f"{'size':>6} {'best s':>8} {'median s':>9} {'peak MiB':>9}")
    for size in args.sizes:
        out = subprocess.run(
            [sys.executable, "-c", WORKER, str(size), args.device, args.dtype, str(args.repeats)],
            check=True,
            capture_output=True,
            text=True,
        )
        row = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{row['size']:>6} {row['best_s']:>8.3f} {row['median_s']:>9.3f} {row['peak_mib']:>9.1f}")


if __name__ == "__main__":
    main()
