"""`chord estimate --export` folders explain themselves as the app's zips do; `chord demo` reports seams honestly."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from chord_pipeline.cli import main
from chord_pipeline.cli.demo import seam_line
from chord_pipeline.io.images import save_image


def test_an_export_folder_has_its_manifest_and_readme(tmp_path: Path) -> None:
    image = save_image(tmp_path / "stone.png", torch.rand(3, 32, 32))
    out = tmp_path / "out"
    assert (
        main(["estimate", str(image), "--out", str(out), "--estimator", "classic", "--export", "gltf", "--quiet"]) == 0
    )
    export = out / "stone" / "gltf"
    manifest = json.loads((export / "material.json").read_text())
    assert manifest["profile"] == "gltf" and manifest["normal_convention"] == "opengl"
    listed = {entry["file"] for entry in manifest["files"]}
    on_disk = {path.name for path in export.iterdir()} - {"material.json", "README.txt"}
    assert listed >= on_disk and on_disk  # every exported texture is described
    readme = (export / "README.txt").read_text()
    assert "glTF" in readme or "gltf" in readme


def test_demo_reports_each_maps_seam_and_its_glb(tmp_path: Path, capsys) -> None:
    assert main(["demo", "--out", str(tmp_path / "demo"), "--size", "64"]) == 0
    printed = capsys.readouterr().out
    assert sum("seam score" in line for line in printed.splitlines()) == 5
    assert "material.glb" in printed and (tmp_path / "demo" / "material.glb").is_file()


def test_a_constant_map_has_no_seam_to_measure() -> None:
    line = seam_line("metalness", torch.zeros(1, 8, 8), 0.0)
    assert "constant" in line and "0.00" not in line
    assert "a visible seam" in seam_line("basecolor", torch.rand(3, 8, 8), 4.2)
    assert "seamless" in seam_line("basecolor", torch.rand(3, 8, 8), 0.9)
