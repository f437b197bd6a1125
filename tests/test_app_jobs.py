"""How a tab's job ends when it gives no result: Cancel's message stays, a failure keeps the earlier result on screen
with its message beside it (browser), and scripts get an error they can catch."""

from __future__ import annotations

import json

import pytest

gr = pytest.importorskip("gradio")

from app_support import CONTROLS, StandInView, classic_context, texture, upload  # noqa: E402

from demo import estimate  # noqa: E402
from demo.context import (  # noqa: E402
    FAILED_NOTE,
    NO_RESULT_NOTE_STARTS,
    RUNNING_NOTE,
    RUNNING_NOTE_JS,
    describes_no_result,
)
from demo.files import InputError  # noqa: E402


class _Browser:
    """A request from the app's page: it has headers, and none marks it as a script's."""

    session_hash = "page"
    headers = {"user-agent": "Mozilla/5.0"}


class _Script(_Browser):
    headers = {"x-gradio-user": "api"}  # what gradio_client sends with every prediction


@pytest.fixture
def classic(tmp_path):
    return classic_context(tmp_path)


def _bad_input(token, progress):
    raise InputError("Texture: the image is 1x1 pixels")


def _broken(token, progress):
    raise KeyError("x")


@pytest.mark.parametrize(
    ("work", "title", "words"),
    [(_bad_input, "Please check the input", "1x1 pixels"), (_broken, "Error", "The job failed: KeyError")],
)
def test_a_failure_in_the_browser_keeps_the_earlier_result_and_says_why(classic, work, title, words):
    values = classic.jobs.run("estimate", work, StandInView(), CONTROLS, _Browser())
    assert len(values) == len(StandInView.outputs)
    skipped = [value for index, value in enumerate(values) if index != 1]
    assert all(isinstance(value, type(gr.skip())) for value in skipped)  # every output but the note is unchanged
    note = values[1]
    assert note.startswith(f"**{title}.**") and words in note and "earlier result" in note
    assert classic.workspace.result_folders() == []
    # The event ended without an error, so the failure handler does not fire; were it to, it says the same.
    assert classic.jobs.note_after_failure(_Browser(), "estimate") == note
    assert classic.jobs.note_after_failure(_Browser(), "estimate") == FAILED_NOTE  # said once


def test_a_script_gets_the_error(classic):
    with pytest.raises(gr.Error, match="1x1 pixels"):
        classic.jobs.run("estimate", _bad_input, StandInView(), CONTROLS, _Script())


def test_the_cancel_message_outlives_the_cancelled_run(classic):
    """Gradio reports a cancelled event as failed; the failure handler then shows what Cancel said, not a failure."""
    said = {}

    def work(token, progress):
        said["cancel"] = classic.jobs.cancel(_Browser(), "estimate")  # the Cancel button, mid-job
        token.check()

    values = classic.jobs.run("estimate", work, StandInView(), CONTROLS, _Browser())
    assert values[1].startswith("**Cancelled.**")  # what the run itself returns (Gradio discards it)
    after = classic.jobs.note_after_failure(_Browser(), "estimate")
    assert after == said["cancel"] and after.startswith("**Cancelled** the estimate after")
    # Another tab's failure handler, or another session's, is not given this tab's message.
    classic.jobs.cancel(_Browser(), "estimate")  # nothing running: records nothing
    assert classic.jobs.note_after_failure(_Browser(), "text") == FAILED_NOTE


def test_a_new_run_forgets_the_last_runs_note(classic):
    classic.jobs.run("estimate", _bad_input, StandInView(), CONTROLS, _Browser())

    def bad_again(token, progress):
        raise InputError("Texture: again")

    classic.jobs.run("estimate", bad_again, StandInView(), CONTROLS, _Browser())
    assert "again" in classic.jobs.note_after_failure(_Browser(), "estimate")


def test_run_replaces_a_failure_or_cancel_note_and_keeps_a_results_note(classic):
    """Pressing Run again must not leave the last run's "Please check the input" up, where it reads as this run's
    (the page replaces every note `describes_no_result` accepts, `RUNNING_NOTE_JS`); a result's note stays until
    the new one."""
    notes = [
        classic.jobs.run("estimate", work, StandInView(), CONTROLS, _Browser())[1] for work in (_bad_input, _broken)
    ]
    notes += [FAILED_NOTE, classic.jobs.cancel(_Browser(), "estimate")]  # the failure handler's; nothing running

    def cancelled(token, progress):
        notes.append(classic.jobs.cancel(_Browser(), "estimate"))
        token.check()

    notes.append(classic.jobs.run("estimate", cancelled, StandInView(), CONTROLS, _Browser())[1])
    assert len(notes) == 6 and all(describes_no_result(note) for note in notes), notes

    path = upload(classic.settings.workdir.parent, "t.png", texture(48, seed=1))
    values = classic.jobs.run(
        "estimate",
        lambda token, progress: estimate.estimate_material(classic, path, 0, token),
        StandInView(),
        CONTROLS,
        _Browser(),
    )
    assert not describes_no_result(values[1])  # the result's note
    assert describes_no_result(classic.jobs.cancel(_Browser(), "estimate"))  # Cancel's answer, not the result's
    assert not describes_no_result(RUNNING_NOTE)
    for start in NO_RESULT_NOTE_STARTS:  # the page's test is the same list
        assert json.dumps(start) in RUNNING_NOTE_JS
