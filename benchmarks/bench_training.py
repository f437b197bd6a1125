"""The estimator's CPU smoke run, timed: what `--steps` steps of the tiny model (`--model_config tiny`, 32 px, batch
2) on procedural materials reach, and how long a step takes, on one intra-op thread.

The run is the one `tests/test_training.py` checks (`tests/training_support.py`'s `smoke_args`: validated on held-out
procedural materials before and after). Reports the mean training loss of the first 20 and of the last 50 steps,
the held-out mean map PSNR and normal angular error before and after, and the training loop's seconds per step
(the loop alone: not the set-up, the validations or the saving of the final pipeline).

    python benchmarks/bench_training.py                    # 100 steps, as the test
    python benchmarks/bench_training.py --steps 50 --threads 2
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT / "tests"))  # the tests' training run: the same options
from training_support import SMOKE_STEPS, smoke_args  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=SMOKE_STEPS, help=f"training steps (default: {SMOKE_STEPS})")
    parser.add_argument("--threads", type=int, default=1, help="intra-op threads (default: 1, as the test)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    from chord_pipeline.training import train_chord

    loop_seconds = []
    loop = train_chord.run_training_loop

    def timed_loop(*loop_args, **kwargs):
        started = time.perf_counter()
        try:
            return loop(*loop_args, **kwargs)
        finally:
            loop_seconds.append(time.perf_counter() - started)

    train_chord.run_training_loop = timed_loop  # what `main` calls, by its name in train_chord
    output_dir = Path(tempfile.mkdtemp(prefix="chord-bench-training-")) / "run"
    started = time.perf_counter()
    result = train_chord.main(train_chord.parse_args(smoke_args(output_dir, args.steps)))
    total = time.perf_counter() - started

    losses = [loss for _, loss in result.losses]
    (_, start), (_, end) = result.validation[0], result.validation[-1]
    first, last = losses[: min(20, len(losses))], losses[-min(50, len(losses)) :]
    print(f"CPU smoke run, tiny model, 32 px, batch 2, {args.steps} steps, {torch.get_num_threads()} thread(s)")
    print(
        f"  training loss: {sum(first) / len(first):.3f} (first {len(first)}) -> {sum(last) / len(last):.3f} "
        f"(last {len(last)})"
    )
    print(
        f"  held-out mean map PSNR: {start['val/mean_psnr']:.2f} -> {end['val/mean_psnr']:.2f} dB; normal angular "
        f"error {start['val/normal/angular_error']:.2f} -> {end['val/normal/angular_error']:.2f}"
    )
    print(f"  {sum(loop_seconds) / len(losses):.3f} s per step (the loop); {total:.1f} s in all")


if __name__ == "__main__":
    main()
