"""Regions of attraction a controller provably keeps (`spatialpend roa`, docs/roa.md).

The contract: study.run_roa(cfg, spec) returns one RoaResult per controller (plain data; the
tables and the summary lines are study.py's). loop.py is the sampled closed loop whose region is
certified (its state xi and the one-period map F); certify.py the spec, the Lyapunov candidate and
the certified level found by sampling; study.py the check by simulation, the basin map and the
result. Importing this package loads nothing.
"""
