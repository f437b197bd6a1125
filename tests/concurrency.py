"""Running test jobs on threads at the same time (requests that must not disturb each other)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


def run_at_once(jobs: dict[str, Callable[[], Any]], timeout: float = 120.0) -> tuple[dict[str, Any], dict[str, str]]:
    """Starts one thread per job, releases them together (a barrier) and waits for all; returns the results by
    job name and the exceptions raised, as `{name: "ExceptionType: message"}`."""
    start = threading.Barrier(len(jobs))
    results: dict[str, Any] = {}
    errors: dict[str, str] = {}

    def run(name: str) -> None:
        try:
            start.wait(timeout)
            results[name] = jobs[name]()
        except BaseException as error:  # reported to the caller
            errors[name] = f"{type(error).__name__}: {error}"

    threads = [threading.Thread(target=run, args=(name,)) for name in jobs]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout)
    assert not any(thread.is_alive() for thread in threads), f"a job ran past {timeout} s"
    return results, errors
