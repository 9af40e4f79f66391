"""Wall time of `spatialpend roa` with the shipped spec (the report's N and M), per controller and phase.

For each built-in controller: the candidate (the loop's Jacobian and P), rho* from the spec's N
shell samples (with the local search), the check by simulation of its M states and the basin map,
then the whole of it (roa.study.run_roa on the three, as the command runs it; target: under 60 s
on 2 cores). The baseline ratio: the phases against one plain batch of the same M runs on the
compiled engine from rest (what a sweep would spend on them), measured in the same run. And the
one-period map F of a batch of shell samples on the compiled engine (what rho* runs on) against the
numpy reference step, in the same run.

    python benchmarks/bench_roa.py [--samples N] [--config PATH] [--set KEY=VALUE ...]
"""
from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from spatialpend_cli import sim
from spatialpend_cli.sim import compiled_engine
from spatialpend_cli.config import DEFAULT_CONFIG, DEFAULT_ROA_SPEC, load_config
from spatialpend_cli.roa import certify as roa, loop as roa_loop, study as roa_study

REPEATS = 20                       # F timed this many times, the fastest kept


def _timed(function, *args):
    start = time.perf_counter()
    value = function(*args)
    return value, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=None, help="N (default: the shipped spec's)")
    parser.add_argument("--config", default=DEFAULT_CONFIG, help="the config (default: the shipped default.yaml)")
    parser.add_argument("--set", action="append", default=[], help="KEY=VALUE on the config (repeatable)")
    args = parser.parse_args()
    spec = roa.load_roa_spec(DEFAULT_ROA_SPEC, {} if args.samples is None else {"samples": args.samples})
    cfg = load_config(args.config, args.set)
    compiled_engine.load_kernel()
    print(f"spatialpend roa, shipped spec: N = {spec.samples} samples, M = {spec.check_states} states, "
          f"{spec.basin.points_per_axis}^2 map points, {spec.duration_s:g} s runs, {compiled_engine.threads()} engine threads")
    print(f"{'controller':>10} {'candidate':>10} {'rho*':>10} {'check':>10} {'map':>10} {'total':>10} {'M from rest':>12}"
          f" {'F numpy / compiled':>19}")
    for name in spec.controllers:
        rng = np.random.default_rng(0)
        loop = roa_loop.sampled_loop(name, cfg)
        candidate, t_candidate = _timed(roa.lyapunov_candidate, loop, roa.design_candidate(loop))
        level, t_level = _timed(roa.certified_level, loop, candidate.P, spec.samples, rng, spec.confidence, spec.next_level)
        _, t_check = _timed(roa_study.check_by_simulation, loop, candidate.P, level.rho, spec.check_states, rng,
                            spec.duration_s, spec.record_interval_s)
        _, t_map = _timed(roa_study.basin_map, loop, candidate.P, spec.basin, spec.duration_s)
        x0 = np.tile(loop.x_eq, (spec.check_states, 1))
        plain = loop.plan(x0, roa_study.run_settings(loop, spec.duration_s, spec.duration_s))
        _, t_plain = _timed(sim.simulate, plain, loop.engine, False)
        total = t_candidate + t_level + t_check + t_map
        states = roa.uniform_in_ellipsoid(candidate.P, level.rho, roa.BATCH, rng)
        on_numpy = replace(loop, compiled=False)
        t_numpy = min(_timed(on_numpy.step, states)[1] for _ in range(REPEATS))
        t_compiled = min(_timed(loop.step, states)[1] for _ in range(REPEATS))
        print(f"{name:>10} {t_candidate:>9.2f}s {t_level:>9.2f}s {t_check:>9.2f}s {t_map:>9.2f}s {total:>9.2f}s "
              f"{t_plain:>11.2f}s {t_numpy / t_compiled:>18.1f}x   (total / M from rest: {total / t_plain:.1f}; F of "
              f"{roa.BATCH} states: {1e3 * t_numpy:.1f} ms numpy, {1e3 * t_compiled:.1f} ms compiled)")
    _, t_all = _timed(roa_study.run_roa, cfg, spec)
    print(f"the whole command's computation for {', '.join(spec.controllers)}: {t_all:.1f} s (target: under 60 s on 2 cores)")


if __name__ == "__main__":
    main()
