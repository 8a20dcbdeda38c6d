"""3-D replay viewer (meshcat): the simulated robots beside the demo's TCP path and a ghost gripper.

Scene, in the board (world) frame: the board and clips from the episode's
scene description; per arm the robot drawn with its collision meshes (about 1 % of the visual meshes'
bytes, so an export stays small) and the TacUMI gripper as a box at the flange; the demo's TCP path of
each hand as a line and a translucent ghost gripper following the demo pose
that the robot is tracking (through the time map). Works on replayed
episodes (``tacumi-transfer replay``) and teleop episodes (no ghost there).

:func:`serve` keeps a meshcat server on 127.0.0.1 (and nowhere else) running the animation
until Ctrl-C, SIGTERM or SIGHUP; ``export_html`` writes the same scene as one static page.
Both talk to a server that :func:`tacumi_transfer.viewer.server.loopback_server` starts and
always stops.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..conventions import HANDS
from ..episode.checks import load_stream
from ..episode.io import EpisodeFile, EpisodeSource, open_source, source_name
from ..episode.stages import base_poses
from ..errors import InputError
from ..robots import DEFAULT_ROBOT
from ..sim.board import BOARD_CENTER, BOARD_HALF_EXTENTS
from ..transforms import homogeneous, matrix_from_xyzquat

ARMS = HANDS
GRIPPER_BOX = (0.09, 0.06, 0.135)
"""Gripper body (m) drawn from the flange to the TCP."""


@dataclass
class ViewerData:
    time: np.ndarray
    """(F,) robot time of each animation frame (s)."""
    q: dict[str, np.ndarray]
    T_world_base: dict[str, np.ndarray]
    ghost_T_world_tcp: dict[str, np.ndarray] | None
    """(F, 4, 4) demo TCP pose at each frame's demo time, per arm (replays only)."""
    demo_path_world: dict[str, np.ndarray] | None
    """(M, 3) demo TCP positions, per arm."""
    scene: dict | None
    robot: str = DEFAULT_ROBOT


def load_viewer_data(source: EpisodeSource, *, fps: float = 10.0, max_frames: int = 150) -> ViewerData:
    """Subsample a robot episode to at most ``max_frames`` frames at ``fps`` (longer episodes are sped up)."""
    path = source_name(source)
    if not (np.isfinite(fps) and 0.1 <= fps <= 120.0):
        raise InputError(f"--fps must lie within 0.1-120, got {fps:g}")
    if max_frames < 2:
        raise InputError(f"--frames must be at least 2, got {max_frames}")
    with open_source(source) as ep:
        meta = ep.metadata
        record = meta.stage
        if record is None or not hasattr(record, "T_world_base"):
            raise InputError("not a robot episode (its stage record has no base placement)", file=path)
        key = "right/joint_position"
        if not ep.has_stream(key):
            raise InputError("robot episode has no joint positions", file=path, stream=key)
        t_all, _ = load_stream(ep, key)
        n = int(min(max_frames, max(2, (t_all[-1] - t_all[0]) * fps)))
        idx = np.linspace(0, len(t_all) - 1, n).round().astype(int)
        q = {}
        for a in ARMS:
            t_a, q_a = load_stream(ep, f"{a}/joint_position")
            if len(t_a) != len(t_all):
                raise InputError("the arms' joint streams are on different clocks", file=path,
                                 stream=f"{a}/joint_position")
            q[a] = q_a[idx]
        T_world_base = base_poses(record)
        ghost, demo_path = None, None
        mapped = _mapped_path(record)
        if mapped is not None and ep.has_stream("right/demo_time"):
            demo_time = load_stream(ep, "right/demo_time")[1][idx]
            ghost, demo_path = _demo_tcp(mapped, T_world_base, demo_time)
        scene = None if record.scene is None else record.scene.model_dump()
        return ViewerData(t_all[idx], q, T_world_base, ghost, demo_path, scene, getattr(record, "robot", DEFAULT_ROBOT))


def _mapped_path(record) -> str | None:
    """The mapped episode a replay came from (retimed -> mapped), if it is still where it was written."""
    retimed = getattr(record, "retimed", None)
    mapped = getattr(record, "mapped", None)
    for candidate in (mapped, retimed and Path(retimed).with_name(Path(retimed).name.replace("_retimed", "_mapped"))):
        if candidate and Path(candidate).is_file():
            return str(candidate)
    return None


def _demo_tcp(mapped: str, T_world_base: dict, demo_time: np.ndarray):
    from ..sync.resample import interpolate_poses

    ghost, line = {}, {}
    with EpisodeFile(mapped) as ep:
        for a in ARMS:
            t, poses = load_stream(ep, f"{a}/tcp_pose")
            T_world_tcp = T_world_base[a] @ matrix_from_xyzquat(poses)
            line[a] = T_world_tcp[::3, :3, 3]
            ghost[a] = T_world_base[a] @ matrix_from_xyzquat(
                interpolate_poses(t, poses, np.clip(demo_time, t[0], t[-1])))
    return ghost, line


class ReplayViewer:
    """Builds the meshcat scene and its animation (see module docstring)."""

    def __init__(self, data: ViewerData, zmq_url: str) -> None:
        import contextlib
        import sys

        import meshcat
        import pinocchio as pin
        from pinocchio.visualize import MeshcatVisualizer

        from ..robots import load_robot

        self.data = data
        with contextlib.redirect_stdout(sys.stderr):  # meshcat announces its URL on stdout; keep --json clean
            self.vis = meshcat.Visualizer(zmq_url=zmq_url)
        arm = load_robot(data.robot)
        self.model = arm.model
        geom = pin.buildGeomFromUrdf(arm.model, str(arm.urdf_path), pin.COLLISION, package_dirs=[str(arm.package_dir)])
        self.geom = geom
        self.viz = {}
        for a in ARMS:
            viz = MeshcatVisualizer(arm.model, geom, geom)
            viz.initViewer(viewer=self.vis)
            viz.loadViewerModel(rootNodeName=f"{a}_{arm.name}", visual_color=[0.85, 0.85, 0.88, 1.0])
            self.viz[a] = viz
        self.flange_id = arm.flange_id
        self._static_scene()

    def _static_scene(self) -> None:
        import meshcat.geometry as g

        vis = self.vis
        vis["board"].set_object(g.Box([2 * h for h in BOARD_HALF_EXTENTS]), g.MeshLambertMaterial(color=0xD1BF99))
        vis["board"].set_transform(_translation(list(BOARD_CENTER)))
        scene = self.data.scene or {}
        for k, clip in enumerate(scene.get("clips", [])):
            vis[f"clips/{k}"].set_object(g.Box([0.02, 0.03, 0.035]), g.MeshLambertMaterial(color=0x333333))
            T = homogeneous(Rotation.from_euler("z", clip["yaw"]).as_matrix(), np.array([clip["x"], clip["y"], 0.0175]))
            vis[f"clips/{k}"].set_transform(T)
        for a in ARMS:
            vis[f"{a}_gripper"].set_object(g.Box(list(GRIPPER_BOX)), g.MeshLambertMaterial(color=0xD96619))
            if self.data.ghost_T_world_tcp is not None:
                vis[f"{a}_ghost"].set_object(g.Box(list(GRIPPER_BOX)), g.MeshLambertMaterial(
                    color=0x33AA55, opacity=0.35, transparent=True))
            if self.data.demo_path_world is not None:
                pts = self.data.demo_path_world[a].T.astype(np.float32)
                vis[f"{a}_demo_path"].set_object(g.Line(g.PointsGeometry(pts), g.LineBasicMaterial(color=0x22AA44)))

    def _frame_transforms(self, k: int) -> dict[str, np.ndarray]:
        import pinocchio as pin

        out = {}
        for a, viz in self.viz.items():
            q = self.data.q[a][k]
            pin.forwardKinematics(self.model, viz.data, q)
            pin.updateGeometryPlacements(self.model, viz.data, self.geom, viz.visual_data)
            for obj, oMg in zip(self.geom.geometryObjects, viz.visual_data.oMg, strict=True):
                out[viz.getViewerNodeName(obj, pin.GeometryType.VISUAL)] = self.data.T_world_base[a] @ oMg.homogeneous
            pin.updateFramePlacement(self.model, viz.data, self.flange_id)
            T_flange = self.data.T_world_base[a] @ viz.data.oMf[self.flange_id].homogeneous
            out[f"{a}_gripper"] = T_flange @ _translation([0, 0, GRIPPER_BOX[2] / 2])
            if self.data.ghost_T_world_tcp is not None:
                out[f"{a}_ghost"] = self.data.ghost_T_world_tcp[a][k] @ _translation([0, 0, -GRIPPER_BOX[2] / 2])
        return out

    def show_frame(self, k: int) -> None:
        for name, T in self._frame_transforms(k).items():
            self.vis[name].set_transform(T)

    def animate(self, fps: float = 10.0) -> None:
        from meshcat.animation import Animation

        anim = Animation(default_framerate=fps)
        for k in range(len(self.data.time)):
            with anim.at_frame(self.vis, k) as frame:
                for name, T in self._frame_transforms(k).items():
                    frame[name].set_transform(T)
        self.vis.set_animation(anim, play=True, repetitions=0)

    def export_html(self, out: str | os.PathLike) -> Path:
        from .._atomic import write_text_atomic

        self.animate()
        write_text_atomic(out, self.vis.static_html())
        return Path(out)


def export_html(data: ViewerData, out: str | os.PathLike) -> Path:
    """Write the animation of ``data`` as one self-contained page (a loopback server runs meanwhile)."""
    from .server import exit_on_signals, loopback_server

    with exit_on_signals(), loopback_server() as (zmq_url, _):
        return ReplayViewer(data, zmq_url).export_html(out)


def serve(source: EpisodeSource, *, fps: float = 10.0, max_frames: int = 150, as_json: bool = False) -> int:
    """Serve the animation on 127.0.0.1 until Ctrl-C, SIGTERM or SIGHUP; the server ends with it."""
    import json
    import sys
    import time

    from .server import _Terminated, exit_on_signals, loopback_server

    data = load_viewer_data(source, fps=fps, max_frames=max_frames)
    try:
        with exit_on_signals(), loopback_server() as (zmq_url, web_url):
            viewer = ReplayViewer(data, zmq_url)
            viewer.animate(fps)
            if as_json:
                print(json.dumps({"url": web_url, "frames": len(data.time)}), flush=True)
            else:
                print(f"meshcat on 127.0.0.1 only: {web_url}  -- Ctrl-C to stop", flush=True)
            while True:
                time.sleep(0.5)
    except (KeyboardInterrupt, _Terminated):
        print("viewer stopped", file=sys.stderr)
        return 0


def _translation(p) -> np.ndarray:
    return homogeneous(np.eye(3), np.asarray(p, dtype=float))
