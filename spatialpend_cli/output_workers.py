"""Forked workers that make a run's file contents on the other cores while the run computes.

A single `spatialpend simulate` of 10 s simulates in about 0.2 s but spends about a second
importing pandas and matplotlib and turning its columns into a CSV and two PNGs. An OutputWorker
is forked before the simulation, imports what it will need at once, then waits for one job
(a picklable function and its arguments, sent after the simulation) and hands back its result
(file contents as text or bytes). Only the parent, which holds the run folder's lock, writes
files; a job's exception comes back as a RuntimeError carrying the worker's traceback. Where fork
is not available a worker runs its job in the calling process, with the same result.
"""

from __future__ import annotations

import importlib
import multiprocessing
import signal
import threading
import traceback
from collections.abc import Callable, Sequence
from typing import Any


class OutputWorker:
    """One forked process: imports ``preload`` now, runs one job later (``submit``, then ``result``)."""

    def __init__(self, preload: Sequence[str] = ()):
        self._connection = self._process = None
        self._job: tuple[Callable, tuple] | None = None
        self._answered = False     # the worker sent its result: it ends by itself
        if "fork" in multiprocessing.get_all_start_methods():
            context = multiprocessing.get_context("fork")
            self._connection, child = context.Pipe()
            self._process = context.Process(target=_serve, args=(child, tuple(preload)), daemon=True)
            self._process.start()
            child.close()

    def submit(self, function: Callable, *args: Any) -> None:
        if self._connection is None:
            self._job = (function, args)
        else:
            self._connection.send((function, args))

    def result(self) -> Any:
        if self._connection is None:
            function, args = self._job
            return function(*args)
        try:
            ok, value = self._connection.recv()
            self._answered = True
        except EOFError:
            raise RuntimeError(f"output worker ended without a result (exit code {self._process.exitcode})") from None
        if not ok:
            raise RuntimeError(f"output worker failed:\n{value}")
        return value

    def close(self) -> None:
        """Wait for a worker that answered; end one that did not (a run that failed or was interrupted)."""
        if self._process is not None:
            if not self._answered:
                self._process.terminate()
            self._process.join()
            self._connection.close()
            self._process = None

    def __enter__(self) -> "OutputWorker":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def _serve(connection, preload: tuple[str, ...]) -> None:
    if threading.current_thread() is threading.main_thread():   # Ctrl-C is the parent's: it ends the worker
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in preload:
        importlib.import_module(name)
    function, args = connection.recv()
    try:
        outcome = (True, function(*args))
    except Exception:
        outcome = (False, traceback.format_exc())
    connection.send(outcome)
