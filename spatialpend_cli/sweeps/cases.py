"""Cases: one run of a sweep is CSV labels and an update of the base config's sections.

Determinism: replicate r of every swept value gets ``disturbance.seed`` from child r of
``numpy.random.SeedSequence(spec.seed).spawn(...)``, so every value sees the same noise realisation
(common random numbers).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import Config, with_sections
from .specs import SweepSpec


@dataclass(frozen=True)
class Case:
    """One run of a sweep: labels (CSV columns) and the update of the base config's sections."""

    labels: Mapping[str, Any]
    update: Mapping[str, Mapping[str, Any]]


def build_config(base: Config, update: Mapping[str, Mapping[str, Any]]) -> Config:
    """``base`` with one case's ``update`` ({section: {key: value}}) applied and validated."""
    return with_sections(base, update, source="sweep case")


def replicate_seeds(root_seed: int, n_replicates: int) -> list[int]:
    """``disturbance.seed`` of each replicate: children of SeedSequence(root_seed), one per replicate."""
    children = np.random.SeedSequence(root_seed).spawn(n_replicates)
    return [int(child.generate_state(1)[0]) for child in children]


def run_settings(spec: SweepSpec) -> dict[str, dict[str, Any]]:
    """The config update every run of a sweep shares (its duration)."""
    return {"simulation": {"duration_s": spec.duration_s}}


def case_grid(spec: SweepSpec, labelled_updates: Iterable[tuple[dict, dict]]) -> list[Case]:
    """Every (labels, update) crossed with the spec's replicates, with the shared run settings."""
    seeds = replicate_seeds(spec.seed, spec.seeds_per_value)
    cases = []
    for labels, update in labelled_updates:
        for replicate, seed in enumerate(seeds):
            merged = merge_updates(run_settings(spec), update, {"disturbance": {"seed": seed}})
            cases.append(Case({**labels, "replicate": replicate}, merged))
    return cases


def first_replicate_case(spec: SweepSpec, labels: dict, update: dict) -> Case:
    """The case of replicate 0 only (bisection candidates are judged on one noise realisation)."""
    return case_grid(spec.model_copy(update={"seeds_per_value": 1}), [(labels, update)])[0]


def merge_updates(*updates: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Section-wise merge of config updates; later ones win key by key."""
    merged: dict[str, dict[str, Any]] = {}
    for update in updates:
        for section, values in update.items():
            merged.setdefault(section, {}).update(values)
    return merged


def controller_update(controller: str) -> dict:
    return {"simulation": {"controller": controller}}


def impulse_update(axis: str, magnitude_mNm: float) -> dict:
    return {"disturbance": {"impulse_axis": axis, "impulse_mNm": float(magnitude_mNm)}}


def initial_angle_update(alpha0_deg: float, beta0_deg: float) -> dict:
    return {"disturbance": {"alpha0_deg": float(alpha0_deg), "beta0_deg": float(beta0_deg)}}


def noise_update(band: float) -> dict:
    return {"disturbance": {"noise_tau2_Nm": float(band), "noise_f5_N": float(band)}}


def stabilised_definition(base: Config, spec: SweepSpec) -> str:
    """What ``stabilised`` means for the sweep's runs (the simulator's own definition, at the sweep's duration)."""
    from ..sim import settings_from_config

    return settings_from_config(build_config(base, run_settings(spec))).stabilised_definition()

