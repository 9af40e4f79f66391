"""forward_dynamics throughput: batches of 1, 100 and 10 000 states against a per-state Python loop.

Target: >= 1e6 states/s per core at batch 10 000 (<= 1 us per state), < 50 us for a
single state. Run: python benchmarks/bench_dynamics.py
"""

from __future__ import annotations

import time

import numpy as np

from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.model.dynamics import forward_dynamics


def random_states(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    q = np.column_stack([rng.uniform(0, 2 * np.pi, n), rng.uniform(-0.3, 0.3, n),
                         rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n)])
    return q, rng.normal(size=(n, 4)), rng.normal(size=(n, 2))


def seconds_per_call(fn, min_time: float = 0.5) -> float:
    """Best of 5 repeats, each looping long enough to last about min_time / 5."""
    fn()
    calls = 1
    while True:
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        elapsed = time.perf_counter() - start
        if elapsed > min_time / 5:
            break
        calls *= 2
    best = elapsed / calls
    for _ in range(4):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def main() -> None:
    params = load_config(DEFAULT_CONFIG).plant_params()
    q, qd, tau = random_states(10_000)
    print("forward_dynamics (generated closed form + unrolled LDL^T), one core")
    print(f"{'batch':>8} {'call':>12} {'per state':>12} {'states/s':>12}")
    per_state = {}
    for n in (1, 100, 10_000):
        if n == 1:
            args = (q[0], qd[0], tau[0])
        else:
            args = (q[:n], qd[:n], tau[:n])
        t = seconds_per_call(lambda: forward_dynamics(*args, params))
        per_state[n] = t / n
        print(f"{n:>8} {t * 1e6:>10.1f}us {t / n * 1e6:>10.3f}us {n / t:>12.3g}")
    n_loop = 1000
    t_loop = seconds_per_call(
        lambda: [forward_dynamics(q[i], qd[i], tau[i], params) for i in range(n_loop)], min_time=1.0
    ) / n_loop
    print(f"per-state Python loop over the same function: {t_loop * 1e6:.2f} us/state")
    print(f"speed-up of batch 10 000 over the loop: {t_loop / per_state[10_000]:.1f}x")
    print(f"targets: batch 10 000 <= 1 us/state -> {'met' if per_state[10_000] <= 1e-6 else 'MISSED'}; "
          f"single state < 50 us -> {'met' if per_state[1] < 50e-6 else 'MISSED'}")


if __name__ == "__main__":
    main()
