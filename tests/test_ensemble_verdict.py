"""The ensemble test of the forces and the verdict built on it: error rates on exchangeable runs, detection of
faults of known size, the reflex, the re-enacted demo's measurement chain."""

from __future__ import annotations

import numpy as np
import pytest

from tacumi_transfer.compare.ensemble import SkillTrace, ensemble_test
from tacumi_transfer.compare.events import EventCheck
from tacumi_transfer.compare.verdict import ensemble_verdict
from tacumi_transfer.episode.stages import ReflexRecord
from tacumi_transfer.replay.api import ReplayConfig
from tacumi_transfer.replay.ensemble import EnsembleSpec
from tacumi_transfer.replay.reflex import ReflexMonitor, ReflexThresholds

G = np.array([0.0, 0.0, -9.81])


def _runs(rng, n_runs: int, n_skills: int = 4, samples: int = 300, gain=None, load_kg=0.0, n_robot: int = 5):
    """Synthetic runs: a common smooth pull per skill plus each run's own smooth chaos (0.3 N), gravity fixed;
    the first ``n_robot`` runs scaled by ``gain`` and loaded by ``load_kg`` along gravity."""
    skills = []
    t = np.linspace(0.0, 6.0, samples)
    for k in range(n_skills):
        base = np.stack([0.2 * np.sin(t + k), 1.5 + 0.5 * np.sin(0.7 * t + k), 0.3 * np.cos(t)], axis=1)
        W = np.zeros((n_runs, samples, 6))
        for r in range(n_runs):
            phase = rng.uniform(0, 2 * np.pi, 3)
            W[r, :, :3] = base + 0.3 * np.sin(1.3 * t[:, None] + phase) * rng.uniform(0.5, 1.0, 3)
            W[r, :, 3:] = 0.01 * np.sin(0.9 * t[:, None] + phase)
        if gain is not None:
            W[:n_robot] *= gain
        W[:n_robot, :, :3] += load_kg * G
        skills.append(SkillTrace(k, "under_linear_force", 6.0 * k, 6.0 * k + 6.0, 6.0 * k + t, W,
                                 np.repeat(G[None], samples, 0)))
    return skills


def test_the_smallest_p_value_is_one_over_the_number_of_splits_of_five_robot_and_four_reference_runs():
    test = ensemble_test(_runs(np.random.default_rng(0), 9), 5, reference="hand_ensemble")
    assert test.permutations == 126 and test.min_p == pytest.approx(1 / 126)
    assert all(s.p_value >= test.min_p - 1e-12 for s in test.skills)


def test_exchangeable_runs_are_flagged_no_more_often_than_alpha_family_wise():
    rng = np.random.default_rng(1)
    rejected = 0
    trials = 120
    for _ in range(trials):
        test = ensemble_test(_runs(rng, 9), 5, reference="hand_ensemble")
        p_min = min([s.p_value for s in test.skills] + [e.p_value for e in test.calibration])
        rejected += p_min < 0.05
    # the maxT permutation test is exact: at most alpha plus the binomial spread of 120 trials (sd 0.02)
    assert rejected / trials <= 0.05 + 0.05


def test_a_robot_side_gain_of_1_3_is_flagged_as_a_force_scale_near_1_3():
    test = ensemble_test(_runs(np.random.default_rng(2), 9, gain=1.3), 5, reference="hand_ensemble")
    scale = next(e for e in test.flagged_calibration if e.feature == "force_scale")
    assert scale.value == pytest.approx(1.3, abs=0.05) and scale.ci[0] < 1.3 < scale.ci[1] + 0.05
    verdict = ensemble_verdict([], test=test)
    assert verdict.overall != "transfers" and verdict.faults[0] == "force_scale" and "scale" in verdict.reasons[0]


@pytest.mark.parametrize("load_kg, beyond", [(0.1, False), (0.5, True)])
def test_a_load_along_gravity_is_estimated_in_kilograms_and_reported_but_never_named(load_kg, beyond):
    """Regression: on fresh MuJoCo demos with the true calibration the load named a payload fault on 2 of 20
    (ensemble module docstring); it stays an estimate with its interval and p-value."""
    test = ensemble_test(_runs(np.random.default_rng(3), 9, load_kg=load_kg), 5, reference="hand_ensemble")
    load = next(e for e in test.calibration if e.feature == "gravity_load")
    assert load.value == pytest.approx(load_kg, abs=0.02)
    # the tolerance is 0.3 kg (ensemble.GRAVITY_LOAD_TOL_KG): the interval says whether it lies beyond
    assert (load.identifiable and load.p_value < 0.05 and load.ci[0] > load.tolerance) == beyond
    assert load not in test.flagged_calibration
    assert "gravity_load" not in ensemble_verdict([], test=test).faults


def test_runs_from_one_distribution_give_transfers_with_the_test_named():
    test = ensemble_test(_runs(np.random.default_rng(4), 9), 5, reference="hand_ensemble")
    verdict = ensemble_verdict([], test=test)
    assert verdict.overall == "transfers", verdict.reasons
    assert verdict.test == {"reference": "hand_ensemble", "size": 9, "robot_runs": 5, "reference_runs": 4,
                            "alpha": 0.05}


def test_without_an_ensemble_the_forces_are_untested_and_the_verdict_is_at_best_marginal():
    verdict = ensemble_verdict([], test=None)
    assert verdict.overall == "marginal" and verdict.faults == ["untested"] and verdict.test is None


def test_a_reflex_is_named_before_the_events_it_left_undone():
    checks = [EventCheck("clip", "left", 30.0, None, False, "not_reached", "stopped")]
    reflex = ReflexRecord(time=26.0, arm="right", quantity="force y", value=-23.0, threshold=20.0)
    verdict = ensemble_verdict(checks, reflexes=[reflex], reflex_demo_t=[25.0], test=None)
    assert verdict.overall == "does_not_transfer"
    assert verdict.faults[:2] == ["reflex", "event"] and "reflex" in verdict.reasons[0]


def test_the_reflex_trips_on_a_sustained_pull_beyond_20_n_and_not_on_a_one_step_spike():
    dt = 1.0 / 240.0
    monitor = ReflexMonitor(ReflexThresholds(), dt, {"right": np.eye(3)})
    spike = np.array([0.0, 0.0, 40.0, 0.0, 0.0, 0.0])
    assert monitor.check(0.0, "right", spike) is None  # one 240-Hz step at 40 N, low-passed at 30 Hz, reads 17.6 N
    monitor = ReflexMonitor(ReflexThresholds(), dt, {"right": np.eye(3)})
    trips = [monitor.check(i * dt, "right", np.array([0.0, 25.0, 0.0, 0.0, 0.0, 0.0])) for i in range(60)]
    first = next(i for i, r in enumerate(trips) if r is not None)
    assert trips[first].quantity == "force y" and trips[first].threshold == 20.0 and 0 < first < 30


def test_the_reflex_reads_the_wrench_in_the_arms_base_frame():
    R_base_world = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # base yawed 90 deg
    monitor = ReflexMonitor(ReflexThresholds(), 1e-3, {"left": R_base_world})
    trip = None
    for i in range(200):
        trip = trip or monitor.check(i * 1e-3, "left", np.array([30.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert trip is not None and trip.quantity == "force y" and trip.value < 0


def test_ensemble_member_j_is_the_same_however_many_members_are_asked_for():
    a, b = EnsembleSpec(members=2, seed=3), EnsembleSpec(members=8, seed=3)
    assert a.member_config(ReplayConfig(), 2) == b.member_config(ReplayConfig(), 2)
    offsets = np.array([EnsembleSpec(seed=s).member_config(ReplayConfig(), 1).base_offsets_m for s in range(200)])
    assert np.std(offsets) == pytest.approx(5e-6, rel=0.15)
    assert EnsembleSpec().member_config(ReplayConfig(), 1).command_jitter_s == 1e-3


def test_the_re_enacted_contact_reads_in_the_sensor_frame_as_pinocchio_maps_it():
    """``contact_in_sensor`` against ``map_wrench``: the tool's contact is minus the hand's grasp wrench, moved
    from a world-aligned frame at the TCP into the sensor frame."""
    from scipy.spatial.transform import Rotation

    from tacumi_transfer.sim.reenact import contact_in_sensor
    from tacumi_transfer.wrench import map_wrench

    rng = np.random.default_rng(5)
    T_tcp_ft = np.eye(4)
    T_tcp_ft[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T_tcp_ft[:3, 3] = [0.01, -0.02, -0.153]
    T_world_tcp = np.eye(4)
    T_world_tcp[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T_world_tcp[:3, 3] = [0.4, 0.1, 0.2]
    T_world_sensor = T_world_tcp @ T_tcp_ft
    w = rng.normal(size=(5, 6))
    T_world_tcpw = np.eye(4)
    T_world_tcpw[:3, 3] = T_world_tcp[:3, 3]
    expected = map_wrench(np.linalg.inv(T_world_sensor) @ T_world_tcpw, -w)
    got = contact_in_sensor(w, np.repeat(T_world_sensor[None], 5, 0), T_tcp_ft)
    assert np.allclose(got, expected, atol=1e-12)


def test_an_injected_payload_mass_scale_changes_only_the_mass():
    from tacumi_transfer.calibration import RigCalibration
    from tacumi_transfer.compare.api import Faults
    from tacumi_transfer.wrench import Payload

    rig = RigCalibration({"right": np.eye(4)}, np.eye(4), Payload(0.8, np.array([0.0, 0.0, 0.05]), np.eye(3) * 1e-3))
    wrong = Faults(mass_scale=1.2).rig(rig)
    assert wrong.payload.mass == pytest.approx(0.96) and np.array_equal(wrong.payload.com, rig.payload.com)
    with pytest.raises(Exception, match="mass scale"):
        Faults(mass_scale=float("nan"))


def test_ensembles_too_small_for_any_p_value_below_alpha_leave_the_forces_untested():
    test = ensemble_test(_runs(np.random.default_rng(6), 5, n_robot=3, gain=1.5), 3, reference="hand_ensemble")
    assert test.permutations == 10 and test.min_p == pytest.approx(0.1)
    verdict = ensemble_verdict([], test=test)
    assert verdict.overall == "marginal" and "underpowered" in verdict.faults and "untested" in verdict.reasons[-1]


def _shared_reference_error(skills, error_tcp, n_robot: int = 5):
    """Every reference run reads ``error_tcp`` (6,) more: one sensor error that all re-enactments share."""
    for s in skills:
        s.wrench_tcp[n_robot:] += error_tcp
    return skills


def test_a_sensor_error_every_reference_run_shares_is_not_called_a_force_scale_fault_once_its_size_is_given():
    """Regression: MuJoCo's runs barely differ, so the demo's own measurement error (shared by every
    re-enactment) alone set the force scale at 0.88 (0.87-0.90) on a demo whose robot felt the true force to 1 %.
    Given the error's size, the interval widens to cover a harmless scale; without it, the alarm stands."""
    rng = np.random.default_rng(11)
    error = np.array([0.0, -0.25, 0.0, 0.0, 0.0, 0.0])  # 0.25 N along the pull, in every reference run
    skills = _shared_reference_error(_runs(rng, 9), error)
    stated = (np.array([0.15, 0.15, 0.15, 0.005, 0.005, 0.005]), np.eye(4))
    bare = ensemble_test(skills, 5, reference="hand_ensemble")
    given = ensemble_test(skills, 5, reference="hand_ensemble", reference_error=stated)
    assert "force_scale" in [e.feature for e in bare.flagged_calibration]
    assert "force_scale" not in [e.feature for e in given.flagged_calibration]
    scale = {e.feature: e for e in given.calibration}["force_scale"]
    assert scale.ci[0] < 1.1 < scale.value  # 1.5 N against 1.25 N; the interval now reaches a harmless scale


def test_a_robot_side_gain_of_1_3_is_still_flagged_with_the_reference_measurement_error_given():
    rng = np.random.default_rng(12)
    skills = _shared_reference_error(_runs(rng, 9, gain=1.3), np.array([0.0, -0.1, 0.05, 0.0, 0.0, 0.0]))
    test = ensemble_test(skills, 5, reference="hand_ensemble",
                         reference_error=(np.array([0.1, 0.1, 0.1, 0.004, 0.004, 0.004]), np.eye(4)))
    scale = {e.feature: e for e in test.calibration}["force_scale"]
    assert "force_scale" in [e.feature for e in test.flagged_calibration]
    assert scale.ci[0] > 1.1 and scale.value == pytest.approx(1.3 * 1.5 / 1.4, abs=0.08)  # gain, then the error


def test_a_skill_difference_within_the_reference_measurement_error_is_not_flagged():
    """Regression: the per-skill statistics ignored the demo's own measurement error, which every re-enactment
    shares, so 0.3-0.4 N of sensor drift in one skill read as a force mismatch (7 of 13 wrongly rejected fresh
    MuJoCo demos). Given the error's size, the skill is no longer flagged; a real 1.5-N difference still is."""
    rng = np.random.default_rng(21)
    skills = _runs(rng, 9, n_skills=3)
    skills[1].wrench_tcp[5:, :, 1] += 0.45  # along the pull, in every reference run: the sensor, not the robot
    stated = (np.array([0.2, 0.2, 0.2, 0.005, 0.005, 0.005]), np.eye(4))
    bare = ensemble_test(skills, 5, reference="hand_ensemble")
    given = ensemble_test(skills, 5, reference="hand_ensemble", reference_error=stated)
    assert [s.index for s in bare.flagged] == [1]
    assert given.flagged == []
    effect = {e.feature: e for e in given.skills[1].effects}["fy_mean"]
    assert effect.measurement_sd == pytest.approx(0.2, rel=0.25)  # the drawn error's sd along the pull
    assert effect.ci[0] < 0.0 < effect.ci[1] or abs(effect.value) - 1.96 * effect.measurement_sd < effect.tolerance
    skills[2].wrench_tcp[:5, :, 1] += 1.5  # the robot pulls 1.5 N harder in skill 2
    real = ensemble_test(skills, 5, reference="hand_ensemble", reference_error=stated)
    assert [s.index for s in real.flagged] == [2] and real.skills[2].effect.value > 1.0


def test_a_load_along_gravity_the_measurement_error_swamps_is_not_identifiable_and_not_named():
    """Regression: a demo that barely tilts its sensor between re-tares (tared gravity at most 0.2 m/s^2) read its
    own 0.1-N error as 1.24 kg of load (interval 0.44-2.04) with the true calibration. Where the reference's
    measurement error alone spreads the load beyond its tolerance, it is reported, not identifiable, never named."""
    rng = np.random.default_rng(22)
    skills = _runs(rng, 9, load_kg=1.2)
    for s in skills:
        s.gravity_tcp = s.gravity_tcp * 0.015  # 0.15 m/s^2 left after the re-tares
        s.wrench_tcp[:5, :, :3] -= 1.2 * G * (1 - 0.015)  # the load acts on the tared gravity only
    stated = (np.array([0.1, 0.1, 0.1, 0.004, 0.004, 0.004]), np.eye(4))
    test = ensemble_test(skills, 5, reference="hand_ensemble", reference_error=stated)
    load = {e.feature: e for e in test.calibration}["gravity_load"]
    assert load.value == pytest.approx(1.2, abs=0.3)
    assert not load.identifiable and 1.96 * load.measurement_sd > load.tolerance
    assert "gravity_load" not in [e.feature for e in test.flagged_calibration]
    full = ensemble_test(_runs(np.random.default_rng(22), 9, load_kg=1.2), 5, reference="hand_ensemble",
                         reference_error=stated)  # the whole of gravity: identifiable
    assert {e.feature: e for e in full.calibration}["gravity_load"].identifiable


def test_a_robot_wrench_estimated_by_the_arms_model_widens_what_a_skill_must_differ_by():
    """libfranka's ``O_F_ext_hat_K`` is coarse (an error of about 2 N shared by every run, the model's): a 1.5-N
    difference in one skill, flagged against a measured robot wrench, lies within what the estimate's own error
    can make; a 6-N one is flagged either way. Moments take the moment error, impulses it over the skill."""
    rng = np.random.default_rng(23)
    skills = _runs(rng, 9, n_skills=3)
    skills[1].wrench_tcp[:5, :, 1] += 1.5  # the robot pulls 1.5 N harder in skill 1
    measured = ensemble_test(skills, 5, reference="hand_ensemble")
    estimated = ensemble_test(skills, 5, reference="hand_ensemble", robot_error=(2.0, 0.2))
    assert [s.index for s in measured.flagged] == [1] and estimated.flagged == []
    effects = {e.feature: e for e in estimated.skills[1].effects}
    assert effects["fy_mean"].measurement_sd == pytest.approx(2.0)
    assert effects["tx_mean"].measurement_sd == pytest.approx(0.2)
    assert effects["f_impulse"].measurement_sd == pytest.approx(2.0 * 6.0, rel=1e-9)  # over the 6-s skill
    assert effects["onset"].measurement_sd == 0.0
    skills[2].wrench_tcp[:5, :, 1] += 6.0
    assert [s.index for s in ensemble_test(skills, 5, reference="hand_ensemble",
                                           robot_error=(2.0, 0.2)).flagged] == [2]


def _path_drawn_runs(rng, path_sd_n: float, n_robot: int = 5, n_runs: int = 9):
    """Runs whose skill 1 pull carries one draw of the demo's path error (``N(0, path_sd_n^2)`` N): the robot's
    runs share one draw (they follow one mapped path), each reference run has its own (its own re-drawn path)."""
    skills = _runs(rng, n_runs, n_skills=3)
    shifts = np.concatenate([np.full(n_robot, rng.normal(0, path_sd_n)), rng.normal(0, path_sd_n, n_runs - n_robot)])
    skills[1].wrench_tcp[:, :, 1] += shifts[:, None]
    return skills


def test_a_path_error_the_robots_runs_share_as_one_draw_is_not_a_transfer_fault_once_counted():
    """The reference runs each follow their own draw of the demo's path error, the robot's runs one draw between
    them: counted as one draw more for the robot (``path_draws``) a 0.6-N path effect flags few demos, where
    treating the robot's shared draw as five independent runs flags most."""
    rng = np.random.default_rng(31)
    trials = 60
    naive = counted = 0
    for _ in range(trials):
        skills = _path_drawn_runs(rng, 0.6)
        naive += bool(ensemble_test(skills, 5, reference="hand_ensemble").flagged)
        counted += bool(ensemble_test(skills, 5, reference="hand_ensemble", path_draws=True).flagged)
    assert naive / trials > 0.25  # measured 21 of 60; counted: 3 of 60
    assert counted / trials <= 0.1


def test_a_real_difference_beyond_the_path_errors_spread_is_still_flagged_with_path_draws():
    rng = np.random.default_rng(32)
    skills = _path_drawn_runs(rng, 0.2)
    skills[2].wrench_tcp[:5, :, 1] += 2.0  # the robot pulls 2 N harder in skill 2
    test = ensemble_test(skills, 5, reference="hand_ensemble", path_draws=True)
    assert [s.index for s in test.flagged] == [2]
    fy = {e.feature: e for e in test.skills[2].effects}["fy_mean"]
    widen = 3.182446 / 1.96  # Student's 95 % bound on 3 degrees of freedom over the normal's
    assert fy.measurement_sd == pytest.approx(widen * np.std(fy_reference(skills[2]), ddof=1), rel=1e-5)


def fy_reference(skill):
    return skill.wrench_tcp[5:, :, 1].mean(axis=1)


def test_regression_a_perturbed_run_stopped_by_the_plain_replays_own_reflex_is_not_listed_as_failing_alone():
    """Seed 12700's third three-clip demo: every robot run tripped the reflex at robot 56.72 s, and the verdict
    listed the perturbed runs as having "failed where this one did not". A run's reflex is its own failure only
    where it comes before the plain replay's (or the plain replay had none)."""
    from types import SimpleNamespace

    from tacumi_transfer.compare.api import _member_failures

    def run(*times: float):
        return SimpleNamespace(record=SimpleNamespace(reflexes=[
            ReflexRecord(time=t, arm="left", quantity="force z", value=20.1, threshold=20.0) for t in times]))

    plain = run(56.72).record.reflexes
    assert _member_failures([], [run(56.72), run(56.75), run(56.65)], [], plain) == []
    early = _member_failures([], [run(56.72), run(30.0)], [], plain)
    assert early == ["run 2: Franka's reflex (left force z +20.1) at robot 30.00 s"]
    assert len(_member_failures([], [run(56.72)], [], [])) == 1  # the plain replay went through: its own failure
