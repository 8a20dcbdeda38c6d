"""A rig's calibration faults pooled over its demos: the random-effects pool, the rig's reasons, and the dataset's
answer that carries them (tacumi_transfer.compare.rig, tacumi_transfer.stats.random_effects_pool)."""

from __future__ import annotations

import numpy as np
import pytest

from tacumi_transfer.compare.rig import pool_effect, rig_faults, with_rig
from tacumi_transfer.stats import random_effects_pool


def _scale(value: float, half: float) -> dict:
    return {"feature": "force_scale", "text": "force scale", "unit": "x", "value": value,
            "ci": [value - half, value + half], "robot_mean": value, "reference_mean": 1.0, "tolerance": 0.1,
            "p_value": 0.5, "measurement_sd": 0.02, "identifiable": True}


def test_the_random_effects_interval_covers_the_common_effect_at_its_level_with_five_differing_demos():
    # five studies, each off the common effect by its own draw (tau) and measured with its own error: the
    # Hartung-Knapp interval holds its 95 %, where DerSimonian-Laird's normal interval falls short
    rng = np.random.default_rng(12200)
    tau, k, trials, hk, dl = 0.06, 5, 2000, 0, 0
    for _ in range(trials):
        s = rng.uniform(0.02, 0.08, k)
        y = 1.0 + rng.normal(0, tau, k) + rng.normal(0, s)
        value, lo, hi, tau_hat = random_effects_pool(y, s)
        hk += lo <= 1.0 <= hi
        ws = 1.0 / (s**2 + tau_hat**2)
        dl += abs(value - 1.0) <= 1.96 / np.sqrt(ws.sum())
    assert hk / trials >= 0.93
    assert dl / trials < hk / trials - 0.03


def test_the_between_study_sd_is_recovered_from_many_studies_and_is_zero_for_identical_ones():
    rng = np.random.default_rng(12201)
    s = rng.uniform(0.02, 0.05, 400)
    y = 0.3 + rng.normal(0, 0.07, 400) + rng.normal(0, s)
    value, lo, hi, tau = random_effects_pool(y, s)
    assert tau == pytest.approx(0.07, rel=0.15) and lo < 0.3 < hi and hi - lo < 0.03
    value, lo, hi, tau = random_effects_pool(np.full(4, 2.0), np.full(4, 0.1))
    assert value == pytest.approx(2.0) and tau == 0.0
    # identical studies: the fixed-effect interval with Student's t on 3 degrees of freedom
    assert hi - value == pytest.approx(3.182446 * 0.1 / 2.0, rel=1e-5)
    one = random_effects_pool(np.array([1.2]), np.array([0.1]))
    assert one == pytest.approx((1.2, 1.2 - 0.196, 1.2 + 0.196, 0.0), abs=1e-4)
    with pytest.raises(ValueError):
        random_effects_pool(np.array([1.0, np.nan]), np.array([0.1, 0.1]))


def test_a_gain_no_demo_can_name_alone_is_named_once_the_rigs_demos_are_pooled():
    # each demo's interval reaches below the 1.1 tolerance (none names it), yet all five read about 1.3
    rng = np.random.default_rng(12202)
    demos = [[_scale(1.3 + rng.normal(0, 0.05), 0.22)] for _ in range(5)]
    assert all(d[0]["ci"][0] < 1.1 for d in demos)
    rig = rig_faults(demos)
    pooled = rig.effects["force_scale"]
    assert pooled.named and pooled.ci[0] > 1.1 and pooled.demos == 5
    assert [k for k, _ in rig.reasons] == ["force_scale"] and "pooled over 5 demos" in rig.reasons[0][1]
    # the true calibration: the demos' own grips differ (sd 0.08) about 1, and nothing is named
    true = rig_faults([[_scale(1.0 + rng.normal(0, 0.08), 0.2)] for _ in range(5)])
    assert not true.effects["force_scale"].named and true.reasons == []
    # too few demos to pool: nothing is estimated
    assert rig_faults(demos[:2]).effects == {}
    assert pool_effect([_scale(1.3, 0.1)]) is None


def test_a_rig_fault_caps_a_demos_transfer_at_marginal_after_its_failed_events_and_before_its_forces():
    rig = rig_faults([[_scale(1.3 + 0.01 * i, 0.15)] for i in range(5)])
    assert rig.reasons
    ok = {"overall": "transfers", "reasons": ["every task event re-enacted, no cell limit, no calibration fault",
                                              "no skill's forces differ from the reference beyond tolerance"],
          "faults": []}
    got = with_rig(ok, rig)
    assert got["overall"] == "marginal" and got["own_overall"] == "transfers"
    assert got["faults"] == ["rig_force_scale"] and got["reasons"][0].startswith("over the dataset")
    assert got["reasons"][1].startswith("no skill's forces differ")
    failed = {"overall": "does_not_transfer", "reasons": ["left grasp at demo 3.00 s: missed", "2 of 9 skills ..."],
              "faults": ["event", "forces"]}
    got = with_rig(failed, rig)
    assert got["overall"] == "does_not_transfer" and got["faults"] == ["event", "rig_force_scale", "forces"]
    assert got["reasons"][0] == failed["reasons"][0]
    assert with_rig(ok, rig_faults([[_scale(1.0, 0.1)] for _ in range(5)])) is ok


def _synthetic_demo_wrench(rng, delta_kg: float, noise_n: float = 0.02, seconds: float = 12.0, rate: float = 200.0):
    """A DemoWrench whose free force is ``delta_kg`` times a smooth regressor plus slowly varying noise."""
    from tacumi_transfer.compare.demo_wrench import DemoWrench
    from tacumi_transfer.sync.resample import zero_phase_lowpass

    t = np.arange(0.0, seconds, 1.0 / rate)
    r = zero_phase_lowpass(rng.normal(0.0, 1.0, (len(t), 3)), rate, 1.0) * 2.0
    noise = zero_phase_lowpass(rng.normal(0.0, 1.0, (len(t), 3)), rate, 2.0)
    noise *= noise_n / noise.std()
    wrench = np.zeros((len(t), 6))
    wrench[:, :3] = delta_kg * r + noise
    return DemoWrench(t, wrench, np.zeros(len(t), bool), rate, wrench_G=wrench, payload_per_kg_G=r,
                      free=np.ones(len(t), bool))


def test_the_payload_check_recovers_the_mass_error_and_its_interval_covers_it_under_slowly_varying_noise():
    from tacumi_transfer.compare.payload import payload_check

    rng = np.random.default_rng(12203)
    covered, trials = 0, 200
    for _ in range(trials):
        check = payload_check(_synthetic_demo_wrench(rng, -0.16), 0.96)
        covered += check.ci_kg[0] <= -0.16 <= check.ci_kg[1]
    assert covered / trials >= 0.92
    check = payload_check(_synthetic_demo_wrench(rng, -0.16), 0.96)
    assert check.delta_kg == pytest.approx(-0.16, abs=0.03) and check.named
    assert check.tolerance_kg == pytest.approx(0.096)
    assert "lighter than the calibrated 0.960 kg" in check.sentence()
    assert not payload_check(_synthetic_demo_wrench(rng, 0.0), 0.8).named
    short = _synthetic_demo_wrench(rng, -0.16, seconds=1.5)  # under two free seconds: nothing to say
    assert payload_check(short, 0.96) is None


def test_the_rig_pools_the_demos_payload_checks_and_names_what_no_demo_could_alone():
    rng = np.random.default_rng(12204)
    checks = []
    for _ in range(5):  # each demo reads about -0.12 kg with an interval reaching inside the 0.096-kg tolerance
        d = -0.13 + rng.normal(0, 0.01)
        checks.append({"delta_kg": d, "ci_kg": [d - 0.07, d + 0.07], "calibrated_kg": 0.96, "tolerance_kg": 0.096,
                       "blocks": 10, "free_s": 10.0, "signal_rms": 0.1, "named": False})
    assert all(c["ci_kg"][1] > -0.096 for c in checks)
    rig = rig_faults([], None, checks)
    assert rig.effects["payload"].named and [k for k, _ in rig.reasons] == ["payload"]
    assert "calibrate ft" in rig.reasons[0][1]
