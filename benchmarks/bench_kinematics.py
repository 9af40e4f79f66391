"""Benchmark of the section 2 numerics: full-grid kinematics + LCI, one eq 5 fitness, a default GA run.

Targets: one fitness over the full 360 x 601 grid < 50 ms on one core, a default `synth`
< 30 s on the 2-core machine. The baseline is a naive per-point Python loop (math module, same
closed form), timed on a random subsample of the grid and extrapolated to the full grid.
Run: .venv/bin/python benchmarks/bench_kinematics.py
"""

from __future__ import annotations

import math
import time

import numpy as np

from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.model.kinematics import workspace_map
from spatialpend_cli.report.mechanism_stages import synth_tables
from spatialpend_cli.model.synthesis import fitness_terms

SUBSAMPLE = 3000


def best_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def naive_point(theta2: float, s5: float, L1: float, L2: float, L3: float, L4: float, branch: int,
                closed_form_lci: bool = False):
    """Pivot and LCI of one input, plain Python: the same closed form as kinematics.closure_unit_vectors.

    The LCI is 1/cond(J) by numpy's SVD (the textbook way) or, with `closed_form_lci`, the 2x2
    formula of kinematics._lci_2x2 in plain floats (the fastest a per-point loop can be).
    """
    c2, s2 = math.cos(theta2), math.sin(theta2)
    dx, dy = -(L1 + L2 * c2), s5 - L2 * s2
    dist2 = dx * dx + dy * dy
    p = (L3 * L3 - L4 * L4 + dist2) / (2 * dist2)
    q2 = L3 * L3 / dist2 - p * p
    if q2 <= 0:
        return None
    sq = -branch * math.sqrt(q2)
    cbx, cby = p * dx - sq * dy, p * dy + sq * dx
    c3, s3, c4, s4 = cbx / L3, cby / L3, (cbx - dx) / L4, (cby - dy) / L4
    sin34 = s3 * c4 - c3 * s4
    a3 = -s4 / (L3 * sin34)
    b3 = -L2 * (s2 * c4 - c2 * s4) / (L3 * sin34)
    j11, j12 = -L2 * s2 - 0.5 * L3 * s3 * b3, -0.5 * L3 * s3 * a3
    j21, j22 = L2 * c2 + 0.5 * L3 * c3 * b3, 0.5 * L3 * c3 * a3
    x, y = L1 + L2 * c2 + 0.5 * L3 * c3, L2 * s2 + 0.5 * L3 * s3
    if closed_form_lci:
        det = abs(j11 * j22 - j12 * j21)
        frob2 = j11 * j11 + j12 * j12 + j21 * j21 + j22 * j22
        return x, y, 2 * det / (frob2 + math.sqrt(max(frob2 * frob2 - 4 * det * det, 0.0)))
    return x, y, 1.0 / np.linalg.cond(np.array([[j11, j12], [j21, j22]]), 2)


def main() -> None:
    cfg = load_config(DEFAULT_CONFIG)
    grid, links, branch = cfg.input_grid(), cfg.link_lengths(), cfg.branch()
    n_points = grid.theta2.size * grid.s5.size
    w = cfg.workspace

    t_map = best_time(lambda: workspace_map(grid, links, branch, w.near_singular_lci, w.near_singular_loop_sin), 5)
    print(f"full-grid kinematics + LCI ({grid.shape[0]} x {grid.shape[1]} = {n_points} points): "
          f"{1e3 * t_map:.1f} ms, {n_points / t_map / 1e6:.2f} M points/s")

    spec = cfg.fitness_spec()
    paper = np.array([links.L1, links.L2, links.L3, links.L4])
    t_fit = best_time(lambda: fitness_terms(paper, spec), 10)
    print(f"one eq 5 fitness over {spec.grid.theta2.size * spec.grid.s5.size} points: {1e3 * t_fit:.1f} ms "
          f"(target < 50 ms)")
    population = np.random.default_rng(0).uniform(0.8, 1.2, (32, 4)) * paper
    t_pop = best_time(lambda: fitness_terms(population, spec), 2)
    print(f"a population of 32 in one call: {1e3 * t_pop:.0f} ms ({1e3 * t_pop / 32:.1f} ms per design)")

    theta2_mesh, s5_mesh = grid.mesh()
    picks = np.random.default_rng(1).choice(n_points, SUBSAMPLE, replace=False)
    theta2_sub, s5_sub = theta2_mesh.ravel()[picks].tolist(), s5_mesh.ravel()[picks].tolist()
    lengths = (links.L1, links.L2, links.L3, links.L4)
    for closed_form, label in [(False, "LCI by np.linalg.cond"), (True, "LCI by the 2x2 closed form")]:
        start = time.perf_counter()
        for theta2, s5 in zip(theta2_sub, s5_sub):
            naive_point(theta2, s5, *lengths, branch, closed_form)
        t_naive = (time.perf_counter() - start) / SUBSAMPLE * n_points
        print(f"naive per-point Python loop ({label}; {SUBSAMPLE} random grid points timed, extrapolated to "
              f"the full grid): {t_naive:.2f} s ({n_points / t_naive / 1e3:.0f} k points/s); "
              f"vectorised grid map is {t_naive / t_map:.0f}x faster")

    ticks = []
    start = time.perf_counter()
    result = synth_tables(cfg, progress=ticks.append)
    t_ga = time.perf_counter() - start
    s = cfg.synthesis
    print(f"default synth (population {s.population}, {s.generations} generations, "
          f"{result.summary['distinct_designs_evaluated']} distinct designs on the full grid): {t_ga:.1f} s "
          f"(target < 30 s); best f = {result.summary['best']['fitness']:.6g}")


if __name__ == "__main__":
    main()
