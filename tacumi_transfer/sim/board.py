"""The cable-mounting task board: three U-type clips and an anchored cable.

World frame = board frame: origin at the cable anchor's foot, x along the board
towards the clips, z up, board surface at z = 0. Layouts are randomised within
documented ranges from a seeded generator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

BOARD_HALF_EXTENTS = (0.5, 0.25, 0.01)
"""The board's box (m, half extents); its top face is the world's z = 0."""
BOARD_CENTER = (0.4, 0.0, -0.01)


@dataclass(frozen=True)
class ClipPose:
    """A U-type clip: slot centre at ``(x, y, slot_height)`` with the slot axis yawed by ``yaw`` (rad)."""

    x: float
    y: float
    yaw: float

    def slot_point(self, slot_height: float) -> np.ndarray:
        return np.array([self.x, self.y, slot_height])

    def slot_axis(self) -> np.ndarray:
        """Unit vector along the slot (the direction the cable runs through it)."""
        return np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])


@dataclass(frozen=True)
class BoardLayout:
    clips: tuple[ClipPose, ...]
    anchor: tuple[float, float, float] = (0.0, 0.0, 0.025)
    cable_length: float = 0.80
    n_links: int = 20
    cable_radius: float = 0.003
    cable_mass: float = 0.06
    """Total cable mass (kg)."""
    slot_height: float = 0.025
    clip_size: tuple[float, float, float] = (0.02, 0.03, 0.035)
    """Clip body (along slot, across slot, height) in m."""

    @property
    def link_length(self) -> float:
        return self.cable_length / self.n_links

    def clip_boxes(self) -> tuple[tuple[list[float], list[float]], ...]:
        """A clip's three boxes, ``(half extents, centre)`` in the clip's frame (m): the base under the slot,
        then the two posts either side of a slot four cable radii wide."""
        along, across, height = self.clip_size
        gap = 4 * self.cable_radius
        post = [along / 2, (across - gap) / 4, height / 2]
        base = [along / 2, across / 2, (self.slot_height - self.cable_radius) / 2]
        offset_y = gap / 2 + post[1]
        return (base, [0, 0, base[2]]), (post, [0, offset_y, post[2]]), (post, [0, -offset_y, post[2]])

    def link_at_arclength(self, s: float) -> tuple[int, float]:
        """(link index, fraction along it) of arclength ``s`` (m) from the anchor, clipped to the cable."""
        L = self.link_length
        s = float(np.clip(s, 0.0, self.cable_length - 1e-6))
        link = int(s // L)
        return link, (s - link * L) / L

    def route(self) -> np.ndarray:
        """Polyline of the mounted cable: anchor, then each clip's slot point."""
        return np.array([self.anchor] + [c.slot_point(self.slot_height) for c in self.clips])

    def arclength_at_clip(self, k: int) -> float:
        """Cable length needed from the anchor to clip ``k`` along the mounted route."""
        route = self.route()
        return float(np.sum(np.linalg.norm(np.diff(route[: k + 2], axis=0), axis=1)))


@dataclass(frozen=True)
class LayoutRanges:
    """Randomisation ranges (uniform) around the nominal layout."""

    clip_x: tuple[float, float, float] = (0.16, 0.32, 0.48)
    clip_x_jitter: float = 0.025
    clip_y: float = 0.04
    """Clips lie within +-clip_y of the board's centre line."""
    clip_yaw_deg: float = 20.0
    clips: int = field(default=3)


def sample_board_layout(rng: np.random.Generator, ranges: LayoutRanges = LayoutRanges()) -> BoardLayout:
    """A random layout: each clip's x, y and yaw drawn within ``ranges``."""
    clips = []
    for k in range(ranges.clips):
        x = ranges.clip_x[k] + rng.uniform(-ranges.clip_x_jitter, ranges.clip_x_jitter)
        y = rng.uniform(-ranges.clip_y, ranges.clip_y)
        yaw = np.radians(rng.uniform(-ranges.clip_yaw_deg, ranges.clip_yaw_deg))
        clips.append(ClipPose(float(x), float(y), float(yaw)))
    return BoardLayout(tuple(clips))


def layout_to_dict(layout: BoardLayout) -> dict:
    """The scene description as plain data (JSON/YAML), e.g. for episode metadata ``extra["scene"]``."""
    from dataclasses import asdict

    doc = asdict(layout)
    doc["clips"] = [asdict(c) for c in layout.clips]
    return doc


def layout_from_dict(doc) -> BoardLayout:
    """Inverse of :func:`layout_to_dict` (also takes a validated :class:`tacumi_transfer.episode.stages.Scene`);
    unknown keys raise ``TypeError``."""
    doc = dict(doc.model_dump() if hasattr(doc, "model_dump") else doc)
    clips = tuple(ClipPose(**{k: float(v) for k, v in c.items()}) for c in doc.pop("clips"))
    for key in ("anchor", "clip_size"):
        if key in doc:
            doc[key] = tuple(float(v) for v in doc[key])
    return BoardLayout(clips, **doc)


BOARD_FIDUCIALS = np.array([[-0.05, -0.20, 0.0], [0.85, -0.20, 0.0], [0.85, 0.20, 0.0], [-0.05, 0.20, 0.0],
                            [0.40, 0.0, 0.0]])
"""Board points (world frame, m) a user touches with the calibrated TCP to register the board."""


def default_T_vive_world() -> np.ndarray:
    """Where the synthetic setup's tracking world (``vive``) sees the board (``world``): T_vive_world."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [0.03, -0.02, 2.1]).as_matrix()
    T[:3, 3] = [1.2, 0.8, -0.9]
    return T
