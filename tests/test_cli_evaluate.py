"""`chord eval`: folders of estimated materials against their ground truth, and the procedural benchmark."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import pytest

from chord_pipeline.cli import main
from chord_pipeline.evaluation.metrics import EVALUATED_MAPS
from chord_pipeline.procedural import generate_material

pytestmark = pytest.mark.usefixtures("one_thread")

SIZE = 32


@pytest.fixture(autouse=True)
def _no_lpips(monkeypatch):
    """LPIPS unavailable whatever is installed: the package cannot be imported."""
    monkeypatch.setitem(sys.modules, "lpips", None)


@pytest.fixture
def folders(tmp_path: Path) -> tuple[Path, Path]:
    """GT: bricks, tiles, broken; PRED: bricks (identical), tiles (darker basecolor), broken (bad sidecar), extra."""
    gt, pred = tmp_path / "gt", tmp_path / "my_method"
    for family in ("bricks", "tiles"):
        material = generate_material(family, SIZE, seed=1000)
        material.save(gt / family)
        if family == "tiles":
            material = dataclasses.replace(material, basecolor=material.basecolor * 0.8)
        material.save(pred / family)
    generate_material("leather", SIZE, seed=1000).save(gt / "broken")
    (pred / "broken").mkdir()
    (pred / "broken" / "material.json").write_text("{not json")
    generate_material("bark", SIZE, seed=1000).save(pred / "extra")
    return pred, gt


def test_eval_folders_scores_matched_pairs_and_reports_the_rest(folders, capsys) -> None:
    pred, gt = folders
    assert main(["eval", str(pred), str(gt)]) == 1  # the broken pair failed
    report = json.loads((pred / "results.json").read_text())
    for key in ("format", "mode", "settings", "methods", "materials", "failed", "unmatched", "skipped"):
        assert key in report, key
    assert report["mode"] == "folders" and list(report["methods"]) == ["my_method"]
    per_material = report["materials"]["my_method"]
    assert set(per_material) == {"bricks", "tiles"}
    assert all(per_material["bricks"][f"{name}/psnr"] == 100.0 for name in (*EVALUATED_MAPS, "relit"))
    assert per_material["bricks"]["normal/angular_error"] < 1e-6
    assert per_material["tiles"]["basecolor/psnr"] < 40.0 and per_material["tiles"]["normal/psnr"] == 100.0
    mean = report["methods"]["my_method"]["basecolor/psnr"]
    assert mean == pytest.approx((100.0 + per_material["tiles"]["basecolor/psnr"]) / 2)
    assert "could not be loaded" in report["failed"]["my_method"]["broken"]
    assert report["unmatched"] == {"predicted_only": ["extra"], "ground_truth_only": []}
    assert "lpips" in report["skipped"]["lpips"]
    assert "my_method" in report["settings"]["method"]
    assert report["methods"]["my_method"]["basecolor/lpips_skipped"] == report["skipped"]["lpips"]
    assert not any(key.endswith("/lpips") for key in report["methods"]["my_method"])

    markdown = (pred / "results.md").read_text()
    assert "| my_method |" in markdown and "| bricks |" in markdown and "| tiles |" in markdown
    assert "LPIPS skipped:" in markdown and "`broken`" in markdown and "`extra`" in markdown
    printed = capsys.readouterr().out
    assert "| my_method |" in printed and "`broken`" in printed and "results.json" in printed
    assert not [path.name for path in pred.iterdir() if path.name.startswith(".")]  # no temporary files left


def test_eval_folders_out_option_and_two_material_folders(folders, tmp_path: Path) -> None:
    pred, gt = folders
    out = tmp_path / "report"
    assert main(["eval", str(pred / "bricks"), str(gt / "bricks"), "--out", str(out), "--quiet"]) == 0
    report = json.loads((out / "results.json").read_text())
    assert report["materials"] == {"bricks": {"bricks": report["methods"]["bricks"]}}
    assert report["methods"]["bricks"]["basecolor/psnr"] == 100.0
    assert (out / "results.md").is_file() and not (pred / "bricks" / "results.md").exists()


def test_eval_usage_errors(folders, tmp_path: Path, capsys) -> None:
    pred, gt = folders
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["eval"]) == 2
    assert main(["eval", str(pred)]) == 2
    assert main(["eval", str(pred), str(tmp_path / "missing")]) == 2
    assert main(["eval", str(pred), str(empty)]) == 2  # nothing matched
    assert main(["eval", str(pred), str(gt), "--size", "64"]) == 2
    assert main(["eval", str(pred), str(gt), "--oracle-light"]) == 2
    assert main(["eval", "--procedural", str(pred)]) == 2
    assert main(["eval", "--procedural", "--families", "marble"]) == 2
    assert main(["eval", "--procedural", "--seeds", "1000", "1000"]) == 2
    errors = capsys.readouterr().err
    for message in ("PRED_DIR and GT_DIR", "not an existing folder", "namesake", "only work with --procedural"):
        assert message in errors, message
    assert "marble" in errors
    with pytest.raises(SystemExit) as exit_info:
        main(["eval", "--procedural", "--estimators", "oracle"])
    assert exit_info.value.code == 2
    assert not (empty / "results.json").exists()


def test_eval_procedural_benchmark_writes_both_methods(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bench"
    argv = ["eval", "--procedural", "--estimators", "trivial", "classic", "--size", "64", "--seeds", "1000"]
    assert main([*argv, "--families", "bricks", "tiles", "--out", str(out)]) == 0
    markdown = (out / "results.md").read_text()
    assert "| trivial |" in markdown and "| classic |" in markdown
    assert "corner directional lights" in markdown and "ORACLE" not in markdown
    report = json.loads((out / "results.json").read_text())
    assert report["mode"] == "procedural" and list(report["methods"]) == ["trivial", "classic"]
    assert report["settings"]["materials"] == ["bricks_1000", "tiles_1000"]
    assert report["settings"]["lighting"] == "corners" and report["settings"]["oracle_light"] is False
    assert set(report["families"]["classic"]) == {"bricks", "tiles"}
    assert set(report["materials"]["trivial"]) == {"bricks_1000", "tiles_1000"}
    assert report["failed"] == {} and "lpips" in report["skipped"]
    for method in ("trivial", "classic"):
        row = report["methods"][method]
        assert 0.0 < row["basecolor/psnr"] < 100.0 and 0.0 < row["normal/angular_error"] < 90.0
    printed = capsys.readouterr().out
    assert "| trivial |" in printed and "| classic |" in printed


def test_eval_chord_without_weights_exits_3_and_never_falls_back(tmp_path: Path, monkeypatch, capsys) -> None:
    from chord_pipeline.models import official_checkpoint

    def missing(reference=None):
        raise official_checkpoint.ChordWeightsNotFoundError("no weights here")

    monkeypatch.setattr(official_checkpoint, "resolve_checkpoint", missing)
    out = tmp_path / "bench"
    argv = ["eval", "--procedural", "--estimators", "chord", "--size", "16", "--families", "bricks", "--out", str(out)]
    assert main(argv) == 3
    assert "no weights here" in capsys.readouterr().err
    assert not out.exists()


def test_eval_unseen_test_set_with_the_previous_classic(tmp_path: Path, capsys) -> None:
    from chord_pipeline.cli.evaluate import DEFAULT_ESTIMATORS, ESTIMATOR_CHOICES

    assert DEFAULT_ESTIMATORS == ("classic", "classic-previous", "trivial")
    assert set(ESTIMATOR_CHOICES) == {"classic", "classic-previous", "trivial", "chord"}
    out = tmp_path / "unseen"
    argv = ["eval", "--procedural", "--test-set", "unseen", "--families", "rusty_metal_plate", "concrete"]
    argv += ["--estimators", "trivial", "classic-previous", "--size", "24", "--seeds", "1000", "--lighting", "chord"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    report = json.loads((out / "results.json").read_text())
    assert report["settings"]["test_set"] == "unseen"
    assert report["settings"]["materials"] == ["rusty_metal_plate_1000", "concrete_1000"]
    assert set(report["families"]["trivial"]) == {"rusty_metal_plate", "concrete"}
    trivial = report["families"]["trivial"]
    assert (
        trivial["rusty_metal_plate"]["metalness/iou"] == 0.0
        and "metalness/false_metal" not in trivial["rusty_metal_plate"]
    )
    assert trivial["concrete"]["metalness/false_metal"] == 0.0
    for method in ("trivial", "classic-previous"):
        assert report["methods"][method]["roughness/mae"] > 0.0
        assert report["methods"][method]["roughness/mae_best_constant"] > 0.0
    markdown = (out / "results.md").read_text()
    assert "materials of unseen kinds" in markdown and "2 unseen kinds" in markdown
    assert "roughness MAE / best constant" in markdown and "| classic-previous |" in markdown
    printed = capsys.readouterr().out
    assert "false metal on dielectrics" in printed

    assert main(["eval", "--procedural", "--test-set", "unseen", "--families", "bricks"]) == 2
    assert "bricks" in capsys.readouterr().err
    gt = tmp_path / "gt"
    gt.mkdir()
    assert main(["eval", str(gt), str(gt), "--test-set", "all"]) == 2
    assert "only work with --procedural" in capsys.readouterr().err
