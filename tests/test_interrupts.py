"""Signals and what a run writes: Ctrl-C and SIGTERM stop a long compiled run within a second and
leave nothing half-made, kernel calls cut short change no result, an interrupted report keeps its
stages, summary.json is strict JSON, and a notebook's matplotlib backend falls back to Agg.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hostile import TINY_RUN, leftovers, spatialpend


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
def test_a_long_compiled_run_stops_within_a_second_of_the_signal(results_dir, signal_name):
    import signal

    writer = spatialpend(results_dir, "simulate", "--duration", "3000", "--set", "simulation.record_interval_s=0.1",
                         "--out", "long")                 # 3e7 RK4 steps: some 25 s in the compiled kernel
    estimate = writer.stderr.readline()                   # printed as the run starts
    assert estimate.startswith("estimate: 3e+07 run-steps"), estimate + writer.communicate()[1]
    time.sleep(1.5)
    assert writer.poll() is None
    sent = time.perf_counter()
    writer.send_signal(getattr(signal, signal_name))
    writer.wait(timeout=30)
    assert time.perf_counter() - sent < 1.0
    assert writer.returncode == 130
    assert leftovers(results_dir) == []                   # not resumable: no .partial, no lock


@pytest.mark.parametrize("controller", ["lqg", "sosmc"])
def test_kernel_calls_cut_short_for_ctrl_c_change_no_result(monkeypatch, controller):
    """Runs carried from call to call of a few control periods equal runs in one call, bit for bit (on a
    rig: delay, quantisation, lag; with noise, a tilt and an impulse)."""
    import numpy as np

    from spatialpend_cli import sim
    from spatialpend_cli.sim import compiled_engine
    from spatialpend_cli.config import RIG_CONFIG, load_config, with_overrides

    cfg = with_overrides(load_config(RIG_CONFIG), [f"simulation.controller={controller}", "simulation.duration_s=1",
                                                   "disturbance.noise_tau2_Nm=0.05", "disturbance.alpha0_deg=3",
                                                   "disturbance.impulse_mNm=50"], "test")
    results = []
    for budget in (2**40, 2**10):
        monkeypatch.setattr(compiled_engine, "RUN_STEPS_PER_CALL", budget)
        results.append(sim.simulate_configs([cfg, cfg], record=True))
    whole, cut = results
    assert list(whole.status) == list(cut.status)
    for name in ("x", "u", "end_time", "max_abs_alpha", "settling_time", "rms_tau2"):
        assert np.array_equal(getattr(whole, name), getattr(cut, name), equal_nan=True), name


def test_an_interrupted_report_keeps_its_stages_and_says_so(results_dir):
    import signal

    writer = spatialpend(results_dir, "report", "--quick", "--workers", "1", "--out", "rep")
    deadline = time.monotonic() + 120
    while not list((results_dir / ".rep.partial" / ".cache").glob("*.json")):   # a stage has finished
        assert writer.poll() is None and time.monotonic() < deadline, writer.communicate()
        time.sleep(0.1)
    writer.send_signal(signal.SIGTERM)
    _, err = writer.communicate(timeout=30)
    assert writer.returncode == 130
    assert err.strip().splitlines()[-1] == "interrupted: finished stages are kept; the same command again continues the report"
    assert leftovers(results_dir) == [".rep.partial"] and list((results_dir / ".rep.partial" / ".cache").glob("*.json"))


def test_summary_json_is_strict_json(run_cli, results_dir):
    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    assert run_cli("simulate", *TINY_RUN, "--alpha0", "2", "--out", "u").exit_code == 0   # never settles in 10 ms
    summary = json.loads((results_dir / "u" / "summary.json").read_text(), parse_constant=refuse)
    assert summary["status"] == "unsettled" and summary["settling_time_s"] is None


def test_a_jupyter_backend_falls_back_to_agg(results_dir):
    command = [str(Path(sys.executable).parent / "spatialpend"), "simulate", *TINY_RUN, "--out", "m",
               "--set", f"output.results_dir={results_dir}"]
    env = dict(os.environ, MPLBACKEND="module://matplotlib_inline.backend_inline")
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (results_dir / "m" / "angles.png").read_bytes().startswith(b"\x89PNG")


FINISHED_ALONE = """
import multiprocessing, threading, time
from spatialpend_cli.cli.shell import finished_alone

seen = [finished_alone()]
child = multiprocessing.get_context("fork").Process(target=time.sleep, args=(30,))
child.start()
seen.append(finished_alone())
child.terminate(); child.join()
seen.append(finished_alone())
release = threading.Event()
waiter = threading.Thread(target=release.wait)
waiter.start()
seen.append(finished_alone())
release.set(); waiter.join()
print(seen)
"""


def test_a_finished_command_skips_the_teardown_only_with_nothing_left_to_wait_for(results_dir):
    """The console command leaves without the interpreter's teardown when no child process and no
    non-daemon thread is left (finished_alone); what it printed and wrote is all there."""
    probe = subprocess.run([sys.executable, "-c", FINISHED_ALONE], capture_output=True, text=True, timeout=60)
    assert probe.stdout.split() == ["[True,", "False,", "True,", "False]"], probe.stderr
    writer = spatialpend(results_dir, "simulate", *TINY_RUN, "--out", "quick")
    out, err = writer.communicate(timeout=120)
    assert writer.returncode == 0, err
    assert out.rstrip().endswith(f"wrote {results_dir / 'quick'}")
    assert (results_dir / "quick" / "summary.json").is_file() and leftovers(results_dir) == ["quick"]
