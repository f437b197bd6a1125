"""`chord estimate`: inputs, outputs, failures and exit codes, with the tiny reference weights on the CPU."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from chord_pipeline import Material, load_glb, load_image
from chord_pipeline.cli import main
from chord_pipeline.cli.estimate import collect_images, output_names
from chord_pipeline.loading import LoadedEstimator
from chord_pipeline.utils import devices

MAPS = ("basecolor", "normal", "height", "roughness", "metalness")
REPO_ROOT = Path(__file__).resolve().parents[1]


def write_image(path: Path, seed: int = 0, size: tuple[int, int] = (48, 32)) -> Path:
    """A random RGB image, `size` = (width, height)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    pixels = np.random.default_rng(seed).integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
    Image.fromarray(pixels).save(path)
    return path


def model_args(golden_dir: Path) -> list[str]:
    return [
        "--checkpoint",
        str(golden_dir / "official_tiny_weights.safetensors"),
        "--base-config",
        str(golden_dir / "official_tiny"),
        "--resolution",
        "0",
        "--dtype",
        "float32",
        "--device",
        "cpu",
    ]


def sidecar(folder: Path) -> dict:
    return json.loads((folder / "material.json").read_text())


# --------------------------------------------------------------------------------------- inputs (no model)


def test_collect_images_files_folders_globs_dedup(tmp_path: Path) -> None:
    a = write_image(tmp_path / "imgs" / "a.png")
    b = write_image(tmp_path / "imgs" / "B.JPG")
    c = write_image(tmp_path / "imgs" / "sub" / "c.png")
    (tmp_path / "imgs" / "notes.txt").write_text("not an image")
    (tmp_path / "imgs" / ".hidden.png").write_bytes(a.read_bytes())
    explicit = tmp_path / "imgs" / "raw.dat"  # an explicit file is taken whatever its extension
    explicit.write_bytes(a.read_bytes())

    flat = collect_images([str(tmp_path / "imgs")])
    assert [p.name for p in flat.images] == ["a.png", "B.JPG"]
    deep = collect_images([str(tmp_path / "imgs")], recursive=True)
    assert [p.name for p in deep.images] == ["a.png", "B.JPG", "c.png"]

    # A quoted pattern (not expanded by a shell), '**', explicit files and a differently spelt path: each once.
    spelt = str(tmp_path / "imgs" / "sub" / ".." / "a.png")
    both = collect_images([str(tmp_path / "**" / "*.png"), str(a), spelt, str(b), str(explicit), str(c)])
    assert sorted(p.resolve() for p in both.images) == sorted(p.resolve() for p in (a, b, c, explicit))
    assert len(both.images) == 4
    assert both.images == sorted(both.images, key=lambda p: (str(p.resolve()).casefold(), str(p.resolve())))
    # Stable: the same inputs in another order give the same list.
    again = collect_images([str(c), str(explicit), str(b), spelt, str(tmp_path / "**" / "*.png")]).images
    assert [p.resolve() for p in again] == [p.resolve() for p in both.images]

    missing = collect_images([str(tmp_path / "nope.png"), str(tmp_path / "none" / "*.png"), str(a)])
    assert missing.missing == [str(tmp_path / "nope.png")]
    assert missing.images == [a] and "matched no image" in missing.notes[0]


def test_collect_images_order_is_independent_of_argument_order(tmp_path: Path) -> None:
    files = [write_image(tmp_path / name) for name in ("b.png", "a.png", "c.png")]
    forward = collect_images([str(path) for path in files]).images
    backward = collect_images([str(path) for path in reversed(files)]).images
    assert forward == backward and [p.name for p in forward] == ["a.png", "b.png", "c.png"]


def test_collect_images_skips_the_output_folder(tmp_path: Path) -> None:
    write_image(tmp_path / "a.png")
    write_image(tmp_path / "out" / "a" / "basecolor.png")
    found = collect_images([str(tmp_path)], recursive=True, exclude=tmp_path / "out")
    assert [p.name for p in found.images] == ["a.png"]


def test_output_names_disambiguate_deterministically() -> None:
    images = [Path("x/wood-2.png"), Path("x/wood.png"), Path("y/Wood.png"), Path("z/wood.jpg"), Path("x/stone.png")]
    names = output_names(images)
    assert [names[p] for p in images] == ["wood-2", "wood", "Wood-3", "wood-4", "stone"]
    assert output_names(images) == names


# ----------------------------------------------------------------------------------------------- devices


def test_choose_device(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert devices.choose_device() == torch.device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: True)
    assert devices.choose_device("auto") == torch.device("mps")
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: False)
    assert devices.choose_device("auto") == torch.device("cpu")
    assert devices.choose_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="CUDA is not available"):
        devices.choose_device("cuda")
    with pytest.raises(ValueError, match="MPS is not available"):
        devices.choose_device("mps")
    with pytest.raises(ValueError, match="not a device name"):
        devices.choose_device("gpu0")


def test_choose_dtype(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    cpuinfo = tmp_path / "cpuinfo"
    monkeypatch.setattr(devices, "CPUINFO_PATH", cpuinfo)
    monkeypatch.setattr(torch.backends.mkldnn, "is_available", lambda: True)
    assert devices.choose_dtype("cuda") == torch.bfloat16
    assert devices.choose_dtype("mps") == torch.float32
    # No /proc/cpuinfo (macOS, Windows): float32.
    assert devices.choose_dtype("cpu") == torch.float32
    cpuinfo.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f\n\nprocessor\t: 1\nflags\t\t: fpu\n")
    assert devices.choose_dtype("cpu") == torch.float32
    for flag in ("avx512_bf16", "amx_bf16"):
        cpuinfo.write_text(f"processor\t: 0\nflags\t\t: fpu avx512f {flag} avx2\n")
        assert devices.cpu_flags() >= {flag, "avx512f"}
        assert devices.choose_dtype(torch.device("cpu")) == torch.bfloat16
    monkeypatch.setattr(torch.backends.mkldnn, "is_available", lambda: False)
    assert devices.choose_dtype("cpu") == torch.float32
    assert devices.resolve_dtype("float16", "cpu") == torch.float16
    assert devices.resolve_dtype("auto", "cuda") == torch.bfloat16


# ------------------------------------------------------------------------------------- usage errors (exit 2)


def test_nothing_matched_exits_2_before_loading(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("x")
    out = tmp_path / "out"
    argv = ["estimate", str(tmp_path / "none" / "*.png"), str(tmp_path / "empty"), str(tmp_path / "gone.png")]
    # The checkpoint does not exist either: nothing to do is reported first, without touching the model.
    code = main([*argv, "--out", str(out), "--checkpoint", str(tmp_path / "chord_v1.safetensors")])
    err = capsys.readouterr().err
    assert code == 2
    assert "no input images" in err and "gone.png" in err and "matched no image" in err
    assert not out.exists()


def test_bad_options_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    image = str(write_image(tmp_path / "a.png"))
    out = str(tmp_path / "out")
    with pytest.raises(SystemExit) as exit_info:
        main(["estimate", image, "--out", out, "--padding", "mirror"])
    assert exit_info.value.code == 2
    with pytest.raises(SystemExit) as exit_info:
        main(["estimate", image, "--out", out, "--checkpoint", "a/b", "--pretrained", str(tmp_path)])
    assert exit_info.value.code == 2
    with pytest.raises(SystemExit) as exit_info:
        main(["estimate", image, "--out", out, "--resolution", "-8"])
    assert exit_info.value.code == 2
    capsys.readouterr()
    assert main(["estimate", image, "--out", out, "--tiled", "--resolution", "0"]) == 2
    assert "--tiled" in capsys.readouterr().err
    assert main(["estimate", image, "--out", out, "--pretrained", str(tmp_path), "--base-config", str(tmp_path)]) == 2
    assert "--base-config" in capsys.readouterr().err
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main(["estimate", image, "--out", out, "--device", "cuda"]) == 2
    assert "CUDA is not available" in capsys.readouterr().err
    assert not Path(out).exists()


# ------------------------------------------------------------------------------------ no model (exit 3)


def test_missing_local_checkpoint_exits_3(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    image = write_image(tmp_path / "in" / "a.png")
    out = tmp_path / "out"
    code = main(["estimate", str(image), "--out", str(out), "--checkpoint", "/nonexistent/chord_v1.safetensors"])
    captured = capsys.readouterr()
    assert code == 3
    assert "/nonexistent/chord_v1.safetensors" in captured.err
    assert "Ubisoft/ubisoft-laforge-chord" in captured.err and "accept" in captured.err and "log in" in captured.err
    assert "Traceback" not in captured.err + captured.out
    assert not out.exists()


def test_hub_checkpoint_offline_exits_3(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import huggingface_hub
    from huggingface_hub.errors import LocalEntryNotFoundError

    calls = []

    def offline_download(*args, **kwargs):
        calls.append(kwargs)
        raise LocalEntryNotFoundError("offline")

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.delenv("CHORD_CHECKPOINT", raising=False)
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", offline_download)
    image = write_image(tmp_path / "a.png")
    out = tmp_path / "out"
    # Chord asked for by name: the official repository, not available -> exit 3 with the instructions.
    assert main(["estimate", str(image), "--out", str(out), "--estimator", "chord"]) == 3
    captured = capsys.readouterr()
    assert calls and calls[0]["repo_id"] == "Ubisoft/ubisoft-laforge-chord"
    assert "HF_HUB_OFFLINE is set" in captured.err and "hf auth login" in captured.err
    assert "Traceback" not in captured.err
    assert main(["estimate", str(image), "--out", str(out), "--checkpoint", "someone/chord-copy"]) == 3
    assert calls[-1]["repo_id"] == "someone/chord-copy"
    assert "HF_HUB_OFFLINE is set" in capsys.readouterr().err
    assert not out.exists()


def test_not_a_checkpoint_exits_3(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from safetensors.torch import save_file

    foreign = tmp_path / "other_model.safetensors"
    save_file({"encoder.layer.0.weight": torch.zeros(2, 2), "decoder.bias": torch.zeros(2)}, str(foreign))
    image = write_image(tmp_path / "a.png")
    out = tmp_path / "out"
    assert main(["estimate", str(image), "--out", str(out), "--checkpoint", str(foreign)]) == 3
    err = capsys.readouterr().err
    assert "outside the Chord v1 layout" in err and "encoder.layer.0.weight" in err
    assert "Traceback" not in err
    assert not out.exists()


def test_bad_pretrained_folder_exits_3(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    image = write_image(tmp_path / "a.png")
    assert main(["estimate", str(image), "--out", str(tmp_path / "out"), "--pretrained", str(tmp_path)]) == 3
    assert "model_index.json" in capsys.readouterr().err


# ------------------------------------------------------------------------------------ with the tiny model


def test_folder_with_bad_files(golden_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    folder = tmp_path / "in"
    good = [write_image(folder / "a.png", seed=1), write_image(folder / "b.png", seed=2)]
    (folder / "broken.png").write_text("this is text, not a PNG")
    data = good[0].read_bytes()
    (folder / "truncated.png").write_bytes(data[: len(data) // 2])
    (folder / "notes.txt").write_text("ignored: not an image extension")
    out = tmp_path / "out"

    code = main(["estimate", str(folder), "--out", str(out), *model_args(golden_dir)])
    captured = capsys.readouterr()
    assert code == 1
    assert sorted(os.listdir(out)) == ["a", "b"]  # no partial or staging folder for the bad ones
    for image in good:
        folder_out = out / image.stem
        for name in MAPS:
            assert (folder_out / f"{name}.png").is_file(), name
        material = Material.load(folder_out)
        assert material.size == (32, 48) and material.tileable
        metadata = sidecar(folder_out)["metadata"]
        assert metadata["source"] == str(image.resolve())
        assert metadata["model"]["checkpoint"] == str((golden_dir / "official_tiny_weights.safetensors").resolve())
        assert metadata["settings"] == {
            "processing_resolution": 0,
            "padding": "seamless",
            "tiled": False,
            "dtype": "float32",
            "device": "cpu",
            "grid_search_view": "perspective",
        }
        assert len(metadata["light_direction"]) == 3 and metadata["library_version"]
        assert material.metadata["source"] == str(image.resolve())
    summary = captured.out
    assert "2 written, 0 skipped, 2 failed" in summary and str(out) in summary
    assert "broken.png" in summary and "is not an image" in summary
    assert "truncated.png" in summary and "truncated or corrupt" in summary
    assert "notes.txt" not in captured.out + captured.err
    assert "Traceback" not in captured.err


def test_quoted_glob_files_dedup_and_clashes(golden_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    first = write_image(tmp_path / "x" / "wood.png", seed=1)
    second = write_image(tmp_path / "y" / "wood.png", seed=2)
    stone = write_image(tmp_path / "x" / "stone.jpg", seed=3)
    out = tmp_path / "out"
    # A quoted '**' pattern, the same file again explicitly and the folder: every image once.
    argv = ["estimate", str(tmp_path / "**" / "*.png"), str(first), str(tmp_path / "x"), "--out", str(out)]
    assert main([*argv, *model_args(golden_dir)]) == 0
    captured = capsys.readouterr()
    assert sorted(os.listdir(out)) == ["stone", "wood", "wood-2"]
    assert sidecar(out / "wood")["metadata"]["source"] == str(first.resolve())
    assert sidecar(out / "wood-2")["metadata"]["source"] == str(second.resolve())
    assert sidecar(out / "stone")["metadata"]["source"] == str(stone.resolve())
    assert "share the name 'wood'" in captured.err and "wood-2/" in captured.err
    assert "3 written, 0 skipped, 0 failed" in captured.out


def test_skip_existing_and_overwrite(golden_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    image = write_image(tmp_path / "a.png")
    out = tmp_path / "out"
    argv = ["estimate", str(image), "--out", str(out), *model_args(golden_dir)]
    assert main(argv) == 0
    marker = out / "a" / "marker.txt"
    marker.write_text("kept unless --overwrite")
    capsys.readouterr()

    assert main(argv) == 0  # skipping an existing folder is a success
    captured = capsys.readouterr()
    assert "0 written, 1 skipped, 0 failed" in captured.out and "--overwrite" in captured.err
    assert marker.exists()

    assert main([*argv, "--overwrite"]) == 0
    assert "1 written, 0 skipped" in capsys.readouterr().out
    assert not marker.exists() and Material.load(out / "a").size == (32, 48)
    assert sorted(os.listdir(out)) == ["a"]

    # A folder that is not a material is never replaced.
    other = write_image(tmp_path / "notes" / "b.png")
    (out / "b").mkdir()
    (out / "b" / "mine.txt").write_text("precious")
    assert main(["estimate", str(other), "--out", str(out), *model_args(golden_dir), "--overwrite"]) == 1
    assert "not a material folder" in capsys.readouterr().out
    assert (out / "b" / "mine.txt").read_text() == "precious"


def test_exports_and_exr(golden_dir: Path, tmp_path: Path) -> None:
    image = write_image(tmp_path / "bricks 01.png")
    out = tmp_path / "out"
    argv = ["estimate", str(image), "--out", str(out), *model_args(golden_dir), "--quiet"]
    assert main([*argv, "--export", "unreal", "--export", "glb", "--export", "unreal", "--formats", "png", "exr"]) == 0
    folder = out / "bricks 01"
    for suffix in ("BaseColor", "Normal", "ORM", "Height"):
        assert (folder / "unreal" / f"bricks 01_{suffix}.png").is_file(), suffix
    glb = load_glb(folder / "bricks 01.glb")
    material = Material.load(folder)
    assert glb.size == material.size == (32, 48)
    for name in MAPS:
        assert (folder / f"{name}.exr").is_file(), name
    from_exr = Material.load(folder, file_format="exr")
    assert (from_exr.roughness - material.roughness).abs().max() <= 1 / 255 + 1e-6


def test_checkpoint_from_environment_and_pretrained_folder(
    golden_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from chord_pipeline import ChordPipeline

    image = write_image(tmp_path / "a.png")
    weights = golden_dir / "official_tiny_weights.safetensors"
    monkeypatch.setenv("CHORD_CHECKPOINT", str(weights))
    settings = ["--resolution", "32", "--dtype", "float32", "--device", "cpu", "--quiet"]
    base = ["--base-config", str(golden_dir / "official_tiny")]
    argv = ["estimate", str(image), "--out", str(tmp_path / "env"), *base, *settings, "--padding", "zeros", "--tiled"]
    assert main(argv) == 0  # 48 pixels wide, tiles of 32
    metadata = sidecar(tmp_path / "env" / "a")["metadata"]
    assert metadata["model"]["checkpoint"] == str(weights.resolve())
    assert metadata["settings"]["padding"] == "zeros" and metadata["settings"]["processing_resolution"] == 32
    assert metadata["settings"]["tiled"] is True
    assert not Material.load(tmp_path / "env" / "a").tileable

    pretrained = tmp_path / "pretrained"
    ChordPipeline.from_official_checkpoint(weights, base_config=golden_dir / "official_tiny").save_pretrained(
        pretrained
    )
    argv = ["estimate", str(image), "--out", str(tmp_path / "pre"), "--pretrained", str(pretrained), *settings]
    assert main([*argv, "--grid-search-view", "orthographic"]) == 0
    metadata = sidecar(tmp_path / "pre" / "a")["metadata"]
    assert metadata["model"] == {"name": "chord", "pretrained": str(pretrained.resolve())}
    assert metadata["settings"]["grid_search_view"] == "orthographic"
    assert metadata["settings"]["padding"] == "seamless"


def test_resolution_must_fit_the_model(golden_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    image = write_image(tmp_path / "a.png")
    argv = ["estimate", str(image), "--out", str(tmp_path / "out"), *model_args(golden_dir), "--resolution", "30"]
    assert main(argv) == 2
    assert "multiple of 4" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_unexpected_errors_are_reported_per_image(
    golden_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    images = [write_image(tmp_path / "in" / f"{name}.png", seed=i) for i, name in enumerate("ab")]
    original = LoadedEstimator.estimate

    def flaky(self, image, metadata):
        if metadata["name"] == "a":
            raise RuntimeError("something broke")
        return original(self, image, metadata)

    monkeypatch.setattr(LoadedEstimator, "estimate", flaky)
    assert main(["estimate", str(tmp_path / "in"), "--out", str(tmp_path / "out"), *model_args(golden_dir)]) == 1
    captured = capsys.readouterr()
    assert "a.png: unexpected RuntimeError: something broke" in captured.out
    assert "Traceback" not in captured.err
    assert sorted(os.listdir(tmp_path / "out")) == ["b"] and images

    def interrupt(self, image, metadata):
        raise KeyboardInterrupt

    monkeypatch.setattr(LoadedEstimator, "estimate", interrupt)
    assert main(["estimate", str(tmp_path / "in"), "--out", str(tmp_path / "out2"), *model_args(golden_dir)]) == 130
    assert "interrupted after 0 written" in capsys.readouterr().out


@pytest.mark.slow  # a subprocess
def test_entry_point_subprocess(golden_dir: Path, tmp_path: Path) -> None:
    write_image(tmp_path / "in" / "a.png")
    (tmp_path / "in" / "broken.png").write_text("not an image")
    out = tmp_path / "out"
    result = subprocess.run(
        [sys.executable, "-m", "chord_pipeline", "estimate", str(tmp_path / "in" / "*.png"), "--out", str(out)]
        + model_args(golden_dir),
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=300,
    )
    assert result.returncode == 1, result.stderr
    assert "1 written, 0 skipped, 1 failed" in result.stdout and "broken.png" in result.stdout
    assert "Traceback" not in result.stderr
    assert Material.load(out / "a").size == (32, 48)


def test_no_weights_configured_falls_back_to_the_classic_estimator_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import huggingface_hub
    from huggingface_hub.errors import LocalEntryNotFoundError

    def offline_download(*args, **kwargs):
        raise LocalEntryNotFoundError("offline")

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.delenv("CHORD_CHECKPOINT", raising=False)
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", offline_download)
    image = write_image(tmp_path / "a.png", size=(40, 24))
    out = tmp_path / "out"
    assert main(["estimate", str(image), "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "using the classic estimator" in err and "hf auth login" in err  # said even with --quiet
    material = Material.load(out / "a")
    assert material.size == (24, 40)
    model = sidecar(out / "a")["metadata"]["model"]
    assert model["name"] == "classic" and "HF_HUB_OFFLINE" in model["why"]
    # Asked for explicitly, it needs no hub at all.
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", None)
    assert main(["estimate", str(image), "--out", str(tmp_path / "out2"), "--estimator", "classic", "--quiet"]) == 0
    assert sidecar(tmp_path / "out2" / "a")["metadata"]["model"]["why"] == "--estimator classic"


def test_an_unreachable_hub_falls_back_to_the_classic_estimator_without_a_download(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch, closed_hub: str
) -> None:
    """A firewall that blocks the hub, without HF_HUB_OFFLINE (`HF_ENDPOINT` at a closed port, as `huggingface_hub`
    reads it): the download, whose retries would hold the command up, is never tried, the classic material is
    written, and the output says why."""
    import huggingface_hub

    def no_download(*args, **kwargs):
        raise AssertionError(f"no download may be tried when the hub does not answer: {kwargs}")

    monkeypatch.delenv("CHORD_CHECKPOINT", raising=False)
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", no_download)
    image = write_image(tmp_path / "a.png", size=(32, 32))
    out = tmp_path / "out"
    assert main(["estimate", str(image), "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "using the classic estimator" in err and "did not answer" in err and "HF_HUB_OFFLINE=1" in err
    model = sidecar(out / "a")["metadata"]["model"]
    assert model["name"] == "classic" and "the hub could not be reached" in model["why"].lower()
    assert Material.load(out / "a").size == (32, 32)
    # Chord asked for by name: exit 3 with the same reason, still without a download.
    assert main(["estimate", str(image), "--out", str(tmp_path / "out2"), "--estimator", "chord"]) == 3
    assert "did not answer" in capsys.readouterr().err


# ------------------------------------------------------------------------------------ inputs that do not tile


def write_tiling_inputs(shared_images: Path, folder: Path) -> tuple[Path, Path]:
    """A texture that tiles (the stone example resampled periodically) and a crop of it that does not, 64 px."""
    from chord_pipeline import save_image
    from chord_pipeline.utils.image_ops import resize, resize_periodic

    stone = load_image(shared_images / "stone.jpg")
    folder.mkdir(parents=True, exist_ok=True)
    texture, crop = folder / "texture.png", folder / "crop.png"
    save_image(texture, resize_periodic(stone, (64, 64)).clamp(0, 1))
    save_image(crop, resize(stone[..., 100:612, 300:812], (64, 64)).clamp(0, 1))
    return texture, crop


def test_inputs_that_do_not_tile_are_recorded_so_or_made_tileable(
    shared_images: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    texture, crop = write_tiling_inputs(shared_images, tmp_path / "in")
    out = tmp_path / "out"
    args = ["estimate", str(texture), str(crop), "--estimator", "classic", "--resolution", "0", "--quiet"]
    assert main([*args, "--out", str(out)]) == 0
    assert "1 did not tile (0 made tileable, 1 written as not tileable)" in capsys.readouterr().out
    assert sidecar(out / "texture")["tileable"] is True
    record = sidecar(out / "crop")
    assert record["tileable"] is False
    tiling = record["metadata"]["tiling"]
    assert tiling["input_seam_score"] > 3 and not tiling["input_tileable"] and not tiling["made_tileable"]
    assert record["metadata"]["options"]["tileable"] == "auto"

    made = tmp_path / "made"
    assert main([*args, "--out", str(made), "--make-tileable"]) == 0
    assert "1 did not tile (1 made tileable, 0 written as not tileable)" in capsys.readouterr().out
    record = sidecar(made / "crop")
    assert record["tileable"] is True and record["metadata"]["tiling"]["made_tileable"]
    assert record["metadata"]["options"]["make_tileable"] is True
    assert Material.load(made / "crop").seam_scores()["basecolor"] < 1.5

    # Said instead of measured: every input taken not to tile.
    told = tmp_path / "told"
    assert main([*args, "--out", str(told), "--tileable", "no"]) == 0
    assert sidecar(told / "texture")["tileable"] is False
    assert sidecar(told / "texture")["metadata"]["tiling"]["judged"] == "given"


def test_tiling_notes_and_option_checks(shared_images: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    texture, crop = write_tiling_inputs(shared_images, tmp_path / "in")
    args = ["estimate", str(crop), "--estimator", "classic", "--resolution", "0", "--out", str(tmp_path / "out")]
    assert main([*args, "--tileable", "yes", "--make-tileable"]) == 2
    assert "--make-tileable" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main([*args, "--tileable", "maybe"])
    assert exit_info.value.code == 2
    with pytest.raises(SystemExit) as exit_info:
        main([*args, "--ao-strength", "-1"])
    assert exit_info.value.code == 2
    capsys.readouterr()
    # Without --quiet each input that does not tile gets a note; --ao-strength 0 writes no ambient occlusion.
    assert main([*args, "--ao-strength", "0"]) == 0
    assert "crop: does not tile (seam score" in capsys.readouterr().err
    assert not (tmp_path / "out" / "crop" / "ambient_occlusion.png").exists()
    assert sidecar(tmp_path / "out" / "crop")["metadata"]["options"]["ambient_occlusion_strength"] == 0.0
