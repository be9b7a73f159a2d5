"""The improved annealed evolution strategy of paper 002, section 4.2, over the 4-D
principal-point pair (left u0, v0, right u0, v0).

Faithful to the paper: part of the initial population from an exhaustive coarse grid
(NP1 best), the rest drawn in the search hypercube H (equation (21): re-centred on the best
pair, +-T_max, whenever the best moved more than t between generations); Gaussian mutation
with the annealed amplitude h = h0 / sqrt(ln(k + 1)) (equations (22), (23)); the step sigma
adapted by the paper's success-ratio rule with rho = 0.85^(1/4) (equation (24): note the
paper enlarges sigma when fewer than 1/5 of the children win and shrinks it when more do,
the opposite of Rechenberg's rule); the self-improvement coefficient J (equation (20)) and
the distance-ranked protection of offspring (equation (19)); parent/child competition;
and evaluation on a subset of the wand frames that changes every generation. Fitness is
1 / cost of equation (17) (equation (18)). Seeded, so a run is reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.errors import CalibrationError
from calib.geometry.two_view import fundamental_matrix
from calib.progress import ProgressCallback, no_progress
from calib.wand.closed_form import WandSolution, solve_for_principal_points


@dataclass(frozen=True)
class EvolutionSettings:
    population: int = 30
    grid_best: int = 10  # NP1: the best of the coarse grid enter the population
    grid_points: int = 3  # per dimension of the coarse grid (3^4 = 81 candidates)
    max_offset_px: float = 30.0  # T_max: half-width of the search hypercube
    shift_threshold_px: float = 2.0  # t: best moved further than this -> re-centre H
    mutation_amplitude_px: float = 8.0  # h0
    rho: float = 0.85 ** (1 / 4)
    improvement_threshold: float = 0.2  # J above this protects a child
    protected: int = 4  # N: children protected by distance and fitness rank
    subset_fraction: float = 0.5  # wand frames evaluated per generation
    generations: int = 200
    patience: int = 25  # stop after this many generations without improvement
    seed: int = 0


@dataclass
class EvolutionResult:
    principal_left: np.ndarray
    principal_right: np.ndarray
    solution: WandSolution
    cost: float
    generations: int
    evaluations: int
    history: list[float] = field(default_factory=list)


class _Evaluator:
    """Cost of a principal-point pair on a frame subset (F fitted once per subset: F does
    not depend on the principal points)."""

    def __init__(self, left: np.ndarray, right: np.ndarray, bar_length_mm: float) -> None:
        self.left, self.right, self.bar = left, right, bar_length_mm
        self.count = 0
        self.use(np.arange(len(left)))

    def use(self, frames: np.ndarray) -> None:
        self.frames = frames
        self.F = fundamental_matrix(self.left[frames].reshape(-1, 2), self.right[frames].reshape(-1, 2))

    def cost(self, pair: np.ndarray) -> float:
        self.count += 1
        try:
            solution = solve_for_principal_points(self.left[self.frames], self.right[self.frames], pair[:2], pair[2:], self.bar, self.F)
        except CalibrationError:
            return np.inf
        return solution.cost if np.isfinite(solution.cost) else np.inf


def _fitness(costs: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(costs) & (costs > 0), 1.0 / np.maximum(costs, 1e-300), 0.0)


def evolve_principal_points(
    left: np.ndarray,
    right: np.ndarray,
    bar_length_mm: float,
    image_size_left: tuple[int, int],
    image_size_right: tuple[int, int],
    settings: EvolutionSettings = EvolutionSettings(),
    progress: ProgressCallback = no_progress,
) -> EvolutionResult:
    """Search the principal-point pair minimising equation (17) on (N, 3, 2) labelled views."""
    rng = np.random.default_rng(settings.seed)
    left, right = np.asarray(left, float), np.asarray(right, float)
    centre = np.array(
        [(image_size_left[0] - 1) / 2, (image_size_left[1] - 1) / 2, (image_size_right[0] - 1) / 2, (image_size_right[1] - 1) / 2]
    )
    evaluator = _Evaluator(left, right, bar_length_mm)
    subset_size = max(8, round(settings.subset_fraction * len(left)))

    # Initial population: the NP1 best of an exhaustive coarse grid, NP2 uniform in H^1.
    axis = np.linspace(-settings.max_offset_px, settings.max_offset_px, settings.grid_points)
    grid = centre + np.array(np.meshgrid(axis, axis, axis, axis, indexing="ij")).reshape(4, -1).T
    grid_costs = np.array([evaluator.cost(pair) for pair in grid])
    seeded = grid[np.argsort(grid_costs)[: settings.grid_best]]
    box_centre = seeded[0].copy()
    random_part = box_centre + rng.uniform(-settings.max_offset_px, settings.max_offset_px, size=(settings.population - len(seeded), 4))
    population = np.vstack([seeded, random_part])
    costs = np.array([evaluator.cost(pair) for pair in population])
    sigma = 1.0
    previous_leader = population[np.argmin(costs)].copy()
    best_pair, best_cost = population[np.argmin(costs)].copy(), float(np.min(costs))
    history, stale = [best_cost], 0
    generation = 0
    for generation in range(1, settings.generations + 1):
        evaluator.use(rng.choice(len(left), size=min(subset_size, len(left)), replace=False))
        costs = np.array([evaluator.cost(pair) for pair in population])  # parents on this generation's subset
        amplitude = settings.mutation_amplitude_px / np.sqrt(np.log(generation + 1))  # equation (23)
        children = population + amplitude * rng.normal(0.0, sigma, size=population.shape)  # equation (22)
        children = np.clip(children, box_centre - settings.max_offset_px, box_centre + settings.max_offset_px)
        child_costs = np.array([evaluator.cost(pair) for pair in children])
        parent_fit, child_fit = _fitness(costs), _fitness(child_costs)
        wins = child_fit > parent_fit
        ratio = float(np.mean(wins))
        # Equation (24), as the paper states it.
        if ratio < 0.2:
            sigma /= settings.rho
        elif ratio > 0.2:
            sigma *= settings.rho
        # Protection: J (equation (20)) for improving children, and the children that rank
        # highest in distance from the best (equation (19)) plus fitness.
        with np.errstate(divide="ignore", invalid="ignore"):
            improvement = np.where(parent_fit > 0, (child_fit - parent_fit) / parent_fit, np.inf)
        protected = wins & (improvement >= settings.improvement_threshold)
        current_best = children[np.argmax(child_fit)] if child_fit.max() > parent_fit.max() else population[np.argmax(parent_fit)]
        distance = np.linalg.norm(children - current_best, axis=1)
        rank_sum = np.argsort(np.argsort(distance)) + np.argsort(np.argsort(child_fit))
        protected[np.argsort(rank_sum)[-settings.protected :]] = True
        above = (child_fit > child_fit.mean()) & (distance > distance.mean())
        protected |= above
        keep_child = wins | protected
        population = np.where(keep_child[:, None], children, population)
        costs = np.where(keep_child, child_costs, costs)
        # Equation (21): follow the best with the search hypercube when it moved.
        leader = population[np.argmin(costs)].copy()
        if np.linalg.norm(leader - previous_leader) > settings.shift_threshold_px:
            box_centre = leader.copy()
        previous_leader = leader
        # Track the best on the full frame set so generations compare fairly.
        evaluator.use(np.arange(len(left)))
        full_cost = evaluator.cost(leader)
        if full_cost < best_cost - 1e-12 * max(best_cost, 1.0):
            best_pair, best_cost, stale = leader.copy(), full_cost, 0
        else:
            stale += 1
        history.append(best_cost)
        progress("evolution strategy generations", generation, settings.generations)
        if stale >= settings.patience:
            break
    solution = solve_for_principal_points(left, right, best_pair[:2], best_pair[2:], bar_length_mm)
    return EvolutionResult(best_pair[:2], best_pair[2:], solution, best_cost, generation, evaluator.count, history)
