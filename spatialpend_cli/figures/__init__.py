"""Figures: one function per figure, tables in, a matplotlib Figure out (Agg backend).

The contract: a figure is data first (plots.Plot: the table it shows and the name of the function
that draws it), so a stage or a command hands tables around and draws only when it writes. paper.py
draws the paper's Figures 3-10, rig.py the rig sweeps', roa.py the region of attraction's,
simulation.py a single run's, identify.py identify's held-out fit; animation.py animates the
mechanism. Importing this package loads no matplotlib.
"""
