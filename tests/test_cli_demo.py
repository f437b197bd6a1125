from pathlib import Path

from chord_pipeline import Material, load_glb, load_image, seam_score
from chord_pipeline.cli import main


def test_demo_writes_a_complete_tileable_material(tmp_path: Path, capsys) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--size", "64"]) == 0
    material = Material.load(out / "material")
    assert material.size == (64, 64)
    assert material.tileable
    assert (out / "material" / "basecolor.exr").exists()
    for name in ("basecolor", "normal", "height", "roughness"):
        assert seam_score(getattr(material, name)[None]).item() < 1.5, name
    assert material.metalness.max() == 1.0 and material.metalness.min() == 0.0
    from_glb = load_glb(out / "material.glb")
    assert (from_glb.basecolor - material.basecolor).abs().max() <= 1 / 255 + 1e-6
    assert load_image(out / "basecolor_tiled_3x3.png").shape == (1, 3, 192, 192)
    assert load_image(out / "relit_corners.png").shape == (1, 3, 64, 256)
    printed = capsys.readouterr().out
    assert "seam score" in printed and str(out / "material.glb") in printed
