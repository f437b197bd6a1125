"""Time of requests to the app as a user starts it (`python app.py`, what `make run` and a Space run), through
`gradio_client` as a user's script calls it: Gradio's queue, the uploads and the client's downloads included.

- `firewalled`: the hub blocked by a firewall (`HF_ENDPOINT` at a closed local port, no `HF_HUB_OFFLINE`, every
  setting at its default): the first Estimate call on a `--size` texture with only the image given (the app's one
  bounded hub probe and the estimator's loading included), then the first call of each generating endpoint on its
  offline path.
- `burst`: offline on the classic estimator at `--size`: one request after another (`--repeats`, after three
  warm-up requests), then `--rounds` bursts of `--burst` concurrent requests, and the server's resident memory
  before them and after each (`tests/test_app_load.py` checks, in the server's heap, that no request keeps a tensor;
  the resident size also moves with the allocator's arenas and fragmentation, which this shows across rounds).

The app is started by the tests' own builder (`tests/app_support.py`); `tests/test_app_browser.py` and
`tests/test_app_load.py` check what the same requests return. `benchmarks/bench_app_request.py` splits one request's
work in process, without Gradio.

    python benchmarks/bench_app_server.py                          # both, 20 concurrent 512x512 requests
    python benchmarks/bench_app_server.py --only burst --burst 8 --size 256 --rounds 1
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))
sys.path.insert(0, str(REPO_ROOT / "tests"))  # the tests' app builders: the same app, the same requests


def firewalled(root: Path, size: int) -> dict[str, float]:
    """Seconds of the first call of each endpoint, the hub unreachable."""
    import gradio_client
    from app_support import firewalled_app, rendered_texture

    image = gradio_client.handle_file(str(rendered_texture(root / "cobblestones.png", "cobblestones", size)))
    calls = {
        "estimate": {"image": image},
        "text_to_material": {"prompt": "mossy cobblestones"},
        "image_to_material": {"reference": image},
        "structure_to_material": {"source": image, "prompt": "carved stone"},
    }
    app = firewalled_app(root / "firewalled")
    try:
        client = gradio_client.Client(app.url, verbose=False)
        seconds = {}
        for name, inputs in calls.items():
            started = time.perf_counter()
            client.predict(**inputs, api_name=f"/{name}")
            seconds[name] = time.perf_counter() - started
    finally:
        app.stop()
    return seconds


def burst(root: Path, size: int, count: int, repeats: int, rounds: int) -> dict[str, Any]:
    """Seconds of single requests and of each of `rounds` bursts of `count` at once, and the server's resident memory
    (MiB) before the first burst and after each."""
    import gradio_client
    import psutil
    from app_support import AppProcess, at_once, estimate_call, rendered_texture

    from demo.examples import EXAMPLE_MATERIALS

    inputs = [
        rendered_texture(root / f"{family}.png", family, size, seed=seed + 10) for family, seed in EXAMPLE_MATERIALS
    ]
    app = AppProcess(
        root / "burst",
        CHORD_PROCESSING_RESOLUTION=str(size),
        CHORD_MAX_RESULTS="8",
        CHORD_RESULT_TTL="900",  # nothing expires while requests wait in the queue
        CHORD_QUEUE_SIZE=str(max(32, count)),
    )
    try:
        client = gradio_client.Client(app.url, verbose=False)
        server = psutil.Process(app.process.pid)

        def estimate(index: int) -> float:
            started = time.perf_counter()
            estimate_call(client, inputs[index % len(inputs)], size)
            return time.perf_counter() - started

        for index in range(3):  # warm-up: first use loads the estimator and fills the allocator's pools
            estimate(index)
        single = [estimate(index) for index in range(repeats)]
        time.sleep(1)
        before = server.memory_info().rss / 2**20
        seconds, after = [], []
        for _ in range(rounds):
            seconds.append(at_once(estimate, count)[1])
            time.sleep(1)
            after.append(server.memory_info().rss / 2**20)
    finally:
        app.stop()
    return {
        "single_median_s": statistics.median(single),
        "single_min_s": min(single),
        "single_max_s": max(single),
        "burst_s": seconds,
        "rss_before_mib": before,
        "rss_after_mib": after,  # after each round
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", choices=["firewalled", "burst"], help="one of the two measurements")
    parser.add_argument("--size", type=int, default=512, help="texture (and, in the burst, processing) size")
    parser.add_argument("--burst", type=int, default=20, help="concurrent requests")
    parser.add_argument("--repeats", type=int, default=3, help="single requests timed before the burst")
    parser.add_argument("--rounds", type=int, default=3, help="bursts, one after another")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)

    root = Path(tempfile.mkdtemp(prefix="chord-bench-app-server-"))
    figures: dict[str, dict[str, float]] = {}
    if args.only in (None, "firewalled"):
        figures["firewalled"] = firewalled(root, args.size)
        print(f"Hub unreachable, every setting at its default, {args.size}x{args.size} input: first call of each tab")
        for name, seconds in figures["firewalled"].items():
            print(f"  {name}: {seconds:.1f} s")
    if args.only in (None, "burst"):
        row = figures["burst"] = burst(root, args.size, args.burst, args.repeats, args.rounds)
        print(f"Estimate, classic estimator, {args.size}x{args.size}, offline")
        print(
            f"  one after another: median {row['single_median_s']:.1f} s "
            f"({row['single_min_s']:.1f}-{row['single_max_s']:.1f} s, {args.repeats} requests)"
        )
        rounds = ", ".join(f"{seconds:.1f} s" for seconds in row["burst_s"])
        resident = " -> ".join(f"{mib:.0f}" for mib in [row["rss_before_mib"], *row["rss_after_mib"]])
        print(f"  {args.burst} at once, {args.rounds} rounds: {rounds}; server RSS {resident} MiB")
    if args.json:
        args.json.write_text(json.dumps({"size": args.size, "burst": args.burst, **figures}, indent=2))


if __name__ == "__main__":
    main()
