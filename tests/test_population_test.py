"""The population test (the dataset's other demos as the reference, :mod:`tacumi_transfer.compare.population`):
its error rate when the robot's execution is one more demo of the task, its power against a real difference, and
the skill matching across demos."""

from __future__ import annotations

import numpy as np
import pytest

from tacumi_transfer.compare.population import (
    POPULATION_FEATURES,
    PopulationSkill,
    match_skills,
    population_test,
)

J = len(POPULATION_FEATURES)
SKILLS = [PopulationSkill(k, "under_linear_force", 6.0 * k, 6.0 * k + 6.0) for k in range(4)]


def _task(rng, n_demos: int, n_robot: int = 5, shift=None):
    """Statistics of ``n_demos`` demos of a task (each skill's statistics correlated, spread 1 N around 3 N) and of
    ``n_robot`` robot runs of one more demo of it (its own draw plus 0.1-N chaos per run); ``shift``: (skill,
    statistic, N) added to the robot's runs."""
    mix = rng.normal(0, 0.4, (J, J)) + np.eye(J)

    def demo():
        return 3.0 + rng.normal(0, 1.0, (len(SKILLS), J)) @ mix.T / np.sqrt(1 + 0.16 * J)

    population = np.stack([demo() for _ in range(n_demos)])
    robot = demo()[None] + rng.normal(0, 0.1, (n_robot, len(SKILLS), J))
    if shift is not None:
        k, j, size = shift
        robot[:, k, j] += size
    return robot, population


def test_a_robot_execution_that_is_one_more_demo_of_the_task_is_flagged_at_most_alpha_of_the_time():
    """The conformal p-value is exact under exchangeability: over 400 fresh tasks of 29 demos each, any statistic
    of the demo flagged (family-wise, tolerances ignored by making every spread large) in at most 5 % (plus the
    binomial margin) of them."""
    rng = np.random.default_rng(31)
    rejected = 0
    for _ in range(400):
        robot, population = _task(rng, 29)
        test = population_test(SKILLS, robot, population)
        rejected += min(s.p_value for s in test.skills) < 0.05
    assert rejected / 400 <= 0.05 + 2.5 * np.sqrt(0.05 * 0.95 / 400)
    assert test.min_p == pytest.approx(1 / 30) and test.reference == "population" and test.reference_runs == 29


def test_a_real_difference_in_one_skill_is_flagged_in_that_skill_alone():
    rng = np.random.default_rng(32)
    robot, population = _task(rng, 29, shift=(2, 1, 8.0))  # the robot pulls 8 N harder in skill 2
    test = population_test(SKILLS, robot, population)
    assert [s.index for s in test.flagged] == [2]
    effect = test.skills[2].effect
    assert effect.feature == POPULATION_FEATURES[1].name and effect.value > 5.0 and effect.p_value < 0.05


def test_a_population_of_fewer_than_20_demos_cannot_reject_at_alpha():
    rng = np.random.default_rng(33)
    robot, population = _task(rng, 10, shift=(0, 0, 20.0))
    test = population_test(SKILLS, robot, population)
    assert test.min_p == pytest.approx(1 / 11) and test.flagged == []


def test_a_demo_missing_a_matched_skill_leaves_it_to_the_demos_that_have_it():
    rng = np.random.default_rng(34)
    robot, population = _task(rng, 29, shift=(3, 0, 8.0))
    population[:4, 3] = np.nan  # four demos have no fourth skill of that class
    test = population_test(SKILLS, robot, population)
    assert test.skills[3].samples == 25 and [s.index for s in test.flagged] == [3]


def test_skills_are_matched_by_class_and_ordinal_in_time_order():
    query = [("idle", 0, 1), ("grasp", 1, 2), ("pull", 2, 3), ("grasp", 3, 4), ("pull", 4, 5)]
    other = [("pull", 2.5, 3), ("idle", 0, 1), ("grasp", 1, 2.5), ("grasp", 3, 4)]  # one pull fewer, unsorted
    assert match_skills(query, other) == [1, 2, 0, 3, None]


def test_a_robot_wrench_estimate_widens_what_the_population_test_flags():
    rng = np.random.default_rng(35)
    robot, population = _task(rng, 29, shift=(1, 0, 8.0))
    assert [s.index for s in population_test(SKILLS, robot, population).flagged] == [1]
    assert population_test(SKILLS, robot, population, robot_error=(4.0, 0.2)).flagged == []  # 8 - 1.96 x 4 < 0.45
