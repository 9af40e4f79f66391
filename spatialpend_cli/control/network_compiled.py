"""The compiled law of NetworkPolicy (control/network.py for the numpy form, the same operations; the contract:
control/base.py, CompiledLaw). Imported by the compiled engine only (numba).

Every network packs into one shape of data (the layers padded into (L, width, width) weights), so one
kernel serves every policy."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from spatialpend_cli.control.base import CompiledLaw
from spatialpend_cli.control.network import ACTIVATIONS
from spatialpend_cli.model.dynamics_compiled import JIT

TANH, RELU = ACTIVATIONS.index("tanh"), ACTIVATIONS.index("relu")


def pack_network(policy) -> tuple:
    layers = policy.layers
    width = max(max(layer.weight.shape) for layer in layers)
    weights, biases = np.zeros((len(layers), width, width)), np.zeros((len(layers), width))
    for i, layer in enumerate(layers):
        n_out, n_in = layer.weight.shape
        weights[i, :n_out, :n_in], biases[i, :n_out] = layer.weight, layer.bias
    shapes = np.array([layer.weight.shape for layer in layers], dtype=np.int64)       # (L, 2): out, in
    codes = np.array([ACTIVATIONS.index(layer.activation) for layer in layers], dtype=np.int64)
    return (weights, biases, shapes, codes, policy.observation_mean, policy.observation_std,
            float(policy.observation_clip), policy.action_low, policy.action_high, policy.action_scale)


@njit(inline="always", **JIT)
def network_output(data, t, y, x, z, out):
    weights, biases, shapes, codes, mean, std, clip, low, high, scale = data
    width = weights.shape[1]
    h, v = np.empty(width), np.empty(width)
    for j in range(8):
        h[j] = min(max((x[j] - mean[j]) / std[j], -clip), clip)
    for layer in range(weights.shape[0]):
        n_out, n_in = shapes[layer, 0], shapes[layer, 1]
        for i in range(n_out):
            acc = 0.0
            for j in range(n_in):
                acc += h[j] * weights[layer, i, j]
            acc += biases[layer, i]
            if codes[layer] == TANH:
                acc = math.tanh(acc)
            elif codes[layer] == RELU:
                acc = max(acc, 0.0)
            v[i] = acc
        for i in range(n_out):
            h[i] = v[i]
    for i in range(2):
        out[i] = scale[i] * min(max(h[i], low[i]), high[i])


NETWORK_LAW = CompiledLaw(pack_network, network_output)
