"""The demonstration's own variability: a simulated demo re-enacted by its own hands.

A re-enactment runs the demo's two kinematic hands (:class:`.hands.HumanHands`) along the
demo's true TCP path (its ground truth, one pose per physics step, each shifted by a constant
``N(0, offset_sd_m^2)`` per axis: a micrometre, far below any tracker), closing and opening the
jaws at the demo's own times, in a fresh task world of the demo's board. The cable is chaotic,
so each re-enactment is a new draw of the contact forces of the same demonstration: the
reference ensemble that a robot's replays are tested against (:mod:`tacumi_transfer.compare.ensemble`).

**The path as the rig knew it** (``ReenactSpec.path_error``, on by default). A robot follows the
*mapped* path: the tracker's, with its jitter left after the mapping's smoothing, one draw of which
every replay of the demo shares. Where a jaw pins the held cable to the board, that sub-millimetre
error is itself a force: on seed 11400's second demo the robot's TCP lay 0.03 mm and 0.04 deg from the
true path on average (0.22 mm sd per axis), and its jaw pressed the cable into the board with
0.23 N mean (0.57 N peak) in the first idle skill where the hands pressed with 0.01 N; the hands
along the *robot's* TCP path pressed with 0.22 N, so it is the path, not the arm. Six hands along the
true path, each with its own draw of the jitter estimated from the demo's tracker streams (0.29-0.30 mm
and 0.034-0.037 deg per axis; 0.16-0.18 mm at the TCP after the smoothing), pressed with -0.04 to
+0.17 N mean and 0.62-2.2 N peak. A reference of hands on the exact path rates the tracker, not the
transfer. So each member also follows its own draw of that path error
(:func:`~tacumi_transfer.sync.tracker_jitter.draw_tcp_path_error`): the jitter estimated from the
demo's own tracker streams (never the simulator's noise settings), carried to the TCP through the
rig's tracker-to-TCP transform, smoothed at the mapping's ``smooth_hz``. The robot's runs share
their one draw, so the test counts the reference's spread once more for them
(:func:`tacumi_transfer.compare.ensemble.ensemble_test`, ``path_draws``).

What the rig would have **measured** in a re-enactment is the demo's own F/T recording with its
contact part exchanged. The handle's sensor reads, in its frame {G},

    w_G = payload(T_world_G) + C(T_world_G) w_contact + artefacts + bias + drift + noise,

with ``C`` the fixed linear map of the hand's grasp wrench on the cable (world axes, about the
TCP) into the contact wrench on the tool in {G} (``f = R_G_world (-f_c)``,
``tau = R_G_world (-tau_c) + p_G_tcp x f``; :func:`contact_in_sensor`). The re-enactment's
reading is therefore

    w_G' = w_G + C(T_world_G) (w_contact' - w_contact),

which keeps every imperfection of the demo's measurement (payload, triggers, bias, drift,
noise). A calibration fault (a wrong mount, a wrong payload mass) then acts on each member of
the reference exactly as on the demo, which is what lets an ensemble test detect it.

Only a simulated demo can be re-enacted (it needs the simulator's ground truth: its path, its
jaw times and its contact wrench); a real recording is tested against the population of the
dataset's demos or repeated executions instead.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace

import numpy as np

from ..conventions import DEFAULT_SMOOTH_HZ
from ..episode.model import Episode, Stream
from ..errors import InputError
from ..robots import default_gripper
from ..sync.episode_sync import interpolate_columns
from ..sync.resample import interpolate_poses, zero_phase_lowpass
from ..sync.tracker_jitter import apply_path_error, draw_tcp_path_error, estimate_jitter
from ..transforms import matrix_from_xyzquat
from .board import layout_from_dict
from .engines import human_hands
from .handheld import HandheldConfig, events_truth
from .script import HANDS
from .world import TaskWorld


@dataclass(frozen=True)
class ReenactSpec:
    offset_sd_m: float = 1e-6
    """sd of each hand's constant path shift per world axis (m)."""
    seed: int = 0
    engine: str | None = None
    """The engine the hands re-enact in; None: the demo's own (its record says which made it). Another engine's
    hands are that engine's reference for a demo made in the first (``bench_engines.py``: each engine's verdict
    against its own hands)."""

    path_error: bool = True
    """Each member also follows its own draw of the mapped path's error (module docstring)."""
    smooth_hz: float | None = DEFAULT_SMOOTH_HZ
    """The mapping's low-pass of the TCP paths that the drawn error passes through (the replay's mapping record
    says which; None: raw tracker paths)."""

    def key(self) -> str:
        """What a stored member must have been made with to be reused (its seed is its member number's)."""
        path = f",path@{self.smooth_hz:g}" if self.path_error and self.smooth_hz else (
            ",path@raw" if self.path_error else "")
        return f"{self.offset_sd_m:g},{self.seed}" + (f",{self.engine}" if self.engine else "") + path


@dataclass
class Reenactment:
    """One re-enactment: per physics step its time, each hand's grasp wrench (world, about the TCP, low-passed
    as the demo's ground truth is) and grasp state; its task events; how many failed."""

    time: np.ndarray
    wrench_world: dict[str, np.ndarray]
    grasped: dict[str, np.ndarray]
    events: list
    failed: int
    offsets_m: dict[str, np.ndarray]
    path_error: dict[str, dict] | None = None
    """Per hand the tracker jitter the drawn path error was made from (``TrackerJitter.as_dict``) and the draw's
    RMS at the TCP (mm, deg); None without one."""


def require_simulated(demo: Episode, name: str) -> dict:
    gt = demo.ground_truth
    if not gt or "physics" not in gt or "events" not in gt or getattr(demo.metadata.stage, "scene", None) is None:
        raise InputError("only a simulated demo (with its ground truth and scene) can be re-enacted by its hands; "
                         "test a real recording against the dataset's population or repeated executions", file=name)
    return gt


def _jaw_events(truth: dict) -> list[tuple[float, str, str]]:
    """A run's jaw closings and openings ``(time, kind, hand)`` from its ground-truth events."""
    kinds, hands = str(truth["kind"]).split(","), str(truth["hand"]).split(",")
    return sorted((float(t), k, h) for t, k, h in zip(np.atleast_1d(truth["time"]), kinds, hands, strict=True)
                  if k in ("grasp", "release"))


def reenact(demo: Episode, spec: ReenactSpec = ReenactSpec(), config: HandheldConfig = HandheldConfig(),
            name: str = "demo") -> Reenactment:
    """Run the demo's hands along its true path in a fresh world (module docstring)."""
    gt = require_simulated(demo, name)
    pd = gt["physics"]
    t_phys = np.asarray(pd["time"], float)
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, 7]))
    offsets = {h: rng.normal(0.0, spec.offset_sd_m, 3) for h in HANDS}
    events = _jaw_events(gt["events"])
    layout = layout_from_dict(demo.metadata.stage.scene)
    rate = 1.0 / float(np.median(np.diff(t_phys)))
    # The demo's own engine (its record says which made it): re-enacting it in another is the sim-to-sim gap.
    engine = spec.engine or getattr(demo.metadata.stage, "engine", None) or config.engine
    with TaskWorld(layout, human_hands(engine), rules=config.rules, physics_rate_hz=rate,
                   solver_iterations=config.solver_iterations, engine=engine) as world:
        path = {h: matrix_from_xyzquat(np.asarray(pd[f"tcp_{h}"], float)) for h in HANDS}
        drawn = path_error_draws(demo, gt, t_phys, spec, rng, name) if spec.path_error else None
        for h in HANDS:
            if drawn is not None:
                path[h] = apply_path_error(path[h], drawn[h][0])
            path[h][:, :3, 3] += offsets[h]
        wrench = {h: np.zeros((len(t_phys), 6)) for h in HANDS}
        grasped = {h: np.zeros(len(t_phys), dtype=bool) for h in HANDS}
        for i in range(len(t_phys)):  # step i ends at t_phys[i], where the demo's hands were
            while events and events[0][0] <= world.t + 1e-9:
                _, kind, hand = events.pop(0)
                world.close_jaw(hand) if kind == "grasp" else world.open_jaw(hand)
            world.step({h: path[h][i] for h in HANDS})
            for h in HANDS:
                wrench[h][i] = world.grasp_wrench_world(h)
                grasped[h][i] = world.cable.is_grasped(h)
        world_events = list(world.events)
    low = {h: zero_phase_lowpass(w, rate, config.wrench_bandwidth_hz) for h, w in wrench.items()}
    info = None if drawn is None else {h: d[1] for h, d in drawn.items()}
    return Reenactment(t_phys, low, grasped, world_events, sum(not e.ok for e in world_events), offsets, info)


def path_error_draws(demo: Episode, gt: dict, clock: np.ndarray, spec: ReenactSpec, rng: np.random.Generator,
                     name: str = "demo") -> dict[str, tuple[np.ndarray, dict]]:
    """Per hand one draw of the mapped path's error on ``clock`` (``(N, 6)`` TCP-frame twists) and what it was
    made from (module docstring): the jitter of the demo's own tracker stream, the rig's true tracker-to-TCP
    transform, the mapping's smoothing."""
    T_tracker_tcp = np.asarray((gt.get("calibration") or {}).get("T_tracker_tcp", np.eye(4)), float)
    out = {}
    for h in HANDS:
        key = f"{h}/tracker_pose"
        if key not in demo.streams:
            raise InputError(f"a re-enactment with the path's error needs the demo's tracker stream {key}",
                             file=name, stream=key)
        st = demo.stream(key)
        t = np.asarray(st.timestamps, float)
        try:
            jitter = estimate_jitter(t, np.asarray(st.data, float))
        except ValueError as exc:
            raise InputError(f"cannot estimate the tracker's jitter: {exc}", file=name, stream=key) from None
        twists = draw_tcp_path_error(jitter, t, T_tracker_tcp, clock, spec.smooth_hz, rng)
        rms = np.sqrt(np.mean(twists ** 2, axis=0))
        out[h] = (twists, jitter.as_dict() | {"tcp_rms_mm": [float(v) * 1e3 for v in rms[:3]],
                                              "tcp_rms_deg": [float(np.degrees(v)) for v in rms[3:]],
                                              "smooth_hz": spec.smooth_hz})
    return out


def contact_in_sensor(wrench_world: np.ndarray, T_world_sensor: np.ndarray, T_tcp_ft: np.ndarray) -> np.ndarray:
    """``(N, 6)`` the contact wrench on the tool in the sensor frame from the hand's grasp wrench on the cable
    ``(N, 6)`` (world axes, about the TCP) and the sensor's poses ``(N, 4, 4)``: the linear map ``C``."""
    R_sensor_world = T_world_sensor[:, :3, :3].transpose(0, 2, 1)
    f = np.einsum("nij,nj->ni", R_sensor_world, -wrench_world[:, :3])
    tau = np.einsum("nij,nj->ni", R_sensor_world, -wrench_world[:, 3:])
    p_sensor_tcp = np.linalg.inv(T_tcp_ft)[:3, 3]
    return np.concatenate([f, tau + np.cross(p_sensor_tcp, f)], axis=1)


def reenacted_demo(demo: Episode, run: Reenactment, member: int, name: str = "demo") -> Episode:
    """The demo as its rig would have recorded the re-enactment ``run``: its F/T contact part exchanged
    (module docstring), the ground truth the re-enactment's; every other stream and the labels the demo's."""
    gt = require_simulated(demo, name)
    pd = gt["physics"]
    ft = demo.stream("right/ft_wrench")
    t_ft = np.asarray(ft.timestamps, float)
    T_tcp_ft = default_gripper().T("tcp", "ft_sensor")
    tcp = np.asarray(pd["tcp_right"], float)
    clock = np.clip(t_ft, pd["time"][0], pd["time"][-1])
    T_world_sensor = matrix_from_xyzquat(interpolate_poses(np.asarray(pd["time"], float), tcp, clock)) @ T_tcp_ft
    delta = interpolate_columns(run.time, run.wrench_world["right"] - np.asarray(pd["right_wrench_world"], float),
                                clock)
    reading = np.asarray(ft.data, float) + contact_in_sensor(delta, T_world_sensor, T_tcp_ft)
    out = Episode(replace(demo.metadata, episode_id=f"{demo.metadata.episode_id}_hands{member:02d}",
                          extra=dict(demo.metadata.extra) | {"reenactment": {
                              "of": demo.metadata.episode_id, "member": member,
                              "offsets_m": {h: run.offsets_m[h].tolist() for h in HANDS},
                              "path_error": run.path_error,
                              "failed_events": run.failed}}),
                  dict(demo.streams), demo.labels, copy.deepcopy(gt))
    out.add(Stream("right", "ft_wrench", t_ft, reading.astype(ft.data.dtype), ft.rate_hz))
    assert out.ground_truth is not None  # a copy of the demo's (require_simulated)
    physics = dict(out.ground_truth["physics"])
    for h in HANDS:
        physics[f"{h}_wrench_world"] = run.wrench_world[h]
        physics[f"{h}_grasped"] = run.grasped[h]
    out.ground_truth["physics"] = physics
    out.ground_truth["events"] = events_truth(run.events)
    return out



def carries_path_error(member) -> bool:
    """True where ``member`` (an episode source) is a re-enactment that followed its own draw of the demo's path
    error (module docstring), which the test must count once more for the robot's runs."""
    from ..episode.io import open_source

    with open_source(member) as ep:
        return bool(((ep.metadata.extra or {}).get("reenactment") or {}).get("path_error"))


def demo_digest(demo) -> str:
    """A short fingerprint of a demo (an episode source: its id and F/T recording): a stored re-enactment is
    reused only for it."""
    import hashlib

    from ..episode.io import open_source

    with open_source(demo) as ep:
        h = hashlib.sha1(str(ep.metadata.episode_id).encode())
        h.update(np.ascontiguousarray(np.asarray(ep.stream("right/ft_wrench").data[:])).tobytes())
    return h.hexdigest()[:16]


def member_digest(demo, spec: ReenactSpec = ReenactSpec()) -> str:
    """What a stored re-enactment must carry to be reused: its demo's fingerprint and the spec it was made with."""
    return f"{demo_digest(demo)}-{spec.key()}"


def _member_job(job: tuple[str, str, int, str, ReenactSpec]) -> str:
    from ..episode.io import read_episode, write_episode

    demo_path, out, member, digest, spec = job
    demo = read_episode(demo_path, ground_truth=True)
    run = reenact(demo, replace(spec, seed=spec.seed + member), name=demo_path)
    episode = reenacted_demo(demo, run, member, name=demo_path)
    episode.metadata.extra["reenactment"]["demo_digest"] = digest
    write_episode(out, episode)
    return out


def stored_member_matches(path, digest: str) -> bool:
    from ..episode.io import open_episode

    try:
        with open_episode(path) as ep:
            return (ep.metadata.extra.get("reenactment") or {}).get("demo_digest") == digest
    except Exception:  # a foreign or broken file is simulated anew (written atomically over it)
        return False


def hand_ensemble(demo_path, folder, members: int, *, workers: int = 1, progress: bool = False,
                  spec: ReenactSpec = ReenactSpec()) -> list:
    """``members`` re-enactments of the simulated demo at ``demo_path`` as ``folder/hands_JJ.h5`` (JJ from 1);
    members stored there for the same demo and spec (:func:`member_digest`) are reused. Returns their paths."""
    from pathlib import Path

    from ..episode.io import read_episode

    folder = Path(folder)
    demo = read_episode(demo_path, ground_truth=True)
    require_simulated(demo, str(demo_path))
    digest = member_digest(demo, spec)
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"hands_{j:02d}.h5" for j in range(1, members + 1)]
    todo = [(str(demo_path), str(p), j, digest, spec) for j, p in enumerate(paths, 1)
            if not (p.exists() and stored_member_matches(p, digest))]
    run_jobs(_member_job, todo, workers, "hand ensemble", progress)
    return paths


def run_jobs(fn, jobs: list, workers: int, desc: str, progress: bool) -> None:
    """``fn`` on every job, in ``workers`` processes (in this one for a single worker or job), with a bar."""
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    with tqdm(total=len(jobs), desc=desc, unit="run", disable=not progress or not jobs) as bar:
        if workers <= 1 or len(jobs) <= 1:
            for job in jobs:
                fn(job)
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
                for _ in pool.map(fn, jobs):
                    bar.update()
