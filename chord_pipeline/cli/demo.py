"""`chord demo`: the built-in example material, saved, exported and previewed, with no download."""

from __future__ import annotations

import argparse
from pathlib import Path

import torch


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="write the built-in example material, a .glb preview, a tiled preview and relit images (offline)",
        description=__doc__,
    )
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder (default: %(default)s)")
    parser.add_argument("--size", type=int, default=512, help="map size in pixels (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="example variation seed (default: %(default)s)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..examples import example_maps
    from ..io.images import save_image
    from ..materials import Material
    from ..materials.gltf import export_glb
    from ..physics.lighting import corner_lights
    from ..physics.render import relight

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    material = Material(
        **example_maps(args.size, seed=args.seed), tileable=True, metadata={"source": "built-in example"}
    )
    material_dir = out / "material"
    material.save(material_dir, formats=("png", "exr"), overwrite=True)
    export_glb(material, out / "material.glb")
    save_image(out / "basecolor_tiled_3x3.png", material.tiled_preview("basecolor"))
    # The paper's evaluation lights: four directional lights from the image corners, at Chord's elevation.
    relit = relight(material, corner_lights())  # [4,3,H,W]
    relit_row = torch.cat(list(relit), dim=-1)
    save_image(out / "relit_corners.png", relit_row)
    print(f"Example material written to {material_dir}/ ({args.size}x{args.size}, tileable)")
    for name, score in material.seam_scores().items():
        print(f"  {seam_line(name, getattr(material, name), score)}")
    print(f"glTF preview: {out / 'material.glb'}")
    print(f"Tiled preview: {out / 'basecolor_tiled_3x3.png'}")
    print(f"Relit under the paper's four corner lights: {out / 'relit_corners.png'}")
    return 0


def seam_line(name: str, tensor: torch.Tensor, score: float) -> str:
    """One line of the seam report: the map's seam score and what it means (a constant map has no seam to
    measure; at most about 1 the wrap-around step is like the steps beside it; well above 1 is a visible seam)."""
    if float(tensor.max() - tensor.min()) < 1e-6:
        return f"seam score {name:<10} -     (a constant map: nothing to measure)"
    verdict = "seamless" if score <= 1.5 else "a visible seam"
    return f"seam score {name:<10} {score:.2f}  ({verdict}; about 1 or less tiles, well above 1 is a seam)"
