"""Wall time of `spatialpend identify` on 60 s of 1 kHz log (configs/rig_identification.yaml).

Target: under 30 s on the 2-core machine with the command's defaults (regressor fit on the whole
log, output-error refinement on 6 s of it). The baseline of the ratio is the simulation of the same
60 s experiment (compiled engine), measured in the same run. Also prints the fit against the truth.
Run: .venv/bin/python benchmarks/bench_identify.py [--duration 60] [--refine 6]
"""

from __future__ import annotations

import argparse
import time

from spatialpend_cli import sim
from spatialpend_cli.config import SHIPPED_CONFIGS_DIR, load_config
from spatialpend_cli.identify import DEFAULT_PARAMETERS, fit as idf, keys, log as il
from spatialpend_cli.model import regressor as rg

TARGET_S = 30.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--refine", type=float, default=6.0)
    args = parser.parse_args()
    cfg = load_config(SHIPPED_CONFIGS_DIR / "rig_identification.yaml", [f"simulation.duration_s={args.duration}"])
    base = load_config(SHIPPED_CONFIGS_DIR / "rig.yaml").plant_params()
    warm = load_config(SHIPPED_CONFIGS_DIR / "rig_identification.yaml", ["simulation.duration_s=0.1"])
    sim.simulate_configs([warm])                             # compile / load the kernel outside the timings
    start = time.perf_counter()
    result = sim.simulate_configs([cfg])
    simulate_s = time.perf_counter() - start
    log = il.check_log("rig", sim.time_series_columns(result, 0, sim.simulated_plant(cfg), cfg.actuators.time_constant_s))
    names = keys.parameter_names(DEFAULT_PARAMETERS)
    start = time.perf_counter()
    fit = idf.identify([log], base, names, idf.IdentifyOptions(cutoff_hz=12.0, segment_s=0.5, refine_s=args.refine))
    identify_s = time.perf_counter() - start
    truth = rg.physical_values(sim.simulated_plant(cfg))
    print(f"log: {args.duration:g} s at 1 kHz ({log.t.size} samples), status {result.status[0]}")
    print(f"simulate (baseline) {simulate_s:6.2f} s")
    print(f"identify            {identify_s:6.2f} s  ratio {identify_s / simulate_s:5.2f}  target < {TARGET_S:g} s "
          f"({'met' if identify_s < TARGET_S else 'NOT met'})")
    for name, fitted, se in zip(names, fit.fitted, fit.standard_error):
        print(f"  {name:<24} fitted {fitted:<12.6g} true {truth[name]:<12.6g} error {fitted / truth[name] - 1:+7.2%} "
              f"(se {se / truth[name]:.1%}, {(fitted - truth[name]) / se:+.2f} of them)")
    print("held-out RMS / range: " + ", ".join(f"{v:.2%}" for v in fit.heldout_rms_of_range))
    print("flags: " + ("; ".join(fit.flags) or "none"))


if __name__ == "__main__":
    main()
