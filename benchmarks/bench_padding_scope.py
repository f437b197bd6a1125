"""What a call's own padding costs: the real-size UNet and VAE run with their convolutions switched to circular in
place (`set_conv_padding`, what `ChordPipeline` did before padding became a per-call argument) and the same modules
run unswitched inside `padding_scope` (each convolution reads its thread's scope), alternated in one process.

Random weights (timing does not depend on their values), the pipeline's default layout (channels-last, sub-pixel
upsamplers). Each variant runs the VAE encoder, one UNet prediction and the VAE decoder at `--size`; the figures are
the best of `--repeats` alternated runs, and the outputs of the two variants are compared (they must be equal).
The scope's own costs are timed apart, since they are far below the noise of a shared CPU: entering and leaving a
call's scope (it lists the networks' convolutions), and one look-up of the scope per convolution.

    python benchmarks/bench_padding_scope.py --size 256 --repeats 5
"""

from __future__ import annotations

import argparse
import time

import torch
from bench_pipeline import build_pipeline


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = parser.parse_args(argv)

    from chord_pipeline.models.seamless import effective_padding_mode, set_conv_padding
    from chord_pipeline.pipelines.chord.estimation import PADDING_PLAN

    pipe, _ = build_pipeline(args.device, torch.float32)
    image = torch.rand(1, 3, args.size, args.size, generator=torch.Generator().manual_seed(0)).to(args.device)
    vae_mode, hand_pad, unet_mode = PADDING_PLAN["seamless"]

    @torch.no_grad()
    def chain_pass() -> torch.Tensor:
        return pipe.predict("basecolor", {"render": pipe.encode(image)})  # decoded

    def in_place() -> torch.Tensor:
        set_conv_padding(pipe.vae, vae_mode, hand_pad=hand_pad)
        set_conv_padding(pipe.unet, unet_mode, hand_pad=False)
        try:
            return chain_pass()
        finally:
            set_conv_padding(pipe.vae, "zeros")
            set_conv_padding(pipe.unet, "zeros")

    def scoped() -> torch.Tensor:
        with pipe.padding_scope("seamless"):
            return chain_pass()

    pipe.set_padding("zeros")  # the modules' own state is zero padding; both variants run circular
    variants = {"in place (set_conv_padding)": in_place, "per call (padding_scope)": scoped}
    outputs = {name: fn() for name, fn in variants.items()}  # warm-up
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.repeats):
        for name, fn in variants.items():
            if args.device == "cuda":
                torch.cuda.synchronize()
            start = time.perf_counter()
            fn()
            if args.device == "cuda":
                torch.cuda.synchronize()
            times[name].append(time.perf_counter() - start)
    first, second = outputs.values()
    device = torch.cuda.get_device_name() if args.device == "cuda" else f"CPU ({torch.get_num_threads()} threads)"
    print(f"encode + one UNet prediction + decode at {args.size}x{args.size}, float32, {device}")
    for name, values in times.items():
        print(f"  {name}: best {min(values):.3f} s, median {sorted(values)[len(values) // 2]:.3f} s")
    print(f"  outputs equal: {torch.equal(first, second)} (max abs difference {(first - second).abs().max():.3g})")

    entries = 200
    start = time.perf_counter()
    for _ in range(entries):
        with pipe.padding_scope("seamless"):
            pass
    entry_ms = (time.perf_counter() - start) / entries * 1e3
    convs = [m for m in (*pipe.unet.modules(), *pipe.vae.modules()) if isinstance(m, torch.nn.Conv2d)]
    with pipe.padding_scope("seamless"):
        start = time.perf_counter()
        for _ in range(100):
            for conv in convs:
                effective_padding_mode(conv)
        lookup_ms = (time.perf_counter() - start) / 100 * 1e3
    print(f"  a call's scope: enter + exit {entry_ms:.2f} ms; one look-up for each of the {len(convs)} convolutions")
    print(f"  of the UNet and the VAE {lookup_ms:.3f} ms (a chain call runs each network a few times)")


if __name__ == "__main__":
    main()
