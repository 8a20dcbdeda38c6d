"""The reference where nothing re-enacts the demo: the task's population, the dataset's other demos.

A real recording cannot be re-enacted by its own hands (:mod:`tacumi_transfer.sim.reenact` needs the simulator's
truth), and the demo alone against the robot's runs can reject nothing below 20 runs (:mod:`.ensemble`). What a
real dataset has instead is the population of the task: the other demos of the same skills. Each skill of the
demo is matched to the same skill in every other demo (:func:`match_skills`: its class and its ordinal among the
skills of that class, so the second grasp is the second grasp) and the statistics of :data:`.ensemble.FEATURES`
(all but the trace distance, which needs one clock) are computed on each.

**The test is conformal, not two-sample.** The robot replays *this* demo, so under a correct transfer its runs
reproduce this demo's forces, not the population's mean: a two-sample test of robot runs against the population
would reject every transfer of an atypical demo. The null hypothesis is instead that the robot's mean statistic
is exchangeable with the population's demos: the robot's execution is one more demo of the task. For each
statistic the robot's mean and the ``n`` population values are scored together, ``|x - median| / scale`` with the
median and scale (1.4826 x the median absolute deviation, floored at the statistic's resolution) of all ``n + 1``
values, a symmetric function, so under the null the robot's score is uniformly ranked among the ``n + 1`` and
``p = #{scores >= the robot's} / (n + 1)`` is exact whatever the distribution (conformal prediction; Vovk,
Gammerman and Shafer 2005). **Multiplicity** over the skills and statistics of the demo is the single-step maxT of
the ensemble test applied to the ranks: each value's largest score over the family, and a statistic's adjusted
p-value is the share of the ``n + 1`` whose largest score reaches the robot's score on it, so the family-wise error
is at most alpha. The smallest p-value is ``1 / (n + 1)``: 20 other demos or more for alpha = 0.05; a demo whose
population lacks a matched skill leaves that skill to the demos that have it (it then scores on fewer statistics,
which makes the family's bound slightly optimistic).

A statistic is flagged as in the ensemble test: its adjusted p-value below alpha **and** its effect (the robot's
mean minus the population's median) beyond its tolerance by more than the measurement error could move it (the
robot's sensing error where its wrench is an estimate; each population demo's own measurement error is part of
the population's spread already).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..conventions import DEFAULT_ALPHA
from ..stats import MAD_TO_SD
from .ensemble import (
    FEATURES,
    TRACE,
    Effect,
    EnsembleTest,
    SkillTest,
    _add_measurement,
    _sensing_sd,
    strongest,
    tolerance,
)

POPULATION_FEATURES = tuple(f for j, f in enumerate(FEATURES) if j != TRACE)
"""The statistics a population test scores (every :data:`.ensemble.FEATURES` entry but the trace distance)."""
PEAK = [f.name for f in POPULATION_FEATURES].index("f_peak")


@dataclass(frozen=True)
class PopulationSkill:
    """One skill of the demo under test: its index and class, its demo time span (s)."""

    index: int
    class_name: str
    demo_start: float
    demo_end: float


def match_skills(query: list[tuple[str, float, float]], other: list[tuple[str, float, float]]) -> list[int | None]:
    """For each ``(class, start, end)`` skill of ``query``, the index of the same skill in ``other`` (the same
    class, the same ordinal among that class's skills, in time order), or None where ``other`` has fewer."""
    seen: dict[str, int] = {}
    ordinal = []
    for cls, _, _ in query:
        ordinal.append(seen.get(cls, 0))
        seen[cls] = ordinal[-1] + 1
    by_class: dict[str, list[int]] = {}
    for i in sorted(range(len(other)), key=lambda i: other[i][1]):
        by_class.setdefault(other[i][0], []).append(i)
    return [by_class.get(cls, [])[k] if k < len(by_class.get(cls, [])) else None
            for (cls, _, _), k in zip(query, ordinal, strict=True)]


def population_test(skills: list[PopulationSkill], robot: np.ndarray, population: np.ndarray, *,
                    alpha: float = DEFAULT_ALPHA, robot_error: tuple[float, float] | None = None) -> EnsembleTest:
    """The conformal test of the module docstring.

    ``robot`` (n_robot, S, J): each robot run's statistics on the demo's S skills (J = ``POPULATION_FEATURES``);
    ``population`` (n, S, J): each other demo's on its matched skill, NaN where it has none. ``robot_error``: the
    robot's sensing error (force sd N, moment sd N m) where its wrench is an estimate."""
    n_robot, S, J = robot.shape
    n = population.shape[0]
    if n_robot < 1 or n < 1 or population.shape[1:] != (S, J) or J != len(POPULATION_FEATURES):
        raise ValueError(f"a population test needs robot runs and population demos on the same {S} skills and "
                         f"{len(POPULATION_FEATURES)} statistics, got {robot.shape} and {population.shape}")
    values = np.concatenate([robot.mean(0, keepdims=True), population], axis=0)  # (n + 1, S, J); row 0: robot
    floors = np.array([f.floor for f in POPULATION_FEATURES])
    centre = np.nanmedian(values, axis=0)
    scale = np.maximum(MAD_TO_SD * np.nanmedian(np.abs(values - centre), axis=0), floors)
    scores = np.abs(values - centre) / scale  # NaN where a demo lacks the skill
    largest = np.nanmax(scores.reshape(n + 1, -1), axis=1, initial=0.0)  # each value's largest over the family

    def adjusted(score: float) -> float:
        return float(np.mean(largest >= score - 1e-12))

    tests = []
    for k, skill in enumerate(skills):
        duration = skill.demo_end - skill.demo_start
        pop = population[:, k, :]
        have = ~np.isnan(pop[:, 0])
        effects = []
        for j, feat in enumerate(POPULATION_FEATURES):
            ref = pop[have, j]
            median = float(np.median(ref)) if len(ref) else float("nan")
            mean_robot = float(robot[:, k, j].mean())
            value = mean_robot - median
            se = math.hypot(float(robot[:, k, j].std(ddof=1)) / math.sqrt(n_robot) if n_robot > 1 else 0.0,
                            1.2533 * float(ref.std(ddof=1)) / math.sqrt(len(ref)) if len(ref) > 1 else 0.0)
            e = Effect(feat.name, feat.text, feat.unit, value, [value - 1.96 * se, value + 1.96 * se], mean_robot,
                       median, tolerance(feat, median, duration), adjusted(float(scores[0, k, j])))
            _add_measurement(e, _sensing_sd(feat, robot_error, duration))
            effects.append(e)
        hits, top = strongest(effects, alpha)
        bands = {"robot": {"peak_force_n": [float(robot[:, k, PEAK].min()), float(robot[:, k, PEAK].max())]},
                 "reference": {"peak_force_n": [float(pop[have, PEAK].min()), float(pop[have, PEAK].max())]
                               if have.any() else []}}
        tests.append(SkillTest(skill.index, skill.class_name, skill.demo_start, skill.demo_end, int(have.sum()),
                               top.p_value, top, bool(hits), effects, bands))
    return EnsembleTest("population", n_robot, n, alpha, n + 1, 1.0 / (n + 1), tests, [], [])
