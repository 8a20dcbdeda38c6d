"""The F/T mount error from paired demo and replay wrenches: recovered when observable, refused when not."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tacumi_transfer.compare.api import sensor_mounting_error
from tacumi_transfer.compare.mount import MountOptions, estimate_mount, mount_samples, pooled_mount_estimate
from tacumi_transfer.robots import default_gripper
from tacumi_transfer.wrench import map_wrench

GRIPPER = default_gripper()
T_TCP_G = GRIPPER.T("tcp", "ft_sensor")
T_TCP_R = GRIPPER.T("tcp", "handle")
FAST = MountOptions(bootstrap=60)


def _contact(rng, n=2000, spread=1.5, along=(0.0, -1.5, 0.3)):
    """Contact wrenches about the TCP (TCP frame): a cable pulling mostly ``along``, varying by ``spread``."""
    f = np.asarray(along) + rng.normal(0, spread, (n, 3))
    tau = rng.normal(0, 0.004, (n, 3))
    return np.concatenate([f, tau], axis=1), np.arange(n) * 0.01


def _readings(w_tcp, rng, noise=(0.02, 0.0005)):
    """What the demo's sensor {G} reads and what the replay's wrist {R} reads for the same contact."""
    scale = np.array([noise[0]] * 3 + [noise[1]] * 3)
    demo_G = map_wrench(np.linalg.inv(T_TCP_G), w_tcp) + rng.normal(0, 1, w_tcp.shape) * scale
    replay_R = map_wrench(np.linalg.inv(T_TCP_R), w_tcp) + rng.normal(0, 1, w_tcp.shape) * scale
    return demo_G, replay_R


@pytest.mark.parametrize("seed", [0, 1])
def test_the_correction_of_an_injected_mount_error_is_recovered(seed):
    rng = np.random.default_rng(seed)
    w, t = _contact(rng)
    demo_G, replay_R = _readings(w, rng)
    E = sensor_mounting_error(5.0, 0.010, "z")
    est = estimate_mount(mount_samples(demo_G, replay_R, T_TCP_G @ E, T_TCP_R, t), FAST)
    C = np.linalg.inv(E)
    assert est.identifiable
    np.testing.assert_allclose(est.rotation_deg, Rotation.from_matrix(C[:3, :3]).as_rotvec(degrees=True), atol=0.2)
    np.testing.assert_allclose(est.offset_mm, C[:3, 3] * 1e3, atol=0.5)


def test_a_right_mount_gives_an_interval_around_zero():
    rng = np.random.default_rng(3)
    w, t = _contact(rng)
    est = estimate_mount(mount_samples(*_readings(w, rng), T_TCP_G, T_TCP_R, t), FAST)
    assert est.identifiable
    for lo, hi in est.rotation_ci_deg:
        assert lo <= 0.0 <= hi and hi - lo < 1.0
    for lo, hi in est.offset_ci_mm:
        assert lo <= 0.0 <= hi and hi - lo < 2.0


def test_forces_along_one_direction_leave_the_rotation_about_it_not_identifiable():
    rng = np.random.default_rng(4)
    w, t = _contact(rng, spread=0.0, along=(0.0, -1.5, 0.0))
    w[:, :3] *= rng.uniform(0.7, 1.3, (len(w), 1))  # magnitude varies, direction never does
    est = estimate_mount(mount_samples(*_readings(w, rng), T_TCP_G, T_TCP_R, t), FAST)
    assert not est.identifiable and "not identifiable" in est.note
    assert None in est.rotation_deg or None in est.offset_mm


def test_too_few_agreeing_samples_say_not_identifiable_instead_of_a_number():
    rng = np.random.default_rng(5)
    w, t = _contact(rng, n=100)
    est = estimate_mount(mount_samples(*_readings(w, rng), T_TCP_G, T_TCP_R, t), FAST)
    assert not est.identifiable and est.rotation_deg == [None] * 3 and "usable samples" in est.note


def test_samples_where_the_replay_pulls_much_harder_carry_no_weight():
    """An embodiment difference (the replay's cable pulling 60 % harder) is gated out, not read as a frame error."""
    rng = np.random.default_rng(6)
    w, t = _contact(rng)
    demo_G, replay_R = _readings(w, rng)
    replay_R[:600] *= 1.6
    est = estimate_mount(mount_samples(demo_G, replay_R, T_TCP_G, T_TCP_R, t), FAST)
    assert est.identifiable and max(abs(v) for v in est.rotation_deg) < 0.3


def test_pooling_demos_narrows_the_interval():
    rng = np.random.default_rng(7)
    parts = []
    for _ in range(4):
        w, t = _contact(rng, n=600)
        parts.append(mount_samples(*_readings(w, rng, noise=(0.08, 0.002)), T_TCP_G, T_TCP_R, t))
    one = estimate_mount(parts[0], FAST)
    pooled = pooled_mount_estimate(parts, FAST)
    width = lambda e: max(hi - lo for lo, hi in e.rotation_ci_deg)  # noqa: E731
    assert pooled.samples > 3 * one.samples and width(pooled) < width(one)


def test_an_offset_across_a_pull_through_the_tcp_reads_as_a_tilt_of_the_sensor_and_is_not_identifiable():
    """The cable task's limit: with the pull along y through the TCP, 10 mm along the sensor's x reads
    like a 3.7-deg tilt about its y (its origin sits 153 mm behind the TCP), which that pull cannot see."""
    rng = np.random.default_rng(8)
    w, t = _contact(rng, n=3000, spread=0.0, along=(0.0, -1.5, 0.0))
    w[:, :3] *= rng.uniform(0.5, 1.5, (len(w), 1))  # magnitude varies, direction never does
    demo_G, replay_R = _readings(w, rng)
    lever = -T_TCP_G[2, 3]
    offset = sensor_mounting_error(0.0, 0.010, "z")
    tilt = np.eye(4)
    tilt[:3, :3] = Rotation.from_rotvec([0.0, 0.010 / lever, 0.0]).as_matrix()
    believed = {name: map_wrench(T_TCP_G @ E, demo_G) for name, E in (("offset", offset), ("tilt", tilt))}
    effect = np.abs(believed["offset"] - map_wrench(T_TCP_G, demo_G)).max(axis=0)
    apart = np.abs(believed["offset"] - believed["tilt"]).max(axis=0)
    assert lever == pytest.approx(0.153, abs=0.002)
    assert effect[5] > 0.01 and apart[5] < 0.1 * effect[5]  # the offset's torque about z is the tilt's
    assert apart[:3].max() < 0.01  # of a 0.75-2.25 N pull: neither moves a force along y
    est = estimate_mount(mount_samples(demo_G, replay_R, T_TCP_G @ offset, T_TCP_R, t), FAST)
    assert est.offset_mm[0] is None and est.rotation_deg[1] is None and "offset along x" in est.note


@pytest.mark.parametrize("seed", [5, 6])
def test_a_demo_side_bias_within_its_stated_error_is_not_read_as_a_mount_rotation(seed):
    """Regression: a MuJoCo demo whose physics the robot re-enacts to 0.3 deg asked for a +4.7 deg correction
    (interval +4.3 to +5.4) with the true mount: its sensor chain's 0.1 N error across a 1 N pull reads as a
    rotation. Given the error's size, the interval covers zero; without it, the same samples raise the alarm."""
    rng = np.random.default_rng(seed)
    w, t = _contact(rng, n=500, spread=0.25, along=(0.0, -1.0, 0.2))
    demo_G, replay_R = _readings(w, rng)
    sd = np.array([0.1, 0.1, 0.1, 0.004, 0.004, 0.004])
    demo_G = demo_G + np.array([0.1, 0.0, -0.1, 0.0, 0.0, 0.0])  # one slowly varying error over the pull
    exact = estimate_mount(mount_samples(demo_G, replay_R, T_TCP_G, T_TCP_R, t), FAST)
    stated = estimate_mount(mount_samples(demo_G, replay_R, T_TCP_G, T_TCP_R, t, demo_bias_sd_G=sd), FAST)
    def excludes_zero(est):
        return any(lo is not None and (lo > 1.0 or hi < -1.0) for lo, hi in est.rotation_ci_deg)
    assert excludes_zero(exact)
    assert not excludes_zero(stated)
    assert stated.rotation_deg_raw == pytest.approx(exact.rotation_deg_raw)  # the estimate itself is unchanged


def test_the_interval_of_a_six_block_demo_covers_the_true_mount_as_often_as_it_claims():
    """Regression: a percentile block bootstrap over the 6 one-second blocks of a one-clip demo's usable samples
    gives the plug-in variance with 5 degrees of freedom, so its 95 % interval is too narrow (two MuJoCo demos
    with the true mount: -6.0 deg, interval -9.9 to -1.5, and -7.3 deg). Each block here carries its own
    slowly varying error; the widened intervals cover the true (zero) rotation in at least 90 % of 120 (40 demos,
    3 axes; measured: 92.5 %, and 83 % unwidened)."""
    covered = 0
    for seed in range(40):
        rng = np.random.default_rng(100 + seed)
        w, t = _contact(rng, n=300, spread=0.4, along=(0.0, -1.2, 0.3))
        t = t * 2.0  # 6 s: six blocks
        demo_G, replay_R = _readings(w, rng)
        block_error = rng.normal(0.0, 0.08, (6, 6)) * np.array([1, 1, 1, 0.03, 0.03, 0.03])
        demo_G = demo_G + block_error[np.minimum((t // 1.0).astype(int), 5)]
        est = estimate_mount(mount_samples(demo_G, replay_R, T_TCP_G, T_TCP_R, t), FAST)
        covered += sum(lo <= 0.0 <= hi for lo, hi in est.rotation_ci_deg)
    assert covered >= 108


def test_a_demo_side_drift_bow_within_its_stated_size_is_not_read_as_a_mount_rotation():
    """Regression: the mount's error draws held one constant per stretch, but the drift between re-tares bows
    across a hold (:func:`.ft_tare.drift_gap_error`), and a bow the constant misses read as 7 deg (seed 8200,
    episode 4, true mount; -0.3 deg with an exact sensor). Given the bow, the interval covers zero."""
    rng = np.random.default_rng(7)
    w, t = _contact(rng, n=800, spread=0.25, along=(0.0, -1.0, 0.2))
    demo_G, replay_R = _readings(w, rng)
    shape = np.sin(np.pi * (t - t[0]) / (t[-1] - t[0]))[:, None]
    bow = shape * np.array([0.2, 0.0, -0.2, 0.0, 0.0, 0.0])
    demo_G = demo_G + bow
    sd = np.array([0.02, 0.02, 0.02, 0.001, 0.001, 0.001])
    bare = estimate_mount(mount_samples(demo_G, replay_R, T_TCP_G, T_TCP_R, t, demo_bias_sd_G=sd), FAST)
    given = estimate_mount(mount_samples(demo_G, replay_R, T_TCP_G, T_TCP_R, t, demo_bias_sd_G=sd,
                                         demo_bow_G=bow), FAST)
    def excludes_zero(est):
        return any(lo is not None and (lo > 1.0 or hi < -1.0) for lo, hi in est.rotation_ci_deg)
    assert excludes_zero(bare) and not excludes_zero(given)


def test_regression_a_larger_mount_error_is_named_where_a_smaller_one_was_not_hidden_as_not_identifiable():
    """Fresh seed 13000's third three-clip MuJoCo demo (episode 2) named a 5-deg mount error about x (-7.3 deg)
    and called 10 and 15 deg "not identifiable" (intervals -17.8 to -6.5, -22.8 to -11.1): a larger error spreads
    the samples a few degrees more, past a fixed 2-deg bound. The bound now grows with the component (half its
    size), while noise about a right mount is still never given a number."""
    from dataclasses import replace

    from tacumi_transfer.compare.verdict import mount_fault

    fixed = replace(FAST, max_ci_relative=0.0)  # the bound before
    for deg in (0.0, 12.0):
        rng = np.random.default_rng(7)
        w, t = _contact(rng)
        demo_G, replay_R = _readings(w, rng)
        # a slowly varying disagreement (0.3 N, 3.7-s period) widens every component's interval to 2-2.4 deg
        replay_R[:, :3] += 0.3 * np.stack([np.sin(2 * np.pi * t / 3.7 + ph) for ph in rng.uniform(0, 6.3, 3)], 1)
        samples = mount_samples(demo_G, replay_R, T_TCP_G @ sensor_mounting_error(deg, 0.0, "z"), T_TCP_R, t)
        now, before = estimate_mount(samples, FAST), estimate_mount(samples, fixed)
        lo, hi = now.rotation_ci_deg[2]
        assert before.rotation_deg[2] is None and mount_fault(before) is None
        if deg == 0.0:
            assert now.rotation_deg[2] is None and mount_fault(now) is None and lo < 0.0 < hi
        else:
            assert now.rotation_deg[2] == pytest.approx(-deg, abs=0.6) and lo < -deg < hi
            assert "rotation about z" in mount_fault(now)


def test_regression_saved_mount_samples_keep_the_drift_bow_so_a_pooled_estimate_is_as_wide_as_in_memory(tmp_path):
    """The samples `compare` saves beside each report (what a dataset's pooled estimate and the rig benchmark read)
    dropped ``demo_bow_G``: an ensemble comparison's estimate, re-fitted from the file, drew no drift bow and its
    intervals came out narrower than the comparison's own."""
    from dataclasses import replace

    from tacumi_transfer.compare.dataset import load_mount_samples, save_mount_samples

    rng = np.random.default_rng(8)
    w, t = _contact(rng)
    samples = mount_samples(*_readings(w, rng), T_TCP_G, T_TCP_R, t, demo_bias_sd_G=np.full(6, 0.02),
                            demo_bow_G=0.1 * np.sin(t / 4.0)[:, None] * np.ones(6))
    save_mount_samples(tmp_path / "s.npz", {"calibrated": samples, "plain": replace(samples, demo_bow_G=None)})
    loaded = load_mount_samples(tmp_path / "s.npz")
    np.testing.assert_array_equal(loaded["calibrated"].demo_bow_G, samples.demo_bow_G)
    assert loaded["plain"].demo_bow_G is None
    again, before = estimate_mount(loaded["calibrated"], FAST), estimate_mount(samples, FAST)
    assert again.rotation_ci_deg == before.rotation_ci_deg and again.offset_ci_mm == before.offset_ci_mm
    lost = estimate_mount(loaded["plain"], FAST)  # what the file gave before: no bow drawn, a narrower interval
    assert sum(hi - lo for lo, hi in lost.rotation_ci_deg) < sum(hi - lo for lo, hi in again.rotation_ci_deg)


def _coupled_demo(rng, deg=8.0, axis="x", mass=0.8, follow=0.6):
    """A demo whose believed sensor frame is off by ``deg`` about ``axis``, so that its payload compensation turned
    too: the contact wrench it reports is the true one less ``M theta_C`` (``theta_C`` the correction's rotation
    vector in {G}), with ``M`` the per-radian turn of a payload whose per-kilogram force ``r`` follows the contact
    force (the hand tilts as the cable pulls; ``follow`` m/s^2 per N) plus a slow swing. Returns the samples, with
    and without the coupling's jacobian, and ``theta_C`` in degrees."""
    w, t = _contact(rng, spread=0.6, along=(0.0, -1.0, 0.3))
    demo_G, replay_R = _readings(w, rng)
    E = sensor_mounting_error(deg, 0.0, axis)
    theta_C = Rotation.from_matrix(np.linalg.inv(E)[:3, :3]).as_rotvec()
    r = follow * demo_G[:, :3] + 0.5 * np.sin(np.stack([t / 3.0, t / 5.0, t / 7.0], axis=1))
    com = np.array([0.0, 0.0, 0.05])
    S = np.stack([np.cross(r, e) for e in np.eye(3)], axis=2)  # [r]x, column k = r x e_k
    M_f = -mass * S  # d(m theta x r)/d(theta): what the true frame's compensation would add back
    M = np.concatenate([M_f, np.cross(com, M_f, axisa=0, axisb=1, axisc=1)], axis=1)
    reported_G = demo_G - M @ theta_C
    coupled = mount_samples(reported_G, replay_R, T_TCP_G @ E, T_TCP_R, t, demo_jacobian_G=M)
    return coupled, np.degrees(theta_C)


def test_a_mount_error_that_also_turned_the_payload_compensation_is_recovered_with_the_coupling():
    """A wrong mount turns the payload's weight and inertia in the believed frame as well as the contact; where the
    hand's tilt follows the cable's pull, that turn reads as more (or less) rotation than the mount's. The coupled
    fit models it (:attr:`.demo_wrench.DemoWrench.mount_jacobian_G`) and recovers the correction; the fit without
    it is off by degrees."""
    coupled, expected = _coupled_demo(np.random.default_rng(11))
    est = estimate_mount(coupled, FAST)
    plain = estimate_mount(coupled, MountOptions(bootstrap=60, payload_coupling=False))
    np.testing.assert_allclose(est.rotation_deg_raw, expected, atol=0.3)
    assert abs(plain.rotation_deg_raw[0] - expected[0]) > 1.5
    lo, hi = est.rotation_ci_deg[0]
    assert lo <= expected[0] <= hi


def test_with_the_coupling_a_rotation_the_contact_cannot_see_is_held_and_reported_not_identifiable():
    """The payload's turn sees every rotation a little: where the forces never leave one direction, that little
    would set the rotation about it by tens of degrees. It is held at zero instead, and the rotation about it and
    the offset it trades with (the sensor's origin swings about the TCP) are reported not identifiable."""
    rng = np.random.default_rng(12)
    w, t = _contact(rng, spread=0.0, along=(0.0, -1.5, 0.0))
    w[:, :3] *= rng.uniform(0.7, 1.3, (len(w), 1))  # magnitude varies, direction (TCP y) never does
    demo_G, replay_R = _readings(w, rng)
    M = np.broadcast_to(0.1 * rng.normal(size=(1, 6, 3)), (len(w), 6, 3)).copy()
    est = estimate_mount(mount_samples(demo_G, replay_R, T_TCP_G, T_TCP_R, t, demo_jacobian_G=M), FAST)
    R = T_TCP_G[:3, :3]
    along_y_in_G = np.argmax(np.abs(R.T @ np.array([0.0, 1.0, 0.0])))
    assert est.rotation_deg[along_y_in_G] is None
    swing = np.argmax(np.abs(R.T @ np.cross([0.0, 1.0, 0.0], T_TCP_G[:3, 3])))
    assert est.offset_mm[swing] is None
    assert abs(est.rotation_deg_raw[along_y_in_G]) < 1e-3  # held, not roaming


def test_saved_mount_samples_keep_the_payload_coupling(tmp_path):
    from tacumi_transfer.compare.dataset import load_mount_samples, save_mount_samples

    coupled, _ = _coupled_demo(np.random.default_rng(13))
    save_mount_samples(tmp_path / "s.npz", {"injected": coupled})
    loaded = load_mount_samples(tmp_path / "s.npz")["injected"]
    np.testing.assert_array_equal(loaded.demo_jacobian_G, coupled.demo_jacobian_G)
    assert estimate_mount(loaded, FAST).rotation_deg_raw == estimate_mount(coupled, FAST).rotation_deg_raw


def test_regression_the_ensembles_mount_samples_draw_the_drift_bow_once():
    """The demo's total measurement sd holds the drift bow's RMS; the ensemble's mount samples drew it as a
    constant beside the bow itself, counting the drift twice. Beside a bow they now carry the free-stretch sd."""
    from tacumi_transfer.calibration.rig import RigCalibration
    from tacumi_transfer.compare.api import ensemble_mount_samples
    from tacumi_transfer.compare.ensemble import SkillTrace

    rng = np.random.default_rng(14)
    t = np.arange(200) * 0.02
    trace = SkillTrace(0, "pull", 0.0, 4.0, t, rng.normal(size=(3, 200, 6)), np.zeros((200, 3)),
                       reference_bow_G=0.05 * np.ones((200, 6)))
    total, free = np.full(6, 0.05), np.full(6, 0.03)
    rig = RigCalibration(np.eye(4), np.eye(4))
    with_bow = ensemble_mount_samples([trace], 1, rig, total, free)
    np.testing.assert_array_equal(with_bow.demo_bias_sd_G, free)
    assert with_bow.demo_bow_G is not None
    trace.reference_bow_G = None
    np.testing.assert_array_equal(ensemble_mount_samples([trace], 1, rig, total, free).demo_bias_sd_G, total)


def test_the_mount_jacobian_is_the_derivative_of_the_payload_wrench():
    """``payload_mount_jacobian`` against the payload wrench evaluated in a frame turned by 1 deg about each axis,
    on a swinging, tilting path: the first-order turn of the compensation, to 2 %."""
    from tacumi_transfer.compare.demo_wrench import payload_mount_jacobian
    from tacumi_transfer.wrench import payload_wrench

    payload = GRIPPER.payload("ft_sensor")
    t = np.arange(3000) * 1e-3
    T = np.repeat(np.eye(4)[None], len(t), axis=0)
    T[:, :3, :3] = Rotation.from_rotvec(np.stack([0.6 * np.sin(2 * t), 0.4 * np.cos(3 * t), 0.2 * t], 1)).as_matrix()
    T[:, :3, 3] = np.stack([0.1 * np.sin(4 * t), 0.05 * t ** 2, 0.02 * np.cos(5 * t)], 1)
    load = payload_wrench(payload, T, 1e-3)
    J = payload_mount_jacobian(payload, T, 1e-3, load)
    for k in range(3):
        C = np.eye(4)
        C[:3, :3] = Rotation.from_rotvec(np.radians(1.0) * np.eye(3)[k]).as_matrix()
        change = -(payload_wrench(payload, T @ C, 1e-3) - load)[5:-5]
        predicted = (J @ (np.radians(1.0) * np.eye(3)[k]))[5:-5]
        assert np.sqrt(np.mean((change - predicted) ** 2)) < 0.02 * np.sqrt(np.mean(change ** 2)), k
