"""What every tab shares: the settings, the workspace, the model manager, and the job runner.

`JobRunner.run` is the one place where a tab's work meets the UI: it turns bad input, missing models, a
cancellation or an out-of-memory error into a clear message, publishes the material into a fresh result folder
(removed again if anything fails or the job is cancelled, so nothing half-written stays), and releases memory
afterwards. Jobs are tracked by their own id, so Cancel stops the job of its own tab and session.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import gc
import inspect
import itertools
import json
import logging
import shutil
import threading
import time
from collections.abc import Callable
from typing import Any

import gradio as gr
import torch

from chord_pipeline.materials import Material

from .files import InputError, Workspace
from .material_view import MaterialView, publish_material
from .models import ModelManager, ModelUnavailable
from .settings import Settings
from .zerogpu import gpu_job

logger = logging.getLogger(__name__)

ACCELERATOR = "accelerator"  # the one concurrency group of every job that runs a model
# How Cancel names each tab's job.
JOB_NAMES = {
    "estimate": "estimate",
    "text": "text-to-material job",
    "image": "image-to-material job",
    "structure": "structure-to-material job",
    "edit": "edit",
}


class Cancelled(Exception):
    """The user pressed Cancel."""


class CancelToken:
    """Set by the Cancel button; checked between pipeline steps."""

    def __init__(self) -> None:
        self._event = threading.Event()

    def cancel(self) -> None:
        self._event.set()

    @property
    def cancelled(self) -> bool:
        return self._event.is_set()

    def check(self) -> None:
        if self.cancelled:
            raise Cancelled()

    def chain_callback(self) -> Callable[..., dict]:
        """A `callback_on_step_end` for the Chord chain: once cancelled, the running estimate stops after its current
        step (it raises `Cancelled`, which stops this call only, not another job's on the same pipeline)."""

        def callback(pipeline: Any, step: int, target: str, callback_kwargs: dict) -> dict:
            self.check()
            return callback_kwargs

        return callback

    def diffusers_callback(self) -> Callable[..., dict]:
        """A `callback_on_step_end` that stops a diffusers pipeline's loop once cancelled."""

        def callback(pipeline: Any, step: int, timestep: Any, callback_kwargs: dict) -> dict:
            if self.cancelled:
                pipeline._interrupt = True
            return callback_kwargs

        return callback


# A tab's work: (token, progress) -> (material, note, texture it was estimated from as [3, H, W] or [1, 3, H, W]).
Work = Callable[[CancelToken, "gr.Progress"], tuple[Material, str, torch.Tensor]]


@dataclasses.dataclass
class _Job:
    """A running job: its own id, the browser session and tab that started it, and its cancellation token."""

    id: int
    session: str
    kind: str
    token: CancelToken
    started: float = dataclasses.field(default_factory=time.monotonic)


ERROR_TOAST_SECONDS = 15  # error messages close by themselves after this long
# A Cancel this soon after a tab's job returned its result came too late for it: the result is on its way or shown.
RECENT_RESULT_SECONDS = 30.0
# The titles of a failed run's message (`_failure_message`).
FAILURE_TITLES = ("Please check the input", "Model not available", "Out of memory", "Error")
# How the notes that describe no result begin: a cancel's, a failure's, Cancel with nothing running.
NO_RESULT_NOTE_STARTS = (
    "**Cancelled",
    "**The last run failed",
    "The job had already finished",
    *(f"**{title}.**" for title in FAILURE_TITLES),
)
# Replaces such a note when Run is pressed again, where it would read as the new run's (a result's own note stays
# until the new one).
RUNNING_NOTE = "*Running... this tab's earlier result, if any, stays below until this run's result replaces it.*"
RUNNING_NOTE_JS = (
    f"(note) => {json.dumps(NO_RESULT_NOTE_STARTS)}.some((start) => (note || '').startsWith(start)) "
    f"? {json.dumps(RUNNING_NOTE)} : note"
)
FAILED_NOTE = (
    "**The last run failed** (the message said why). Nothing was saved; this tab's earlier result, if any, "
    "stays below."
)


def describes_no_result(note: str) -> bool:
    """Whether `note` is a cancel's or a failure's message (what `RUNNING_NOTE_JS` replaces in the page)."""
    return note.startswith(NO_RESULT_NOTE_STARTS)


class JobRunner:
    """Runs tab jobs, each tracked by its own id with its own cancellation token: a session may run jobs in several
    tabs at once, and a tab's Cancel stops that tab's job of that session only."""

    def __init__(self, workspace: Workspace):
        self.workspace = workspace
        self._jobs: dict[int, _Job] = {}
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._last_notes: dict[tuple[str, str], str] = {}  # (session, kind) -> what its last cancel or failure said
        self._finished: dict[tuple[str, str], float] = {}  # (session, kind) -> when its last result was returned

    @staticmethod
    def _session(request: gr.Request | None) -> str:
        return getattr(request, "session_hash", None) or "default"

    def running(self, request: gr.Request | None = None, kind: str | None = None) -> list[_Job]:
        """The jobs of the request's session (of tab `kind`, or all), oldest first."""
        session = self._session(request)
        with self._lock:
            return [job for job in self._jobs.values() if job.session == session and kind in (None, job.kind)]

    def cancel(self, request: gr.Request | None = None, kind: str | None = None) -> str:
        """Stops the session's running job of tab `kind` (every one of the session's jobs when `kind` is None), and
        says which job it was."""
        jobs = self.running(request, kind)
        if not jobs:
            with self._lock:
                finished = self._finished.get((self._session(request), kind))
            if finished is not None and time.monotonic() - finished < RECENT_RESULT_SECONDS:
                return "The job had already finished when Cancel was pressed: its result is shown, nothing stopped."
            return (
                "The job had already finished, or had not started: nothing was running in this tab (a run still "
                "waiting for its turn is taken off the queue)."
            )
        for job in jobs:
            job.token.cancel()
        job = jobs[-1]
        seconds = time.monotonic() - job.started
        message = (
            f"**Cancelled** the {JOB_NAMES.get(job.kind, job.kind)} after {seconds:.0f} s; nothing was saved "
            "(this tab's earlier result, if any, stays below). Change the settings and run again."
        )
        for stopped in jobs:
            self._record(stopped, message)
        return message

    def _record(self, job: _Job, note: str) -> None:
        with self._lock:
            self._last_notes[(job.session, job.kind)] = note

    def note_after_failure(self, request: gr.Request | None, kind: str) -> str:
        """The note a tab shows when its event ends without a result (Gradio reports a cancelled event as failed):
        what Cancel said, or the failure's message, of the session's last such job of tab `kind`."""
        with self._lock:
            return self._last_notes.pop((self._session(request), kind), FAILED_NOTE)

    def run(
        self,
        kind: str,
        work: Work,
        view: MaterialView,
        controls: tuple[Any, ...],
        request: gr.Request | None,
        progress: gr.Progress | None = None,
    ) -> list[Any]:
        """Runs `work(token, progress) -> (material, note, texture)` and returns the values of `view.outputs`. A job
        that fails or is cancelled leaves no result folder behind."""
        job = _Job(next(self._ids), self._session(request), kind, CancelToken())
        token = job.token
        with self._lock:
            self._jobs[job.id] = job
            self._last_notes.pop((job.session, kind), None)
        folder = None
        try:
            material, note, texture = work(token, progress)
            token.check()
            progress_step(progress, 0.8, "Saving the maps")
            folder = self.workspace.new_result(kind)
            publish_material(material, folder, note, texture)
            progress_step(progress, 0.9, "Rendering the previews and the exports")
            values = view.show(folder, *controls, material=material)
            token.check()
            folder = None  # published: kept
            with self._lock:
                now = time.monotonic()
                # Only a recent result changes what Cancel says: older ones are dropped, so the table stays small.
                self._finished = {key: t for key, t in self._finished.items() if now - t < RECENT_RESULT_SECONDS}
                self._finished[(job.session, kind)] = now
            return values
        except Cancelled:
            message = "**Cancelled.** The job was stopped; nothing was saved."
            return _note_only(view, message)
        except Exception as err:
            title, message = _failure_message(kind, err)
            if not _from_browser(request):  # a script (gradio_client, MCP) gets an error it can catch
                raise gr.Error(message, title=title, duration=ERROR_TOAST_SECONDS, print_exception=False) from None
            # A browser keeps the earlier result on screen, the message beside it (no error on every output).
            gr.Warning(message, title=title, duration=ERROR_TOAST_SECONDS)
            note = f"**{title}.** {message} Nothing was saved; this tab's earlier result, if any, stays below."
            self._record(job, note)
            return _note_only(view, note)
        finally:
            if folder is not None:  # failed or cancelled after the folder was made: nothing half-written stays
                shutil.rmtree(folder, ignore_errors=True)
            with self._lock:
                self._jobs.pop(job.id, None)
            release_memory()


def _failure_message(kind: str, err: Exception) -> tuple[str, str]:
    """The title and message that tell a person why a job failed."""
    check_input, unavailable, out_of_memory, error = FAILURE_TITLES
    if isinstance(err, InputError):
        return check_input, str(err)
    if isinstance(err, ModelUnavailable):
        return unavailable, str(err)
    if isinstance(err, torch.cuda.OutOfMemoryError):  # torch.OutOfMemoryError from torch 2.5 on
        return out_of_memory, (
            "The accelerator ran out of memory. Lower the resolution (or the number of steps) and try again."
        )
    logger.error("%s job failed", kind, exc_info=err)
    return error, f"The job failed: {type(err).__name__}: {err}"


def _from_browser(request: gr.Request | None) -> bool:
    """Whether the request comes from the app's page (not `gradio_client` or MCP, which mark their requests, nor a
    direct call without a request)."""
    headers = getattr(request, "headers", None)
    return headers is not None and headers.get("x-gradio-user") not in ("api", "mcp")


def _note_only(view: MaterialView, note: str) -> list[Any]:
    """The view's outputs with only the note changed: the earlier result stays on screen."""
    return [gr.skip(), note, *[gr.skip()] * (len(view.outputs) - 2)]


def _malloc_trim() -> Callable[[], Any] | None:
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
    except (OSError, AttributeError):  # not glibc (macOS, Windows, musl)
        return None


_MALLOC_TRIM = _malloc_trim()


def release_memory() -> None:
    """After a job: collect garbage, give the accelerator's cached blocks back, and (glibc) return freed heap pages
    to the system, so a server's memory goes back down after a burst of requests handled on many threads."""
    gc.collect()
    if torch.cuda.is_available():
        torch.cuda.empty_cache()
    if _MALLOC_TRIM is not None:
        _MALLOC_TRIM(0)


@dataclasses.dataclass
class AppContext:
    """The objects shared by every tab of one app."""

    settings: Settings
    workspace: Workspace
    models: ModelManager
    jobs: JobRunner

    @classmethod
    def create(cls, settings: Settings | None = None, models: ModelManager | None = None, **workspace_kwargs):
        settings = settings or Settings.from_env()
        workspace = Workspace(settings, **workspace_kwargs)
        return cls(settings, workspace, models or ModelManager(settings), JobRunner(workspace))


VIEW_CONTROL_NAMES = ("azimuth", "elevation", "light", "shape", "profile", "bits")


def connect_job(
    context: AppContext,
    kind: str,
    work: Callable[..., tuple[Material, str, torch.Tensor]],
    inputs: dict[str, gr.components.Component],
    view: MaterialView,
    run: gr.Button,
    cancel: gr.Button,
    api_name: str,
) -> Any:
    """Wires a tab's Run and Cancel buttons: Run calls `work(context, *input values, token, progress)` through
    `JobRunner.run` in the accelerator's concurrency group, and fills the material view; Cancel stops it and says
    what it stopped, and that stays after the stopped run ends; a failed run keeps the earlier result on screen with
    its message in the note. On ZeroGPU, `work` runs under `spaces.GPU`.

    The handler's signature names the inputs (`inputs` keys, then the view's controls), so the API page and
    `gradio_client` show them by name; Gradio passes the request and the progress tracker after them, by position.
    """
    names = (*inputs, *VIEW_CONTROL_NAMES)
    gpu_work = gpu_job(work)

    def handler(*values: Any) -> list[Any]:
        own, controls = values[: len(inputs)], values[len(inputs) : len(names)]
        request, progress = values[len(names) :]
        return context.jobs.run(
            kind,
            lambda token, progress: gpu_work(context, *own, token, progress),
            view,
            controls,
            request,
            progress,
        )

    parameter = inspect.Parameter
    handler.__annotations__ = {"request": gr.Request}  # Gradio finds the request by the annotation
    handler.__signature__ = inspect.Signature(
        [parameter(name, parameter.POSITIONAL_OR_KEYWORD) for name in names]
        + [
            parameter("request", parameter.POSITIONAL_OR_KEYWORD, default=None, annotation=gr.Request),
            parameter("progress", parameter.POSITIONAL_OR_KEYWORD, default=gr.Progress(track_tqdm=True)),
        ]
    )
    event = run.click(
        handler,
        [*inputs.values(), *view.controls()],
        view.outputs,
        api_name=api_name,
        concurrency_id=ACCELERATOR,
        concurrency_limit=context.settings.concurrency,
        # The progress shows over the pictures; the note keeps the last run's words readable until the new ones.
        show_progress_on=[view.texture, view.maps, view.tiled, view.relit],
    )

    def after_failure(request: gr.Request) -> str:
        return context.jobs.note_after_failure(request, kind)

    event.failure(after_failure, None, view.note, api_visibility="private", queue=False)

    # In the page, at the click (a server round trip could land after a Cancel's message and hide it).
    run.click(None, view.note, view.note, js=RUNNING_NOTE_JS, api_visibility="private", queue=False)

    def cancel_job(request: gr.Request) -> str:
        return context.jobs.cancel(request, kind)

    cancel.click(cancel_job, None, view.note, cancels=[event], api_visibility="private", queue=False)
    view.after_result(event)
    return event


def progress_step(progress: gr.Progress | None, fraction: float, message: str) -> None:
    if progress is not None:
        progress(fraction, desc=message)
