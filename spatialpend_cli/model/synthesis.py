"""Dimensional synthesis of the PRRRR mechanism by a binary genetic algorithm (paper section 2.2, eq 5).

Fitness (eq 5): f(L) = (T + W eta) / (|L3/2 - L2| / u + 1), where T is the number of pivot points
O_j of the input grid that fall inside a prescribed rectangle, eta the sum of the local condition
index over the input grid (inputs where the loop cannot close contribute to neither), and u the
length unit in which the paper's denominator is read (1 mm by default: the paper's lengths are
given in mm, and with u = 1 m the denominator would be 1.075 for the paper's design and
practically inert).

The GA is the textbook binary one the paper names: 4 genes (L1..L4) of `bits_per_gene` bits,
each decoded linearly onto its bounds; elitism, tournament selection, one-point crossover and
per-bit mutation, all drawn from one seeded numpy Generator, so a run is reproducible bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from .kinematics import BRANCH_POSITIVE, InputGrid, LinkLengths, pivot_condition

N_GENES = 4


@dataclass(frozen=True)
class FitnessSpec:
    """Everything eq (5) needs besides the design; SI units (rad, m)."""

    grid: InputGrid
    region_x: tuple[float, float]  # the prescribed rectangle, m
    region_y: tuple[float, float]
    weight: float = 1.0  # W
    isotropy_unit: float = 1e-3  # u: |L3/2 - L2| is measured in this length unit (m)
    branch: int = BRANCH_POSITIVE


class FitnessTerms(NamedTuple):
    """Eq (5) and its parts for a batch of designs (leading shape of the lengths)."""

    fitness: np.ndarray
    T: np.ndarray  # pivot points inside the region
    eta: np.ndarray  # sum of LCI over the reachable inputs
    reachable_fraction: np.ndarray


def _chunk_size(n_points: int, max_elements: int) -> int:
    return max(1, max_elements // max(n_points, 1))


def fitness_terms(lengths, spec: FitnessSpec, max_elements: int = 250_000) -> FitnessTerms:
    """Eq (5) for designs `lengths` of shape (..., 4) = (L1, L2, L3, L4) in metres.

    Designs are evaluated in batches of about `max_elements` grid points at a time (one
    array operation per batch); cos/sin of theta2 are computed once for all. The work is memory
    bound: on the full 360 x 601 grid one design per batch (the default) measured 14 ms per
    design, 32 designs in one batch 49 ms per design (the temporaries leave the cache); coarse
    GA grids put many designs into one batch.
    """
    lengths = np.asarray(lengths, dtype=float)
    flat = lengths.reshape(-1, N_GENES)
    cos2 = np.cos(spec.grid.theta2)[:, None]
    sin2 = np.sin(spec.grid.theta2)[:, None]
    s5 = spec.grid.s5[None, :]
    n_points = spec.grid.theta2.size * spec.grid.s5.size
    (x_lo, x_hi), (y_lo, y_hi) = spec.region_x, spec.region_y
    T = np.empty(flat.shape[0])
    eta = np.empty(flat.shape[0])
    reachable = np.empty(flat.shape[0])
    step = _chunk_size(n_points, max_elements)
    for start in range(0, flat.shape[0], step):
        block = flat[start:start + step, :, None, None]  # (b, 4, 1, 1): broadcasts against the grid
        links = LinkLengths(block[:, 0], block[:, 1], block[:, 2], block[:, 3])
        pc = pivot_condition(cos2, sin2, s5, links, spec.branch)
        # NaN compares False, so unreachable inputs drop out of T by themselves
        inside = (pc.x >= x_lo) & (pc.x <= x_hi) & (pc.y >= y_lo) & (pc.y <= y_hi)
        T[start:start + step] = inside.sum(axis=(-2, -1))
        eta[start:start + step] = np.where(pc.valid, pc.lci, 0.0).sum(axis=(-2, -1))
        reachable[start:start + step] = pc.valid.mean(axis=(-2, -1))
    lead = lengths.shape[:-1]
    T, eta, reachable = T.reshape(lead), eta.reshape(lead), reachable.reshape(lead)
    denominator = np.abs(0.5 * lengths[..., 2] - lengths[..., 1]) / spec.isotropy_unit + 1.0
    return FitnessTerms((T + spec.weight * eta) / denominator, T, eta, reachable)


def fitness(lengths, spec: FitnessSpec) -> np.ndarray:
    """Eq (5) only; see `fitness_terms`."""
    return fitness_terms(lengths, spec).fitness


# ---------------------------------------------------------------------------------------------
# Binary GA


@dataclass(frozen=True)
class GASettings:
    """GA parameters; bounds in metres, one (low, high) per gene L1..L4."""

    bounds: tuple[tuple[float, float], ...]
    bits_per_gene: int = 8
    population: int = 32
    generations: int = 40  # populations evaluated, the random initial one included
    elite: int = 2
    tournament_size: int = 3
    crossover_rate: float = 0.9
    mutation_rate: float = 0.02  # per bit
    seed: int = 0


class GAResult(NamedTuple):
    best_lengths: np.ndarray  # (4,) metres
    best_fitness: float
    best_terms: FitnessTerms  # of the best design (0-d arrays)
    history_best: np.ndarray  # (generations,) best fitness of each population
    history_mean: np.ndarray  # (generations,) mean fitness of each population
    history_best_lengths: np.ndarray  # (generations, 4) metres
    evaluations: int  # distinct designs whose fitness was computed


def decode(chromosomes: np.ndarray, bounds, bits_per_gene: int) -> np.ndarray:
    """Bit strings (..., 4 * bits) -> lengths (..., 4): gene k = integer n -> low + (high - low) n / (2^bits - 1)."""
    bits = chromosomes.reshape(*chromosomes.shape[:-1], N_GENES, bits_per_gene).astype(np.int64)
    weights = 1 << np.arange(bits_per_gene - 1, -1, -1, dtype=np.int64)  # most significant bit first
    integers = bits @ weights
    bounds = np.asarray(bounds, dtype=float)
    return bounds[:, 0] + (bounds[:, 1] - bounds[:, 0]) * integers / float((1 << bits_per_gene) - 1)


def _keys(chromosomes: np.ndarray) -> list[bytes]:
    return [row.tobytes() for row in np.packbits(chromosomes, axis=-1)]


def _tournament(rng: np.random.Generator, scores: np.ndarray, n: int, size: int) -> np.ndarray:
    """Indices of n winners, each the fittest of `size` individuals drawn with replacement."""
    contestants = rng.integers(0, scores.size, size=(n, size))
    return contestants[np.arange(n), np.argmax(scores[contestants], axis=1)]


def _breed(rng: np.random.Generator, parents: np.ndarray, settings: GASettings) -> np.ndarray:
    """One-point crossover of consecutive parent pairs, then per-bit mutation."""
    n_bits = parents.shape[1]
    first, second = parents[0::2], parents[1::2]
    cut = rng.integers(1, n_bits, size=(first.shape[0], 1))
    crossed = rng.random((first.shape[0], 1)) < settings.crossover_rate
    take_second = crossed & (np.arange(n_bits) >= cut)
    child1 = np.where(take_second, second, first)
    child2 = np.where(take_second, first, second)
    children = np.concatenate([child1, child2])
    flips = rng.random(children.shape) < settings.mutation_rate
    return children ^ flips.astype(children.dtype)


def run_ga(spec: FitnessSpec, settings: GASettings, progress: Callable[[int], None] | None = None) -> GAResult:
    """Maximise eq (5) over the bounded, binary-coded link lengths.

    Each population is evaluated as one batch (designs already seen are looked up, not
    recomputed: fitness is deterministic). `progress(1)` is called after every evaluated
    population.
    """
    if settings.elite >= settings.population:
        raise ValueError("elite must be smaller than the population")
    rng = np.random.default_rng(settings.seed)
    n_bits = N_GENES * settings.bits_per_gene
    population = rng.integers(0, 2, size=(settings.population, n_bits), dtype=np.uint8)
    cache: dict[bytes, float] = {}
    history_best, history_mean, history_lengths = [], [], []
    n_children = settings.population - settings.elite
    for generation in range(settings.generations):
        keys = _keys(population)
        fresh = {key: i for i, key in enumerate(keys) if key not in cache}
        if fresh:
            rows = list(fresh.values())
            values = fitness(decode(population[rows], settings.bounds, settings.bits_per_gene), spec)
            cache.update(zip(fresh.keys(), values.tolist()))
        scores = np.array([cache[key] for key in keys])
        order = np.argsort(-scores, kind="stable")
        history_best.append(scores[order[0]])
        history_mean.append(scores.mean())
        history_lengths.append(decode(population[order[0]], settings.bounds, settings.bits_per_gene))
        if progress is not None:
            progress(1)
        if generation == settings.generations - 1:
            break
        elites = population[order[:settings.elite]]
        parents = population[_tournament(rng, scores, n_children + n_children % 2, settings.tournament_size)]
        population = np.concatenate([elites, _breed(rng, parents, settings)[:n_children]])
    best_generation = int(np.argmax(history_best))
    best_lengths = history_lengths[best_generation]
    return GAResult(
        best_lengths=best_lengths,
        best_fitness=float(history_best[best_generation]),
        best_terms=fitness_terms(best_lengths, spec),
        history_best=np.array(history_best),
        history_mean=np.array(history_mean),
        history_best_lengths=np.array(history_lengths),
        evaluations=len(cache),
    )
