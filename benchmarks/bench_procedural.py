"""CPU time of one 512x512 procedural material per family (`generate_material(family, 512)`), one thread.

CPU time, not wall time: with one thread it is the work done, which other processes on a shared machine cannot
stretch (they can still slow it through the caches). The target, that every family makes a 512 px material in under
1.5 s of one core, was a timed test; it is a figure here, in the README's Performance section.

    python benchmarks/bench_procedural.py
"""

from __future__ import annotations

import time

import torch

from chord_pipeline.procedural import FAMILIES, generate_material


def main() -> None:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rows = []
        for family in FAMILIES:
            generate_material(family, 64)  # warm-up
            start = time.process_time()
            generate_material(family, 512, seed=1)
            rows.append((family, time.process_time() - start))
    finally:
        torch.set_num_threads(threads)
    print("family: CPU seconds for 512x512 (one thread)")
    for family, seconds in rows:
        print(f"  {family}: {seconds:.3f}")
    print(f"slowest: {max(seconds for _, seconds in rows):.3f} s")


if __name__ == "__main__":
    main()
