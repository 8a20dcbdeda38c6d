"""The F/T mount's calibration error estimated from wrenches: demo against replay, where they agree.

The demo's sensor reads ``w_G`` in its frame {G}; the pipeline maps it into the robot's
wrist frame {R} through the believed mount ``T_R_G``. If the mount is off, the true one is
``T_R_G C`` with a correction ``C = (R_c, p_c)`` ({G} axes). Both wrenches are compared in the
TCP frame (the demo's through the believed ``T_tcp_G``, the replay's through the gripper's
exact ``T_tcp_R``): there the correction is ``C_tcp = T_tcp_G C T_tcp_G^-1`` and

    f_r = R f_d,      tau_r = R tau_d + p x (R f_d)        (d: demo, r: replay; (R, p) = C_tcp)

A rotation preserves force magnitudes; an offset shows in torque against force. Torques are
taken about the TCP, near where the cable pulls, because about the sensor origin (0.1-0.2 m
away) every few-percent difference in force magnitude between the runs adds a torque
``r x df`` that an offset ``p`` of centimetres would have to explain. Only
samples where the replay re-enacts the demo carry weight: before the first failed task
event, both forces above ``min_force_n`` and their magnitudes within
``magnitude_tolerance`` of each other (where the cable pulls harder in one run, its
direction differs for reasons no frame explains). ``C`` minimises the weighted residuals of
both equations (force in N, torque scaled by ``torque_scale_m``) by Gauss-Newton on
``(rotation vector, offset)``, with Tukey weights re-fitted on the residuals (an embodiment
difference is inconsistent from skill to skill; a mount error is the same everywhere).

Uncertainty: a block bootstrap over time (blocks of ``block_s`` seconds keep the
correlation of neighbouring samples) gives a 95 % interval per component, widened for the
few blocks a short demo has (:func:`tacumi_transfer.stats.small_sample_widening`). The bootstrap alone
treats the demo's wrench as exact, yet what its sensor chain leaves (payload compensation from
tracked poses, drift between re-tares) is a slowly varying error that a rotation absorbs: at the
cable's 1 N, 0.1 N across the pull reads as 6 deg. Measured on a MuJoCo demo whose physics the
robot re-enacts to 0.3 deg (seed 5100, episode 0): the demo's measured force 7.9 deg from its own
truth, and the estimate asked for +4.7 deg (interval +4.3 to +5.4) with the true calibration.
So where the demo gives its error's size (``demo_bias_sd_G``:
:attr:`.demo_wrench.DemoWrench.measurement_sd_G`), each bootstrap replicate
also adds to the demo side one constant error per contiguous stretch of samples, drawn with that
sd per {G} axis, and, where given (``demo_bow_G``), the drift's bow between re-tares scaled by one
standard normal per axis: a parametric bootstrap of the measurement's own error. Without the bow,
a demo with the true mount read -7.3 deg about x (seed 8200, episode 4; -0.3 deg from the same
demo with an exact sensor). A component is
**not identifiable** when its interval from the samples alone is wider than ``max_ci_deg`` /
``max_ci_mm`` (the forces never leave one direction, say: then the rotation about it and the
offset along it are unobservable); the estimate then says so instead of giving a number. The bound
grows with the component (``max_ci_relative`` of its size): a larger mount error also turns the
payload's weight in the believed sensor frame (0.68 N for the 0.8-kg payload at 5 deg), which the
re-tares absorb only in part, so the samples alone spread a 10-15 deg rotation a few degrees more
than a small one, and a fixed 2-deg bound hid the large errors it had named at 5 deg (fresh seed
13000, episode 2: about x -7.3 deg named at 5 deg, then "not identifiable" at 10 and 15 deg with
intervals of -17.8 to -6.5 and -22.8 to -11.1 deg). Refitted on the saved samples of 15 three-clip
MuJoCo demos (seeds 12500-12900; files that then lacked the drift bow, so both bounds read them
alike), the fixed bound named a 10-deg error about x on 8 and a 15-deg one on 9, the relative bound
on 12 and 15, and the true mount on none with either.

**The payload compensation turns with the mount.** The demo's chain removed the payload's weight and inertia
in the believed frame, so a wrong mount leaves ``-(payload(T C) - payload(T))`` in the demo's contact wrench
besides turning the contact itself; what the re-tares keep of it is linear in the correction's rotation vector
to first order (:attr:`.demo_wrench.DemoWrench.mount_jacobian_G`, ``J``). The fit therefore compares the replay
with the demo compensated in the candidate frame, ``d + J theta`` (``payload_coupling``). Without it, what the
believed frame left of the payload read as a rotation of its own wherever the hand's tilt followed the cable's
pull: refitted on three-clip MuJoCo demos' ensemble samples (seeds 12500-12900), a 10-deg error about z read
-4.5 to -33 deg on the first 12 (named on 1) and -8.0 to -12.4 deg with the coupling; over all 15 with it, mean
-10.05 deg, sd 1.13 (named on 7), and the rotation about x read -5.09 deg on average for 5 deg (sd 1.28) and
-0.09 deg for the true mount (sd 1.27).
The coupling sees every rotation a little (about 0.1 N/rad), so where the contact is blind to one (its force
information below ``blind_ratio`` of the largest) that little would set it, by tens of degrees in the bootstrap,
and the linear coupling's error would leak into the rest: such directions are held at zero, and the {G}
components along them, and the offsets they trade with, are reported not identifiable.

In the cable task the pull runs along the pads (y) through the TCP, so besides the rotation
about y and the offset along y, the sensor's offset along x cannot be told either: {G} sits
153 mm behind the TCP along z, so a rotation of the sensor about its y axis moves its origin
along x relative to the TCP by 153 mm per radian (10 mm for 3.7 deg). The wrenches fix the
TCP's x offset, the sum of the two, and barely see the rotation, so they cannot split it.

Several demos pool their usable samples (:func:`pooled_mount_estimate`): the same mount
serves every demo of a rig.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..stats import small_sample_widening, widened_percentiles
from ..wrench import map_wrench


@dataclass(frozen=True)
class MountOptions:
    min_force_n: float = 0.5
    magnitude_tolerance: float = 0.15
    torque_scale_m: float = 0.05
    """Torque residuals (Nm) are divided by this lever (m) to weigh like force residuals (N)."""
    block_s: float = 1.0
    bootstrap: int = 200
    max_ci_deg: float = 2.0
    max_ci_mm: float = 4.0
    max_ci_relative: float = 0.5
    """A component is identifiable where its samples-alone interval is no wider than ``max_ci_deg`` /
    ``max_ci_mm`` or this share of its own size, whichever is larger (module docstring)."""
    min_samples: int = 200
    payload_coupling: bool = True
    """Fit the correction with its effect on the demo's payload compensation (``demo_jacobian_G``, module
    docstring); False: treat what the believed frame left of the payload as measurement error."""
    blind_ratio: float = 0.01
    """With the coupling, rotation directions whose force information is below this share of the largest are held
    at zero (:func:`_blind_rotations`)."""
    blind_share: float = 0.05
    """A {G} component is unidentifiable where more than this share of a held direction lies along it."""
    iterations: int = 12
    seed: int = 0


@dataclass
class MountSamples:
    """Paired wrenches ``(N, 6)`` at the same instants in the (believed) TCP frame, and the believed ``T_tcp_G``."""

    demo_tcp: np.ndarray
    replay_tcp: np.ndarray
    time: np.ndarray
    """(N,) demo time (s), for the bootstrap blocks (pooled demos are offset so blocks never straddle two)."""

    T_tcp_G: np.ndarray = field(default_factory=lambda: np.eye(4))
    demo_bias_sd_G: np.ndarray = field(default_factory=lambda: np.zeros(6))
    """(6,) sd per {G} axis of the demo side's slowly varying measurement error (N, N m; zeros: exact), drawn
    into every bootstrap replicate (module docstring)."""
    demo_bow_G: np.ndarray | None = None
    """(N, 6) the demo side's drift-interpolation uncertainty per sample in {G}
    (:attr:`.demo_wrench.DemoWrench.drift_gap_G`), scaled by one ``N(0, 1)`` per axis in every replicate; or None."""
    demo_jacobian_G: np.ndarray | None = None
    """(N, 6, 3) how the demo's contact wrench in {G} moves per radian of the correction's rotation vector ({G}
    axes) through its payload compensation (:attr:`.demo_wrench.DemoWrench.mount_jacobian_G`); or None."""

    def jacobian_tcp(self) -> np.ndarray | None:
        """``(N, 6, 3)`` the demo wrench's move in the TCP frame per radian of ``C_tcp``'s rotation vector:
        ``theta_G = R_tcp_G^T theta_tcp``, and the wrench map is linear."""
        if self.demo_jacobian_G is None:
            return None
        T = np.asarray(self.T_tcp_G, float)
        cols = np.stack([map_wrench(T, self.demo_jacobian_G[:, :, k]) for k in range(3)], axis=2)
        return cols @ T[:3, :3].T

    def usable(self, options: MountOptions) -> np.ndarray:
        n_d = np.linalg.norm(self.demo_tcp[:, :3], axis=1)
        n_r = np.linalg.norm(self.replay_tcp[:, :3], axis=1)
        return ((n_d > options.min_force_n) & (n_r > options.min_force_n)
                & (np.abs(n_d - n_r) <= options.magnitude_tolerance * np.maximum(n_d, n_r)))

    @staticmethod
    def concatenate(parts: list[MountSamples]) -> MountSamples:
        offset, times = 0.0, []
        for p in parts:
            times.append(p.time - p.time.min() + offset)
            offset = times[-1].max() + 10.0
        bows = None if any(p.demo_bow_G is None for p in parts) else np.concatenate([p.demo_bow_G for p in parts])
        jacobians = (None if any(p.demo_jacobian_G is None for p in parts)
                     else np.concatenate([p.demo_jacobian_G for p in parts]))
        return MountSamples(np.concatenate([p.demo_tcp for p in parts]), np.concatenate([p.replay_tcp for p in parts]),
                            np.concatenate(times), parts[0].T_tcp_G,
                            np.sqrt(np.mean([np.asarray(p.demo_bias_sd_G) ** 2 for p in parts], axis=0)), bows,
                            jacobians)


@dataclass
class MountEstimate:
    rotation_deg: list[float | None]
    """Rotation vector of the correction ``R_c`` (deg, {G} axes); None where not identifiable."""
    offset_mm: list[float | None]
    """Offset ``p_c`` of the correction (mm, {G} axes); None where not identifiable."""
    rotation_ci_deg: list[list[float | None]]
    offset_ci_mm: list[list[float | None]]
    samples: int
    identifiable: bool
    note: str = ""
    rotation_deg_raw: list[float] = field(default_factory=list)
    offset_mm_raw: list[float] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"rotation_deg": self.rotation_deg, "offset_mm": self.offset_mm,
                "rotation_ci_deg": self.rotation_ci_deg, "offset_ci_mm": self.offset_ci_mm,
                "samples": self.samples, "identifiable": self.identifiable, "note": self.note,
                "convention": "correction C to apply to the F/T mount: T_R_G_true = T_R_G_believed C; "
                              "rotation vector and offset in the sensor frame {G}"}

    def correction(self) -> np.ndarray:
        """``C`` as a 4x4 (unidentifiable components left at zero)."""
        C = np.eye(4)
        C[:3, :3] = Rotation.from_rotvec(np.radians([v or 0.0 for v in self.rotation_deg])).as_matrix()
        C[:3, 3] = np.array([v or 0.0 for v in self.offset_mm]) * 1e-3
        return C


def components_text(values: list[float | None]) -> str:
    """``+0.12, n/a, -3.40``: an estimate's components, ``n/a`` where not identifiable."""
    return ", ".join("n/a" if v is None else f"{v:+.2f}" for v in values)


def mount_samples(demo_G: np.ndarray, replay_R: np.ndarray, T_tcp_G: np.ndarray, T_tcp_R: np.ndarray,
                  time: np.ndarray, demo_bias_sd_G: np.ndarray | None = None,
                  demo_bow_G: np.ndarray | None = None, demo_jacobian_G: np.ndarray | None = None) -> MountSamples:
    """Pair the demo's wrench in {G} (through the believed ``T_tcp_G``) with the replay's in {R} (through the
    exact ``T_tcp_R``), both in the TCP frame, torque about the TCP."""
    return MountSamples(map_wrench(T_tcp_G, demo_G), map_wrench(T_tcp_R, replay_R), np.asarray(time, float),
                        np.asarray(T_tcp_G, float),
                        np.zeros(6) if demo_bias_sd_G is None else np.asarray(demo_bias_sd_G, float),
                        None if demo_bow_G is None else np.asarray(demo_bow_G, float),
                        None if demo_jacobian_G is None else np.asarray(demo_jacobian_G, float))


def _to_sensor_frame(theta: np.ndarray, p: np.ndarray, T_tcp_G: np.ndarray) -> np.ndarray:
    """``C = T_tcp_G^-1 C_tcp T_tcp_G`` as (rotation vector deg, offset mm) in {G}."""
    C_tcp = np.eye(4)
    C_tcp[:3, :3] = Rotation.from_rotvec(theta).as_matrix()
    C_tcp[:3, 3] = p
    C = np.linalg.inv(T_tcp_G) @ C_tcp @ T_tcp_G
    return np.concatenate([Rotation.from_matrix(C[:3, :3]).as_rotvec(degrees=True), C[:3, 3] * 1e3])


def _skew(v: np.ndarray) -> np.ndarray:
    """(N, 3, 3) matrices ``[v]x`` with ``[v]x u = v x u``."""
    S = np.zeros((len(v), 3, 3))
    S[:, 0, 1], S[:, 0, 2] = -v[:, 2], v[:, 1]
    S[:, 1, 0], S[:, 1, 2] = v[:, 2], -v[:, 0]
    S[:, 2, 0], S[:, 2, 1] = -v[:, 1], v[:, 0]
    return S


def _fit(d: np.ndarray, r: np.ndarray, w: np.ndarray, options: MountOptions,
         B: np.ndarray | None = None, frozen: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton with Tukey re-weighting: the correction's rotation vector (rad) and offset (m); ``B`` (N, 6, 3)
    the demo wrench's payload coupling in the TCP frame (:meth:`MountSamples.jacobian_tcp`), or None; ``frozen``
    (3, 3) the projector onto rotation directions held at zero (:func:`_blind_rotations`), or None."""
    theta, p = np.zeros(3), np.zeros(3)
    s = options.torque_scale_m
    weights = w.copy()
    for it in range(options.iterations):
        R = Rotation.from_rotvec(theta).as_matrix()
        d_now = d if B is None else d + B @ theta  # the demo's wrench compensated in the candidate frame
        f = d_now[:, :3] @ R.T
        tau = d_now[:, 3:] @ R.T
        res_f = r[:, :3] - f
        res_t = (r[:, 3:] - tau - np.cross(p, f)) / s
        # The model linearised in (dtheta, dp) with R <- exp(dtheta) R, f = R f_d, tau = R tau_d:
        #   d(R f_d) = -[f]x dtheta,   d(R tau_d + p x R f_d) = (-[tau]x - [p]x [f]x) dtheta - [f]x dp
        # and, with the coupling, f_d and tau_d move by B dtheta (theta's own step taken as dtheta, first order)
        Sf, St = _skew(f), _skew(tau)
        P = _skew(np.repeat(p[None], len(f), 0))
        J_rot_f, J_rot_t = -Sf, -St - P @ Sf
        if B is not None:
            RB_f, RB_t = R @ B[:, :3], R @ B[:, 3:]
            J_rot_f, J_rot_t = J_rot_f + RB_f, J_rot_t + RB_t + P @ RB_f
        J_f = np.concatenate([J_rot_f, np.zeros((len(f), 3, 3))], axis=2)
        J_t = np.concatenate([J_rot_t / s, -Sf / s], axis=2)
        J = np.concatenate([J_f, J_t], axis=1).reshape(-1, 6)
        res = np.concatenate([res_f, res_t], axis=1).reshape(-1)
        sw = np.repeat(np.sqrt(weights), 6)
        A = J * sw[:, None]
        # The 6x6 normal equations: the same least-squares step as lstsq on the (6N, 6) system, min-norm
        # where singular. The bootstrap solves thousands; the tall SVD was 18 % of a compare alone, 66 % with
        # two compares sharing the cores (the demo's dataset stage).
        N = A.T @ A
        if frozen is not None:  # a stiff penalty keeps every step out of the frozen directions
            N[:3, :3] += 1e6 * max(np.trace(N), 1e-12) * frozen
        dx, *_ = np.linalg.lstsq(N, A.T @ (res * sw), rcond=None)
        theta = (Rotation.from_rotvec(dx[:3]) * Rotation.from_rotvec(theta)).as_rotvec()
        p = p + dx[3:]
        if it >= 2:  # Tukey biweight on the per-sample residual norm, scale from its median
            e = np.sqrt(np.sum(res_f ** 2, axis=1) + np.sum(res_t ** 2, axis=1))
            c = 4.685 * 1.4826 * max(np.median(e), 1e-9)
            weights = w * np.clip(1 - (e / c) ** 2, 0, None) ** 2
        if np.linalg.norm(dx) < 1e-10:
            break
    return theta, p


def _blind_rotations(d: np.ndarray, w: np.ndarray, ratio: float) -> np.ndarray:
    """``(3, 3)`` the projector onto the rotation directions (TCP axes) the contact forces ``d[:, :3]`` barely turn:
    the eigenvectors of their information ``sum w [f]x^T [f]x`` below ``ratio`` of its largest eigenvalue (a
    force that never leaves one direction cannot tell a rotation about it)."""
    S = _skew(d[:, :3])
    H = np.einsum("n,nji,njk->ik", w, S, S)
    vals, vecs = np.linalg.eigh(H)
    blind = vecs[:, vals < ratio * max(vals[-1], 1e-12)]
    return blind @ blind.T


def _blind_components(frozen: np.ndarray, T_tcp_G: np.ndarray, share: float) -> tuple[np.ndarray, np.ndarray]:
    """``((3,), (3,))`` the {G} rotation and offset components a held rotation direction leaves unknown: a held
    ``v`` (TCP axes, ``frozen`` its projector) is the rotation ``R_tcp_G^T v`` in {G}, and it moves {G}'s origin along
    ``R_tcp_G^T (v x p_tcp_G)`` (the correction is ``C = T_tcp_G^-1 C_tcp T_tcp_G``); a component is blind where
    more than ``share`` of either direction's square lies along it."""
    T = np.asarray(T_tcp_G, float)
    R, p = T[:3, :3], T[:3, 3]
    rot = np.diag(R.T @ frozen @ R)
    S = _skew(p[None])[0] / max(np.linalg.norm(p), 1e-9)
    off = np.diag(R.T @ S @ frozen @ S.T @ R)
    return rot > share, off > share


def estimate_mount(samples: MountSamples, options: MountOptions = MountOptions()) -> MountEstimate:
    """The mount correction from paired samples (module docstring)."""
    use = samples.usable(options)
    n = int(use.sum())
    nan3: list[list[float | None]] = [[None, None]] * 3
    if n < options.min_samples:
        return MountEstimate([None] * 3, [None] * 3, nan3, nan3, n, False,
                             f"not identifiable: {n} usable samples (need {options.min_samples}) where the replay's "
                             "force agrees with the demo's in magnitude")
    d, r, t = samples.demo_tcp[use], samples.replay_tcp[use], samples.time[use]
    bow = None if samples.demo_bow_G is None else samples.demo_bow_G[use]
    jacobian = samples.jacobian_tcp() if options.payload_coupling else None
    B = None if jacobian is None else jacobian[use]
    w = np.ones(n)
    # the payload coupling sees every rotation a little (0.1 N/rad); where the contact is blind to one, that
    # little would set it, by tens of degrees in the bootstrap, and the linear coupling's error would leak into
    # the rest: hold the blind directions at zero instead
    frozen = None if B is None else _blind_rotations(d, w, options.blind_ratio)
    theta, p = _fit(d, r, w, options, B, frozen)
    estimate = _to_sensor_frame(theta, p, samples.T_tcp_G)
    blocks = np.floor((t - t.min()) / options.block_s).astype(int)
    ids = np.unique(blocks)
    rng = np.random.default_rng(options.seed)
    boot_list, sampling_list = [], []
    members = [np.flatnonzero(blocks == b) for b in ids]
    sd = np.asarray(samples.demo_bias_sd_G, float)
    # contiguous stretches of usable samples (a gap longer than a block starts a new one): one error draw each
    stretch = np.concatenate([[0], np.cumsum(np.diff(t) > options.block_s)])
    quick = MountOptions(**{**options.__dict__, "iterations": 6})
    errors = bool(np.any(sd > 0) or bow is not None)
    for _ in range(options.bootstrap):
        pick = rng.integers(0, len(ids), len(ids))
        idx = np.concatenate([members[k] for k in pick])
        B_b = None if B is None else B[idx]
        th_b, p_b = _fit(d[idx], r[idx], w[idx], quick, B_b, frozen)
        sampling_list.append(_to_sensor_frame(th_b, p_b, samples.T_tcp_G))
        if errors:
            error_G = (rng.normal(0.0, 1.0, (stretch[-1] + 1, 6)) * sd)[stretch[idx]]
            if bow is not None:  # the drift's bow across each hold, one scale per axis for the whole demo
                error_G = error_G + bow[idx] * rng.normal(0.0, 1.0, 6)
            th_b, p_b = _fit(d[idx] + map_wrench(samples.T_tcp_G, error_G), r[idx], w[idx], quick, B_b, frozen)
            boot_list.append(_to_sensor_frame(th_b, p_b, samples.T_tcp_G))
    sampling = np.array(sampling_list)
    boot = np.array(boot_list) if boot_list else sampling
    k = small_sample_widening(len(ids))  # 1.44 for 6 blocks: without it, two one-clip MuJoCo demos with the
    # true mount (seed 8200, episodes 2 and 4) read a rotation about x of -6.0 deg (interval -9.9 to -1.5), -7.3 deg
    lo, hi = widened_percentiles(boot, k)
    rot, off = estimate[:3], estimate[3:]
    # Identifiability is the samples' geometry (the sampling bootstrap alone, and the directions held at zero);
    # the interval carries the measurement error too, so a wide interval of an identifiable component still keeps
    # its number.
    s_lo, s_hi = widened_percentiles(sampling, k)
    widths = s_hi - s_lo
    blind_rot, blind_off = (np.zeros(3, bool), np.zeros(3, bool)) if frozen is None else \
        _blind_components(frozen, samples.T_tcp_G, options.blind_share)
    ok_rot = (widths[:3] <= np.maximum(options.max_ci_deg, options.max_ci_relative * np.abs(rot))) & ~blind_rot
    ok_off = (widths[3:] <= np.maximum(options.max_ci_mm, options.max_ci_relative * np.abs(off))) & ~blind_off
    axes = "xyz"
    bad = [f"rotation about {axes[i]}" for i in range(3) if not ok_rot[i]] + \
          [f"offset along {axes[i]}" for i in range(3) if not ok_off[i]]
    note = (f"{n} usable samples in {len(ids)} blocks" +
            (f"; not identifiable: {', '.join(bad)} (95 % interval wider than {options.max_ci_deg:g} deg / "
             f"{options.max_ci_mm:g} mm or {options.max_ci_relative:.0%} of the component)" if bad else ""))
    return MountEstimate([float(v) if ok else None for v, ok in zip(rot, ok_rot, strict=True)],
                         [float(v) if ok else None for v, ok in zip(off, ok_off, strict=True)],
                         [[float(a), float(b)] for a, b in zip(lo[:3], hi[:3], strict=True)],
                         [[float(a), float(b)] for a, b in zip(lo[3:], hi[3:], strict=True)],
                         n, not bad, note, rot.tolist(), off.tolist())


def pooled_mount_estimate(parts: list[MountSamples], options: MountOptions = MountOptions()) -> MountEstimate:
    """One estimate from several demos of one rig (their usable samples pooled)."""
    return estimate_mount(MountSamples.concatenate(parts), options)
