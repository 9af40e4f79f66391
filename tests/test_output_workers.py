"""Forked output workers: a job's result comes back, its exception as a RuntimeError, and a worker
that never got a job ends with its `with` block; without fork the job runs in the caller."""

from __future__ import annotations

import multiprocessing
import os

import pytest

from spatialpend_cli.output_workers import OutputWorker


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


def test_copies_share_the_import_and_run_their_jobs_side_by_side():
    with OutputWorker(["json"], copies=3) as worker:
        for values in ([1], [2, 3], [4, 5, 6]):
            worker.submit(pid_and_total, values)
        results = [worker.result() for _ in range(3)]
    assert [total for _, total in results] == [1, 5, 15]      # in the order submitted
    assert len({pid for pid, _ in results} | {os.getpid()}) == 4


def test_copies_without_jobs_or_with_unread_results_are_ended():
    with OutputWorker(copies=2) as worker:
        worker.submit(echo, list(range(1_000_000)))
        process = worker._process
    assert not process.is_alive()
    assert not multiprocessing.active_children()
