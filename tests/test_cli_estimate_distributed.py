"""`chord estimate` under `accelerate launch`: the inputs shared out between processes, each input estimated by
exactly one of them, one summary of all of them, the outputs of a single-process run."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from concurrency import free_port

from chord_pipeline.cli import main
from chord_pipeline.cli.common import Console, ExitCode, Processes, launched_by_accelerate, write_line
from chord_pipeline.cli.estimate import ShareReport, batch_exit_code, batch_summary
from chord_pipeline.cli.inputs import Inputs, process_share

REPO_ROOT = Path(__file__).resolve().parents[1]
FAMILIES = ("bricks", "tiles", "wood_planks", "cobblestones", "metal_plates", "leather")
# What a process of a launch says about each input it is done with.
SHARE_LINE = re.compile(r"^process (\d+) of (\d+): (wrote|failed|skipped) '([^']*)'(?: from '([^']*)')?")


# ---------------------------------------------------------------------------------------- sharing (no launch)


def test_process_share_is_deterministic_disjoint_complete_and_balanced() -> None:
    items = [f"image{i:02d}.png" for i in range(11)]
    for count in (1, 2, 3, 4, 11, 13):
        shares = [process_share(items, index, count) for index in range(count)]
        assert shares == [process_share(items, index, count) for index in range(count)]
        taken = [item for share in shares for item in share]
        assert sorted(taken) == items and len(set(taken)) == len(items)  # every item once, none twice
        assert max(map(len, shares)) - min(map(len, shares)) <= 1
        assert shares[0][0] == items[0] and all(share == sorted(share) for share in shares)
    assert process_share(items, 1, 3) == ["image01.png", "image04.png", "image07.png", "image10.png"]
    assert process_share(range(5), 0, 2) == [0, 2, 4]
    for index, count in ((0, 0), (2, 2), (-1, 2), (True, 2), (0, 1.0)):
        with pytest.raises(ValueError, match="process_index|num_processes"):
            process_share(items, index, count)


def test_launch_environment_and_the_processes() -> None:
    assert not launched_by_accelerate({})
    assert not launched_by_accelerate({"WORLD_SIZE": "1", "RANK": "0"})
    assert launched_by_accelerate({"WORLD_SIZE": "2"})
    assert launched_by_accelerate({"ACCELERATE_MIXED_PRECISION": "no"})  # a one-process `accelerate launch`

    alone = Processes()
    assert (alone.index, alone.count, alone.is_main, alone.device) == (0, 1, True, None)
    assert alone.gather({"a": 1}) == [{"a": 1}] and alone.broadcast([3]) == [3]
    assert alone.first_problem(None) is None and alone.first_problem((2, "bad")) == (2, "bad")
    assert alone.device_for("auto") == "auto" and alone.device_for("cuda:1") == "cuda:1"

    state = SimpleNamespace(process_index=1, num_processes=2, device=torch.device("cuda", 1))
    second = Processes(state)
    assert (second.index, second.count, second.is_main, second.label) == (1, 2, False, "process 1 of 2")
    # auto and a bare `cuda` mean the process's own GPU; a device named in full is taken as given.
    assert second.device_for("auto") == second.device_for("cuda") == "cuda:1"
    assert second.device_for("cuda:0") == "cuda:0" and second.device_for("cpu") == "cpu"


def test_summary_and_exit_code_cover_every_process() -> None:
    inputs = Inputs(images=[Path(f"in/{name}.png") for name in "abcd"], missing=["nope.png"])
    reports = [
        ShareReport(0, written=[0], failed=[(2, "is not an image")], not_tiling=1),
        ShareReport(1, written=[1], skipped=[3]),
    ]
    summary = batch_summary(inputs, reports, Path("out"), 1.0)
    lines = summary.splitlines()
    assert lines[0].startswith("2 written, 1 skipped, 2 failed in 1.0 s; output folder: out; 1 did not tile")
    assert lines[1] == "by process: 0: 1 written, 0 skipped, 1 failed; 1: 1 written, 1 skipped, 0 failed"
    assert lines[2:] == ["failed:", "  nope.png: no such file or folder", "  in/c.png: is not an image"]
    # The exit code follows from every process's report, so it is the same on all of them.
    assert batch_exit_code(inputs, reports) == batch_exit_code(inputs, reports[::-1]) == ExitCode.FAILED
    assert batch_exit_code(Inputs(images=inputs.images), [ShareReport(0, written=[0, 1]), ShareReport(1)]) == 0
    reports[1].interrupted = True
    assert batch_exit_code(inputs, reports) == ExitCode.INTERRUPTED
    assert batch_summary(inputs, reports, Path("out"), 1.0).startswith("interrupted after 2 written")
    # One process: the summary of a plain run (no per-process line).
    assert "by process" not in batch_summary(inputs, reports[:1], Path("out"), 1.0)


class RecordingStream:
    """A text stream that records each `write` call (what an unbuffered stderr turns into one system call)."""

    def __init__(self) -> None:
        self.writes: list[str] = []

    def write(self, text: str) -> int:
        self.writes.append(text)
        return len(text)

    def flush(self) -> None:
        pass


def test_each_message_line_is_written_whole(monkeypatch: pytest.MonkeyPatch) -> None:
    # The processes of a launch share one stderr: a line written as text then newline (two system calls under
    # PYTHONUNBUFFERED) can have another process's line land between the two, which ran two lines into one in CI.
    stream = RecordingStream()
    monkeypatch.setattr(sys, "stderr", stream)
    console = Console("chord estimate")
    console.note("process 1 of 2: wrote 'out/tiles' from 'in/tiles.png'")
    console.error("bad input")
    write_line("plain")
    assert stream.writes == [
        "process 1 of 2: wrote 'out/tiles' from 'in/tiles.png'\n",
        "chord estimate: error: bad input\n",
        "plain\n",
    ]
    Console("chord estimate", quiet=True).note("silenced")
    assert len(stream.writes) == 3


def test_help_documents_the_launch_without_importing_accelerate(
    capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "accelerate", None)  # importing it would fail
    with pytest.raises(SystemExit) as exit_info:
        main(["estimate", "--help"])
    assert exit_info.value.code == 0
    assert "accelerate launch" in capsys.readouterr().out


# ---------------------------------------------------------------------------------------- a 2-process launch


def write_textures(folder: Path) -> list[Path]:
    """Six small rendered procedural textures (32-48 px) and one corrupt file; returns them sorted."""
    from chord_pipeline.data.rendering import render_training_image
    from chord_pipeline.io.images import save_image
    from chord_pipeline.physics.render import Lights
    from chord_pipeline.procedural import generate_material

    for seed, family in enumerate(FAMILIES):
        size = (32, 48) if seed % 2 else 40
        image = render_training_image(generate_material(family, size, seed=seed), Lights.directional()).image[0]
        save_image(folder / f"{family}.png", image)
    (folder / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    return sorted(folder.iterdir())


def folder_files(folder: Path) -> dict[str, bytes]:
    return {str(path.relative_to(folder)): path.read_bytes() for path in sorted(folder.rglob("*")) if path.is_file()}


@pytest.mark.slow  # an `accelerate launch` of two processes
def test_two_processes_estimate_each_input_once_and_match_one_process(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "in"
    folder.mkdir()
    inputs = write_textures(folder)
    corrupt = folder / "corrupt.png"

    # One process, as a plain `chord estimate` (which must not import accelerate).
    single = tmp_path / "single"
    with monkeypatch.context() as patch:
        patch.setitem(sys.modules, "accelerate", None)  # importing it would fail
        assert main(["estimate", str(folder), "--out", str(single), "--estimator", "classic"]) == ExitCode.FAILED
    assert "6 written, 0 skipped, 1 failed" in capsys.readouterr().out

    # Two CPU processes.
    launched = tmp_path / "launched"
    command = [sys.executable, "-m", "accelerate.commands.launch", "--multi_gpu", "--num_processes", "2"]
    command += ["--num_machines", "1", "--main_process_port", str(free_port()), "--mixed_precision", "no"]
    command += ["--dynamo_backend", "no", "-m", "chord_pipeline", "estimate", str(folder), "--out", str(launched)]
    command += ["--estimator", "classic"]
    env = {k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_PORT")}
    env.update(ACCELERATE_USE_CPU="1", OMP_NUM_THREADS="1", HF_HUB_OFFLINE="1")
    result = subprocess.run(command, env=env, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    # A process exits 1 (an input failed), which the launcher reports as its own failure, status 1.
    assert result.returncode == 1, result.stderr[-3000:]
    assert f'File "{REPO_ROOT / "chord_pipeline"}' not in result.stderr, result.stderr[-3000:]  # no traceback of ours

    # Every input done by exactly one process, both taking part; the corrupt one reported once.
    done: dict[str, list[int]] = {}
    for line in result.stderr.splitlines():
        match = SHARE_LINE.match(line)
        if match:
            assert match[2] == "2" and match[3] != "skipped", line
            done.setdefault(match[5] or match[4], []).append(int(match[1]))
    assert sorted(done) == sorted(str(path) for path in inputs), result.stderr[-3000:]
    assert all(len(processes) == 1 for processes in done.values()), done
    assert {processes[0] for processes in done.values()} == {0, 1}
    assert result.stderr.count("using the classic estimator") == 1

    # One summary, by the main process, of both processes.
    assert result.stdout.count("output folder:") == 1, result.stdout
    assert "6 written, 0 skipped, 1 failed" in result.stdout
    assert re.search(
        r"by process: 0: \d written, 0 skipped, \d failed; 1: \d written, 0 skipped, \d failed", result.stdout
    )
    failed = result.stdout.split("\nfailed:\n")[1].splitlines()
    assert len(failed) == 1 and failed[0].startswith(f"  {corrupt}: ") and "is not an image" in failed[0]

    # The outputs of the single run, every file byte for byte, material.json included: it records no time,
    # process or host, and the classic estimator's device is the CPU in both runs.
    assert sorted(os.listdir(launched)) == sorted(os.listdir(single)) == sorted(p.stem for p in inputs if p != corrupt)
    assert folder_files(launched) == folder_files(single)
    assert json.loads((launched / "bricks" / "material.json").read_text())["metadata"]["settings"]["device"] == "cpu"
