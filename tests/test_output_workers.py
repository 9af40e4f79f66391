"""Forked output workers: a job's result comes back, its exception as a RuntimeError, and a worker
that never got a job ends with its `with` block; without fork the job runs in the caller."""

from __future__ import annotations

import multiprocessing
import os
import time
from pathlib import Path

import pytest

from spatialpend_cli.cli.output_workers import OutputWorker


def pid_and_total(values):
    return os.getpid(), sum(values)


def echo(values):
    return values


def fails(message):
    raise ValueError(message)


def test_a_job_runs_in_the_worker_and_its_result_comes_back():
    with OutputWorker(["json"]) as worker:
        worker.submit(pid_and_total, list(range(100_000)))
        pid, total = worker.result()
    assert total == sum(range(100_000))
    assert pid != os.getpid()


def test_a_failing_job_raises_here_with_the_worker_s_traceback():
    with OutputWorker() as worker:
        worker.submit(fails, "no figure")
        with pytest.raises(RuntimeError, match="(?s)output worker failed.*ValueError: no figure"):
            worker.result()


def test_a_worker_without_a_job_is_ended_by_its_with_block():
    with OutputWorker(["json"]) as worker:
        process = worker._process
    assert process is not None and not process.is_alive()


def test_a_worker_whose_result_is_never_read_is_ended_too():
    with OutputWorker() as worker:
        worker.submit(echo, list(range(1_000_000)))   # its answer outgrows the pipe's buffer: it waits to send
        process = worker._process
    assert not process.is_alive()


def test_without_fork_the_job_runs_in_the_caller(monkeypatch):
    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    with OutputWorker(["json"]) as worker:
        worker.submit(pid_and_total, [1, 2, 3])
        assert worker.result() == (os.getpid(), 6)


def _ended(pid: int) -> bool:
    """Gone, or a zombie waiting for whoever adopted it to reap it."""
    try:
        os.kill(pid, 0)
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (ProcessLookupError, FileNotFoundError):
        return True


def test_copies_share_the_import_and_run_their_jobs_side_by_side():
    with OutputWorker(["json"], copies=3) as worker:
        for values in ([1], [2, 3], [4, 5, 6]):
            worker.submit(pid_and_total, values)
        results = [worker.result() for _ in range(3)]
    assert [total for _, total in results] == [1, 5, 15]      # in the order submitted
    pids = {pid for pid, _ in results}
    assert len(pids) == 3 and os.getpid() not in pids
    assert all(_ended(pid) for pid in pids)                   # the worker waited for its copies


def test_copies_without_jobs_or_with_unread_results_are_ended():
    with OutputWorker(copies=3) as worker:
        worker.submit(pid_and_total, [1])                     # run by the worker itself, once it has forked
        worker.result()
        worker.submit(echo, list(range(1_000_000)))           # never read: its copy waits to send
        process = worker._process                             # and the third copy never gets a job
        children = Path(f"/proc/{process.pid}/task/{process.pid}/children")
        copies = [int(pid) for pid in children.read_text().split()] if children.exists() else []
    assert not process.is_alive()
    deadline = time.monotonic() + 10
    while not all(_ended(pid) for pid in copies) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert all(_ended(pid) for pid in copies)
