"""A policy given as weights: a small multilayer perceptron (or a linear map, one layer) from what a
full-state law sees to the command, on both engines like the designed laws (its compiled law:
control/network_compiled.py), so the scorecard, the sweeps and `roa` run a trained policy at their speed.

At each control instant the policy sees x (n, 8), the measured positions and the rates of
sensors.velocity_source (dynamics.STATE_NAMES order, SI: what the Gymnasium env observes), and

    h_0 = clip((x - mean) / std, -clip, clip)                  # observation normalisation
    h_l = activation_l(W_l h_l-1 + b_l),  l = 1 .. L            # activations of ACTIVATIONS
    u   = scale * clip(h_L, low, high)                         # (2,) N m and N

(an SB3 policy trained on the env's balance task through VecNormalize: mean, std = sqrt(var +
epsilon) and clip of its observation statistics, tanh hidden layers, an identity last layer, the
action space's [-1, 1] and the task's action bounds as scale; envs/sb3.py exports one). Both forms
sum each product in input order and take tanh from the C library, so the engines agree. A policy module (a file that
`--controller path/to/file.py:Class` takes) holds the weights and a subclass whose from_config
builds it: policy_module_text writes one.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from spatialpend_cli.control.base import StatelessController
from spatialpend_cli.model import dynamics

ACTIVATIONS = ("identity", "tanh", "relu")    # their codes in the compiled law: the index
MAX_WIDTH = 1024                              # units of a layer: a policy for this plant, not a vision model


@dataclass(frozen=True)
class Layer:
    """One affine layer and its activation: weight (out, in), bias (out,)."""

    weight: np.ndarray
    bias: np.ndarray
    activation: str


def _array(name: str, value, shape: tuple | None = None) -> np.ndarray:
    array = np.array(value, dtype=float)
    if shape is not None and array.shape != shape:
        raise ValueError(f"network policy: {name} has shape {array.shape}, expected {shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"network policy: {name} is not finite")
    return array


class NetworkPolicy(StatelessController):
    """u = scale * clip(network(normalised x), low, high) (module docstring); the arguments are checked
    (ValueError naming the part) and kept as float64 arrays."""

    name = "network_policy"
    compiled_law = "spatialpend_cli.control.network_compiled:NETWORK_LAW"   # control/base.py

    def __init__(self, layers: Sequence[Layer | Mapping], observation_mean=None, observation_std=None,
                 observation_clip: float = math.inf, action_low=-math.inf, action_high=math.inf, action_scale=1.0,
                 name: str | None = None):
        if not layers:
            raise ValueError("network policy: no layers")
        self.layers = []
        width = dynamics.N_X
        for i, layer in enumerate(layers):
            layer = layer if isinstance(layer, Layer) else Layer(**layer)
            weight = _array(f"layer {i} weight", layer.weight)
            if weight.ndim != 2 or weight.shape[1] != width or not 1 <= weight.shape[0] <= MAX_WIDTH:
                raise ValueError(f"network policy: layer {i} weight has shape {weight.shape}, expected (1 to "
                                 f"{MAX_WIDTH}, {width})")
            if layer.activation not in ACTIVATIONS:
                raise ValueError(f"network policy: layer {i} activation {layer.activation!r} (one of "
                                 f"{', '.join(ACTIVATIONS)})")
            self.layers.append(Layer(weight, _array(f"layer {i} bias", layer.bias, (weight.shape[0],)),
                                     layer.activation))
            width = weight.shape[0]
        if width != dynamics.N_U:
            raise ValueError(f"network policy: the last layer gives {width} values, expected {dynamics.N_U} (tau2, f5)")
        n = dynamics.N_X
        self.observation_mean = _array("observation_mean", np.zeros(n) if observation_mean is None else
                                       observation_mean, (n,))
        self.observation_std = _array("observation_std", np.ones(n) if observation_std is None else observation_std, (n,))
        if (self.observation_std <= 0).any():
            raise ValueError("network policy: observation_std must be > 0")
        self.observation_clip = float(observation_clip)
        if not self.observation_clip > 0:
            raise ValueError(f"network policy: observation_clip must be > 0, got {observation_clip!r}")
        self.action_low = np.broadcast_to(np.array(action_low, dtype=float), (dynamics.N_U,)).copy()
        self.action_high = np.broadcast_to(np.array(action_high, dtype=float), (dynamics.N_U,)).copy()
        if np.isnan(self.action_low).any() or np.isnan(self.action_high).any() or (self.action_low > self.action_high).any():
            raise ValueError("network policy: action_low must be <= action_high")
        self.action_scale = _array("action_scale", np.broadcast_to(np.array(action_scale, dtype=float), (dynamics.N_U,)))
        if name is not None:
            self.name = name

    @classmethod
    def from_config(cls, cfg):
        raise TypeError("a NetworkPolicy is built from its weights: subclass it with a from_config that does "
                        "(policy_module_text writes such a module)")

    @classmethod
    def from_dict(cls, data: Mapping) -> "NetworkPolicy":
        """The policy of `to_dict`'s form."""
        return cls(**data)

    def to_dict(self) -> dict:
        """The policy as plain lists and numbers (NetworkPolicy(**it) builds it again); infinities as floats."""
        return {"layers": [{"weight": layer.weight.tolist(), "bias": layer.bias.tolist(), "activation": layer.activation}
                           for layer in self.layers],
                "observation_mean": self.observation_mean.tolist(), "observation_std": self.observation_std.tolist(),
                "observation_clip": self.observation_clip, "action_low": self.action_low.tolist(),
                "action_high": self.action_high.tolist(), "action_scale": self.action_scale.tolist()}

    def design(self) -> dict:
        return {"layers": [f"{layer.weight.shape[1]}->{layer.weight.shape[0]} {layer.activation}"
                           for layer in self.layers], "action_scale": self.action_scale.tolist()}

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        h = np.clip((x - self.observation_mean) / self.observation_std, -self.observation_clip, self.observation_clip)
        for layer in self.layers:
            h = _activated(_affine(layer.weight, layer.bias, h), layer.activation)
        return self.action_scale * np.clip(h, self.action_low, self.action_high)


def _affine(weight: np.ndarray, bias: np.ndarray, h: np.ndarray) -> np.ndarray:
    """W h + b for each row of h (n, in), the products summed in input order as the compiled law sums them."""
    acc = np.zeros((h.shape[0], weight.shape[0]))
    for j in range(weight.shape[1]):
        acc += h[:, j, None] * weight[None, :, j]
    return acc + bias


# the C library's tanh, which the compiled law calls: numpy's own may differ in the last bit, and on a rig
# with encoders a last bit can flip a count
_C_TANH = np.frompyfunc(math.tanh, 1, 1)


def _activated(v: np.ndarray, activation: str) -> np.ndarray:
    if activation == "tanh":
        return _C_TANH(v).astype(float)
    if activation == "relu":
        return np.maximum(v, 0.0)
    return v


POLICY_MODULE = '''"""{doc}"""
from spatialpend_cli.control.network import NetworkPolicy

POLICY = {policy}


class {class_name}(NetworkPolicy):
    """The policy above as a controller (control/network.py), for `--controller <this file>:{class_name}`."""

    name = {name!r}

    @classmethod
    def from_config(cls, cfg):
        return cls.from_dict(POLICY)
'''


def policy_module_text(policy: NetworkPolicy, class_name: str, name: str, doc: str) -> str:
    """A Python module holding `policy`'s weights (every float as repr gives it: exactly) and a subclass
    `class_name`, registered as `name`, whose from_config builds it; `doc` its docstring."""
    if not class_name.isidentifier() or '"""' in doc:
        raise ValueError("class_name must be an identifier and doc free of triple quotes")
    return POLICY_MODULE.format(doc=doc, policy=_literal(policy.to_dict()), class_name=class_name, name=name)


def _literal(value) -> str:
    """Python source of plain data, infinities included (float('inf'))."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k!r}: {_literal(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    if isinstance(value, float) and not math.isfinite(value):
        return f"float({str(value)!r})"
    return repr(value)
