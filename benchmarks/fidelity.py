"""How close `ChordPipeline` comes to the official implementation, and how exactly its seamless chain follows a
circular shift of the input: the figures the tests bound, measured and printed.

- Fidelity, with the reference vectors of the official implementation (tiny random weights in the official key
  layout, float32, in the project's shared folder: `--golden`, by default `$CHORD_GOLDEN_DIR` or
  `<repo>/../shared/golden`): the renderer under its distant and point light, then per case each stage fed the
  reference's stored upstream tensors, and the whole call, each case with the padding it was made with.
- Seamlessness, on the tiny pipeline built in code (`tests/chord_support.py`) and a 64x64 texture that tiles: the
  maps of the input shifted by (12, 20) pixels against the shifted maps, under a fixed light, with
  `padding="seamless"` (perspective and orthographic grid-search views) and with the reference paddings. With
  float64 weights two such runs differ only where the chain itself does; float32 adds the rounding of a shifted
  input (`tests/test_pipeline_chord.py`'s docstring).

`tests/test_pipeline_chord.py` checks the same figures against their tolerances (`tests/chord_support.py` measures
them for both).

    python benchmarks/fidelity.py                          # both parts, seamlessness in float32 and float64
    python benchmarks/fidelity.py --dtypes float32 --golden /path/to/golden
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

import torch

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT / "tests"))  # the tests' builders and measurements: the same figures
import chord_support as support  # noqa: E402

CASE_PADDING = {0: "zeros", 1: "zeros", 2: "circular"}  # how the reference made each case
SHIFT = (12, 20)
FIXED_LIGHT = torch.tensor([0.6, -0.5, math.sqrt(0.5)])
RM = ("roughness", "metalness")


def fidelity(golden: Path) -> None:
    from safetensors.torch import load_file

    from chord_pipeline.physics.render import Lights, render

    cases = {key: value.float() for key, value in load_file(str(golden / "official_tiny_cases.safetensors")).items()}
    maps = [cases[f"render.{name}"] for name in ("basecolor", "normal", "roughness", "metallic")]
    distant = render(*maps, Lights.directional((-1.0, -1.0, 1.0)), mode="reference")[:, 0]
    point = render(*maps, Lights.point(), mode="reference")[:, 0]
    print("Fidelity to the reference vectors (max abs unless named)")
    print(
        f"  renderer: distant light {support.max_abs(distant, cases['render.out_prior_light']):.3g}, point light "
        f"{support.max_abs(point, cases['render.out_point_light']):.3g}"
    )
    pipe = support.golden_pipeline(golden)
    for case, mode in CASE_PADDING.items():
        with support.padding(pipe, mode):
            stages = support.stage_figures(pipe, support.golden_case(cases, case))
            whole = support.end_to_end_figures(pipe, support.golden_case(cases, case))
        print(f"  case {case} ({mode} padding), stages: " + ", ".join(f"{k} {v:.3g}" for k, v in stages.items()))
        print(f"  case {case} ({mode} padding), end to end: " + ", ".join(f"{k} {v:.3g}" for k, v in whole.items()))


def seamlessness(dtype: torch.dtype) -> None:
    pipe = support.tiny_chord("seamless", dtype)
    texture = support.periodic_noise(64, seed=2, cutoff=12.0)
    print(f"Shift equivariance, tiny pipeline, {str(dtype).removeprefix('torch.')} weights, shift {SHIFT} (max abs)")
    for view in ("perspective", "orthographic"):
        out, shifted, errors = support.shift_errors(pipe, texture, SHIFT, FIXED_LIGHT, view)
        changed = support.changed_picks(texture, out, shifted, SHIFT, FIXED_LIGHT, view)
        moved = {name: support.roll(getattr(out, name), SHIFT) for name in RM}
        means = {name: support.mean_abs(moved[name], getattr(shifted, name)) for name in RM}
        print(f"  seamless, {view} grid search: " + ", ".join(f"{k} {v:.3g}" for k, v in errors.items()))
        print(
            f"    grid-search picks changed {changed:.2%}; mean abs: "
            + ", ".join(f"{k} {v:.3g}" for k, v in means.items())
        )
    for mode in ("zeros", "circular"):
        with support.padding(pipe, mode):
            _, _, errors = support.shift_errors(pipe, texture, SHIFT, FIXED_LIGHT)
        print(f"  {mode}: basecolor {errors['basecolor']:.3g}, normal {errors['normal']:.3g}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    override = os.environ.get("CHORD_GOLDEN_DIR")
    parser.add_argument(
        "--golden",
        type=Path,
        default=Path(override).expanduser() if override else REPO_ROOT.parent / "shared" / "golden",
        help="the reference vectors' folder (default: $CHORD_GOLDEN_DIR, else <repo>/../shared/golden)",
    )
    parser.add_argument(
        "--dtypes", nargs="+", default=["float32", "float64"], choices=["float32", "float64"], help="weights"
    )
    parser.add_argument("--threads", type=int, default=1, help="intra-op threads (default: 1, as the tests)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.golden.is_dir():
        fidelity(args.golden)
    else:
        print(f"Fidelity skipped: no reference vectors at {args.golden} (they ship with the project's shared folder)")
    for dtype in args.dtypes:
        seamlessness(getattr(torch, dtype))


if __name__ == "__main__":
    main()
