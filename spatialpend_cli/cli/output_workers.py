"""Forked workers that make a run's file contents on the other cores while the run computes.

A single `spatialpend simulate` of 10 s simulates in about 0.2 s but spends more than that importing
matplotlib and drawing its two figures. An OutputWorker is forked before the simulation and imports
what it will need at once; with ``copies=n`` that process then forks n - 1 copies of itself, which
share its imports. Each process waits for one job (a picklable function and its arguments, sent
after the simulation) and hands back its result (file contents as text or bytes), so n jobs run side
by side. Only the parent, which holds the run folder's lock, writes files; a job's exception comes
back as a RuntimeError carrying the worker's traceback. Where fork is not available the jobs run in
the calling process, with the same results.
"""

from __future__ import annotations

import importlib
import multiprocessing
import os
import signal
import threading
import traceback
from collections.abc import Callable, Sequence
from typing import Any


class OutputWorker:
    """Forked processes: import ``preload`` now, run one job each later (``submit`` up to ``copies``
    jobs, then ``result`` once per job: their results in the order they were submitted)."""

    def __init__(self, preload: Sequence[str] = (), copies: int = 1):
        self._connections, self._process = [], None
        self._jobs: list[tuple[Callable, tuple]] = []     # where fork is not available: run by result()
        self._submitted = self._answered = 0
        if "fork" in multiprocessing.get_all_start_methods():
            context = multiprocessing.get_context("fork")
            pipes = [context.Pipe() for _ in range(copies)]
            self._connections = [parent for parent, _ in pipes]
            self._process = context.Process(target=_serve, daemon=True,
                                            args=([child for _, child in pipes], self._connections, tuple(preload)))
            self._process.start()
            for _, child in pipes:
                child.close()

    def submit(self, function: Callable, *args: Any) -> None:
        if self._process is None:
            self._jobs.append((function, args))
        else:
            self._connections[self._submitted].send((function, args))
        self._submitted += 1

    def result(self) -> Any:
        index = self._answered
        self._answered += 1
        if self._process is None:
            function, args = self._jobs[index]
            return function(*args)
        try:
            ok, value = self._connections[index].recv()
        except EOFError:
            raise RuntimeError(f"output worker ended without a result (exit code {self._process.exitcode})") from None
        if not ok:
            raise RuntimeError(f"output worker failed:\n{value}")
        return value

    def close(self) -> None:
        """Wait for workers that answered; end those that did not (a run that failed or was interrupted)."""
        if self._process is not None:
            for connection in self._connections:    # a copy waiting for a job, or to send, ends at once
                connection.close()
            if self._answered < self._submitted or not self._submitted:
                self._process.terminate()
            self._process.join()
            self._process = None

    def __enter__(self) -> "OutputWorker":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def _serve(connections: list, parent_ends: list, preload: tuple[str, ...]) -> None:
    if threading.current_thread() is threading.main_thread():   # Ctrl-C is the parent's: it ends the worker
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    for end in parent_ends:        # inherited by the fork: only the parent's copies may keep a pipe open
        end.close()
    for name in preload:
        importlib.import_module(name)
    copies = []
    for index, connection in enumerate(connections[1:], start=1):
        pid = os.fork()
        if pid == 0:               # a copy: its own job, then out without the interpreter's teardown
            for other in connections[:index] + connections[index + 1:]:
                other.close()
            _answer(connection)
            os._exit(0)
        copies.append(pid)
    for connection in connections[1:]:
        connection.close()
    _answer(connections[0])
    for pid in copies:
        os.waitpid(pid, 0)


def _answer(connection) -> None:
    """Receive one job on ``connection`` and send back (True, its result) or (False, its traceback)."""
    try:
        function, args = connection.recv()
    except EOFError:               # the parent closed: no job is coming
        return
    try:
        outcome = (True, function(*args))
    except Exception:
        outcome = (False, traceback.format_exc())
    try:
        connection.send(outcome)
    except OSError:                # the parent stopped waiting (a failed or interrupted run)
        pass
