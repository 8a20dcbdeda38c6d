"""A wrist F/T recorded beside an execution, merged into the executed recording on the robot's clock.

``execute`` records what libfranka reports; a wrist F/T sensor on the real arm publishes on its own
clock (a ROS topic in a bag). To compare the run's forces with the demo (``compare DEMO MERGED``),
its readings must lie on the recording's clock. The offset between the two clocks is measured from
the recording itself: with the tool hanging below the sensor, the sensor reads the tool's weight
and inertia,

    reading(t) = W_payload(T_world_R(t), its derivatives) + bias + W_contact(t),

and ``W_payload`` follows from the flange poses the robot recorded and the gripper's URDF inertials
(:func:`tacumi_transfer.replay.wrench.robot_tool_payload`, the tare the comparison applies). Every
reorientation of the wrist turns the weight through the sensor's axes, so the offset that best lines
up the measured forces with the predicted ones (normalised cross-correlation of the three force
axes, pooled, sub-sample peak: :func:`tacumi_transfer.sync.estimate_clock_offset`) is the clocks'
offset; the bias and the contacts, which the prediction lacks, only lower the peak. The search
starts from the two recordings' starts lined up and looks ``max_lag_s`` either way; a known offset
can be given instead. The merged readings are interpolated onto the recording's samples, which
they must cover, and the sensor's bias is removed: the median of reading minus predicted weight over
the recording's first :data:`TARE_S`, where the arm starts at rest and holds nothing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from ..episode.checks import load_stream
from ..episode.io import EpisodeSource, open_source, source_name
from ..episode.model import Episode, Stream
from ..episode.stages import Executed, base_poses, require_stage
from ..errors import InputError

TARE_S = 0.2
"""The sensor's bias is read over the recording's first this many seconds: the arm starts from rest
(``execute``'s lead-in) and holds nothing yet."""
MIN_CORRELATION = 0.5
"""Below this pooled correlation the predicted and measured tool weights do not line up: the topic is not
this arm's wrist sensor, or the wrist barely turned (give the offset instead)."""


@dataclass(frozen=True)
class MergeReport:
    stream: str
    """The merged stream (``right/ft_wrench``)."""
    offset_s: float
    """Added to the F/T's timestamps to put them on the recording's clock (s)."""
    correlation: float | None
    """The pooled normalised correlation at that offset (None: the offset was given)."""
    samples: int
    bias: list[float]
    """The sensor's bias removed from the merged readings (N, N m), read over the recording's first
    :data:`TARE_S` against the tool's predicted weight."""

    def as_dict(self) -> dict:
        return asdict(self)


def merge_wrist_ft(executed: EpisodeSource, ft: Episode, *, offset_s: float | None = None,
                   max_lag_s: float = 5.0) -> tuple[Episode, MergeReport]:
    """``executed`` with the wrist readings of ``ft`` (an imported episode with ``{arm}/ft_wrench``) on its clock.

    ``offset_s``: the known offset (F/T clock to recording clock, s); None: measured (module docstring).
    """
    from ..replay.wrench import robot_tool_payload
    from ..sync import estimate_clock_offset
    from ..transforms import matrix_from_xyzquat
    from ..wrench import GRAVITY_WORLD, payload_wrench

    path = source_name(executed)
    with open_source(executed) as ep:
        record = require_stage(ep.metadata.stage, Executed, file=path)
        key = f"{record.arm}/ft_wrench"
        if ep.has_stream(key):
            raise InputError("the executed recording already holds a wrist F/T", file=path, stream=key)
        if not ep.has_stream(f"{record.arm}/flange_pose"):
            raise InputError("the executed recording has no flange poses (recorded before execute wrote them); "
                             "execute it again", file=path, stream=f"{record.arm}/flange_pose")
        episode = Episode(replace(ep.metadata, extra=dict(ep.metadata.extra)))
        for stream_key in ep.stream_keys():
            t_s, data = load_stream(ep, stream_key)
            s = ep.stream(stream_key)
            episode.add(Stream(s.owner, s.name, t_s, data, s.rate_hz))
    if not ft.has_stream(key):
        raise InputError(f"the imported topics give no {key} (the arm executed) to merge", file=str(ft.path),
                         stream=key)
    t_ft, w_ft = (np.asarray(a, float) for a in (ft.streams[key].timestamps, ft.streams[key].data))
    t_rec = episode.streams[f"{record.arm}/flange_pose"].timestamps
    flange = episode.streams[f"{record.arm}/flange_pose"].data
    T_world_R = base_poses(record)[record.arm] @ matrix_from_xyzquat(flange)
    dt = float(np.median(np.diff(t_rec)))
    payload = payload_wrench(robot_tool_payload(), T_world_R, dt, GRAVITY_WORLD)  # what the tool alone reads
    if offset_s is None:
        predicted = payload[:, :3]
        start = t_rec[0] - t_ft[0]  # the two recordings' starts lined up, then searched either way
        try:
            est = estimate_clock_offset(t_rec, predicted, t_ft + start, w_ft[:, :3], max_lag_s=max_lag_s)
        except ValueError as exc:
            raise InputError(f"cannot measure the F/T clock's offset: {exc}", file=str(ft.path), stream=key) from None
        if est.correlation < MIN_CORRELATION:
            raise InputError(f"the wrist F/T's forces do not follow the tool's weight as the recorded wrist turns "
                             f"(best correlation {est.correlation:.2f} < {MIN_CORRELATION}); give the clock offset",
                             file=str(ft.path), stream=key)
        offset, correlation = start - est.offset_s, est.correlation
    else:
        if not np.isfinite(offset_s):
            raise InputError("the F/T clock offset is not finite", stream=key)
        offset, correlation = float(offset_s), None
    t_on = t_ft + offset
    if t_on[0] > t_rec[0] + 1e-3 or t_on[-1] < t_rec[-1] - 1e-3:
        raise InputError(f"the wrist F/T covers {t_on[0]:.3f}-{t_on[-1]:.3f} s of the recording's "
                         f"{t_rec[0]:.3f}-{t_rec[-1]:.3f} s on its clock (offset {offset:+.3f} s)",
                         file=str(ft.path), stream=key)
    merged = np.stack([np.interp(t_rec, t_on, w_ft[:, j]) for j in range(6)], axis=1)
    # the sensor's bias, read where the arm starts at rest holding nothing (the recording's first TARE_S)
    rest = t_rec <= t_rec[0] + TARE_S
    bias = np.median(merged[rest] - payload[rest], axis=0)
    episode.add(Stream(record.arm, "ft_wrench", t_rec.copy(), merged - bias))
    report = MergeReport(key, offset, correlation, len(t_rec), [float(b) for b in bias])
    episode.metadata.extra = {**episode.metadata.extra, "merged_ft": report.as_dict() | {"from": str(ft.path)}}
    return episode, report
