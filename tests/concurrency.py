"""Test work side by side: jobs on threads released together (requests that must not disturb each other), and local
ports for processes (a free one to listen on, a closed one that refuses at once)."""

from __future__ import annotations

import socket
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


def free_port() -> int:
    """A local TCP port nothing listens on now (bound, read, closed), for a server or launcher to take."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def closed_port_url() -> str:
    """The URL of a local port nothing listens on: connecting to it is refused at once (a hub behind a firewall)."""
    return f"http://127.0.0.1:{free_port()}"
