# A search space for `spatialpend tune --space` (docs/tune.md): the LQR's input weights and rho alone, in
# place of its registry space (every diagonal weight). Each parameter: a real key of the tuned controller's
# section (`[i]` for a list entry), its range in the key's unit, log or linear scale.
lqr.input_weight_scales[0]: {low: 0.1, high: 10, log: true}   # R's tau2 entry, times this
lqr.input_weight_scales[1]: {low: 0.1, high: 10, log: true}   # R's f5 entry
lqr.rho: {low: 0.1, high: 10, log: true}                       # Q's rate weights (NOTES item 3)
