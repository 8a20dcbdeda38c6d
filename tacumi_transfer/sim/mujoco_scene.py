"""The MuJoCo cable-mounting world: the second engine behind :class:`~tacumi_transfer.sim.world.TaskWorld`.

The same scene as :class:`tacumi_transfer.sim.scene.CableWorld` (PyBullet), built with
MuJoCo's model editor (``mujoco.MjSpec``) and the same public surface, so the task rules,
the embodiments' logic and the recorder do not know which engine runs:

- Board: a static box (friction 0.2, PyBullet's product of 0.4 and the cable's 0.5);
  clips: static U-shapes that collide with nothing (PyBullet filters their cable
  contacts; the clip constraint carries them).
- Cable: a chain of ``n_links`` capsule bodies joined by ball joints, the first hinged at
  the anchor, as PyBullet's multibody. PyBullet's bending damping is a velocity motor
  capped at 0.004 N m, which is Coulomb friction in the joint: here ``frictionloss`` of the
  same 0.004 N m, MuJoCo's own term for it. Neither chain has bending or twist stiffness.
  The cable collides with the board only (no self-contact, as PyBullet's multibody).
- Grasps and clips: ``connect`` equality constraints (MuJoCo's point-to-point), declared
  inactive for every cable link when the model is built (a compiled model gains no
  elements) and switched on with their anchors written at run time: two per closed jaw,
  ``pad_span`` apart along the link, between the link and the holder body (whose frame is
  the TCP); one per clip, between the link and the slot point. Their force is the
  constraint's own (``efc_force``): the force the holder applies to the cable, in world
  axes. PyBullet caps a grasp constraint's force at 60 N (beyond it the cable drags through
  the pads); MuJoCo's equality constraints have no cap, and an arm pulling a taut cable
  against its anchor then drives the solver unstable. Here the cable **slips out of the jaw**
  once the grasp force has stayed above ``grasp_max_force`` for ``slip_s`` (5 ms): the grasp is
  released and logged in :attr:`MujocoCableWorld.slips`; a later clip then fails as a missed
  grasp would.
- Time constant of the constraints: 10 ms at every physics rate (at least ``2 dt``, MuJoCo's
  smallest stable one). Tied to ``2 dt`` it made a 1-kHz replay five times stiffer than a 240-Hz
  one: a jaw pressing the cable into a clip then tripped Franka's 20-N reflex at 1 kHz and not
  at 240 Hz.

Embodiments add their bodies to :attr:`MujocoCableWorld.spec` in ``attach`` (a compiled
model cannot gain bodies); :meth:`finalize` then compiles the model and lets the cable
settle, as PyBullet's world does at construction. Units: SI; ``time_step`` as PyBullet's.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._extras import require
from ..conventions import DEFAULT_PHYSICS_RATE_HZ, DEFAULT_SOLVER_ITERATIONS
from ..errors import InputError
from .board import BOARD_CENTER, BOARD_HALF_EXTENTS, BoardLayout
from .scene import CABLE_COLOR, Grasp, nearest_polyline_point

os.environ.setdefault("MUJOCO_GL", "egl")  # the package sets it on import too: mujoco reads it on its first import
mujoco = require("mujoco", "mujoco", purpose="the MuJoCo engine (--engine mujoco)")

CABLE_GROUP = 1
"""contype bit of the cable's capsules; the board's conaffinity (they collide with the board only)."""
BOARD_GROUP = 2
CABLE_FRICTION = 0.2
"""Sliding friction of cable-board contacts (PyBullet multiplies the board's 0.4 by the cable's 0.5)."""
JOINT_FRICTION_NM = 0.004
"""Coulomb friction in every cable joint (PyBullet's velocity motor cap)."""
# MuJoCo's default warning handler appends to MUJOCO_LOG.TXT in the working directory (a leftover file); the
# warnings that matter are read off MjData.warning instead (step: an unstable simulation is refused).
mujoco.set_mju_user_warning(lambda message: None)
_BAD = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                         mujoco.mjtWarning.mjWARN_BADQVEL)]
_EQUALITY = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
"""As a plain int: numpy compares an array with the binding's enum element by element in Python (100 us)."""
CONSTRAINT_TIMECONST_S = 0.01
"""Time constant of the grasp and clip constraints (s; critically damped), the same at every physics rate."""
PARK_Z = -5.0
"""Where bodies not yet placed wait (far below the board, out of every contact)."""


@dataclass
class _Slots:
    """Equality ids reserved per cable link: two pad points per hand, one per clip."""

    grasp: dict[str, np.ndarray]
    """hand -> (n_links, 2) equality ids."""
    clip: np.ndarray
    """(n_clips, n_links) equality ids."""


class MujocoCableWorld:
    """The MuJoCo board, clips and cable (see module docstring); same surface as ``CableWorld``."""

    def __init__(self, layout: BoardLayout, *, time_step: float = 1.0 / DEFAULT_PHYSICS_RATE_HZ,
                 pad_span: float = 0.016, solver_iterations: int = DEFAULT_SOLVER_ITERATIONS,
                 settle_s: float = 4.0, grasp_max_force: float = 60.0, slip_s: float = 0.005) -> None:
        self.layout = layout
        self.time_step = time_step
        self.pad_span = pad_span
        self.settle_s = settle_s
        self.grasp_max_force = grasp_max_force
        self.slip_steps = max(int(round(slip_s / time_step)), 1)
        self.slips: list[tuple[float, str, float]] = []
        """``(time s, hand, force N)`` of every grasp that slipped (see module docstring)."""
        self._over: dict[str, int] = {}
        self.t = 0.0
        self.steps = 0
        self._forces: dict[str, tuple[int, np.ndarray]] = {}
        self.solver_iterations = solver_iterations
        self.grasps: dict[str, Grasp] = {}
        self.clip_constraints: dict[int, int] = {}
        self._holder_names: dict[str, str] = {}
        self.spec = self._build_spec()
        self.model: Any = None
        """``mujoco.MjModel`` once :meth:`finalize` has compiled it."""
        self.data: Any = None
        """``mujoco.MjData`` once compiled."""
        self._renderer: Any = None

    # --- construction -------------------------------------------------------------------------

    def _build_spec(self):
        lay = self.layout
        spec = mujoco.MjSpec()
        spec.modelname = "tacumi_cable_world"
        opt = spec.option
        opt.timestep = self.time_step
        opt.gravity = [0.0, 0.0, -9.81]
        opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        opt.iterations = max(int(self.solver_iterations), 1)
        opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        # Newton: an arm holding the cable couples 3-g links to a 20-kg arm, which conjugate gradient needs 30-60
        # iterations for (300-500 us a step at 1 kHz); Newton converges in about 3 (260 us, the same forces).
        opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
        # Dense constraint Jacobians: MuJoCo's automatic choice goes sparse from 60 dofs, and the cable's 20 ball
        # joints with the holders or the two arms have 72-78; dense is twice as fast here (156 -> 74 us a step for
        # the cable on the board at 1 kHz), the same solution up to rounding.
        opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
        spec.visual.global_.offwidth = 640
        spec.visual.global_.offheight = 480
        world = spec.worldbody
        world.add_light(pos=[0.4, -0.3, 1.5], dir=[0, 0.2, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
        world.add_geom(name="board", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(BOARD_HALF_EXTENTS),
                       pos=list(BOARD_CENTER),
                       rgba=[0.82, 0.75, 0.6, 1], contype=BOARD_GROUP, conaffinity=CABLE_GROUP,
                       friction=[CABLE_FRICTION, 0.005, 0.0001])
        for k, clip in enumerate(lay.clips):
            body = world.add_body(name=f"clip{k}", pos=[clip.x, clip.y, 0.0],
                                  quat=[np.cos(clip.yaw / 2), 0, 0, np.sin(clip.yaw / 2)])
            for size, pos in lay.clip_boxes():
                body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=size, pos=pos, rgba=[0.2, 0.2, 0.2, 1],
                              contype=0, conaffinity=0)
        n, L, r = lay.n_links, lay.link_length, lay.cable_radius
        parent, pos = world, list(lay.anchor)
        mass = lay.cable_mass / n
        for j in range(n):
            link = parent.add_body(name=f"cable{j}", pos=pos)
            link.add_joint(name=f"cable{j}", type=mujoco.mjtJoint.mjJNT_BALL, frictionloss=JOINT_FRICTION_NM,
                           armature=1e-6)
            link.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[r, 0, 0, L - r, 0, 0], size=[r, 0, 0],
                          mass=mass, rgba=list(CABLE_COLOR), contype=CABLE_GROUP, conaffinity=BOARD_GROUP,
                          condim=3, friction=[CABLE_FRICTION, 0.005, 0.0001])
            parent, pos = link, [L, 0.0, 0.0]
        return spec

    def add_free_holder(self, hand: str, mass_kg: float) -> str:
        """A collision-free body of ``mass_kg`` on a free joint, its weight cancelled, to hold ``hand``'s grasps
        (a kinematic hand); it waits below the board until first placed. Before :meth:`finalize`."""
        name = f"holder_{hand}"
        body = self.spec.worldbody.add_body(name=name, pos=[0, 0, PARK_Z], gravcomp=1.0)
        body.add_freejoint(name=name)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, 0.045, 0.06], pos=[0, 0, -0.09], mass=mass_kg,
                      contype=0, conaffinity=0, rgba=[0.85, 0.4, 0.1, 1.0])
        self._holder_names[hand] = name
        return name

    def set_holder(self, hand: str, body_name: str) -> None:
        """Tie ``hand``'s grasps to body ``body_name`` (its frame = the TCP, e.g. a robot's ``tcp``); before
        :meth:`finalize`."""
        self._holder_names[hand] = body_name

    def _add_constraints(self) -> None:
        # A compiled model gains no elements: one inactive connect per pad point, hand and link, one per clip and
        # link; grasp() and clip() switch them on with their anchors.
        spec, lay, n = self.spec, self.layout, self.layout.n_links
        solref = [max(2 * self.time_step, CONSTRAINT_TIMECONST_S), 1.0]
        slots = _Slots({}, np.zeros((len(lay.clips), n), dtype=int))
        count = 0
        for hand, holder in self._holder_names.items():
            ids = np.zeros((n, 2), dtype=int)
            for j in range(n):
                for p in range(2):
                    spec.add_equality(name=f"grasp_{hand}_{j}_{p}", type=mujoco.mjtEq.mjEQ_CONNECT,
                                      objtype=mujoco.mjtObj.mjOBJ_BODY, name1=f"cable{j}", name2=holder,
                                      active=False, solref=solref)
                    ids[j, p] = count
                    count += 1
            slots.grasp[hand] = ids
        for k in range(len(lay.clips)):
            for j in range(n):
                spec.add_equality(name=f"clip{k}_{j}", type=mujoco.mjtEq.mjEQ_CONNECT, objtype=mujoco.mjtObj.mjOBJ_BODY,
                                  name1=f"cable{j}", name2="world", active=False, solref=solref)
                slots.clip[k, j] = count
                count += 1
        self._slots = slots

    def finalize(self) -> None:
        """Compile the model (embodiments have added their bodies) and let the cable settle."""
        self._add_constraints()
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._cable_bodies = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"cable{j}")
                                       for j in range(self.layout.n_links)])
        mujoco.mj_forward(m, self.data)
        for _ in range(int(round(self.settle_s / self.time_step))):
            mujoco.mj_step(m, self.data)
        mujoco.mj_kinematics(m, self.data)

    # --- state --------------------------------------------------------------------------------

    def cable_points(self) -> np.ndarray:
        """``(n_links + 1, 3)`` points along the cable: each joint, then the free end (m, world)."""
        d, ids = self.data, self._cable_bodies
        pts = d.xpos[ids]
        end = pts[-1] + d.xmat[ids[-1]].reshape(3, 3)[:, 0] * self.layout.link_length
        return np.vstack([pts, end])

    def link_point(self, link: int, fraction: float = 0.5) -> np.ndarray:
        b = self._cable_bodies[link]
        return self.data.xpos[b] + self.data.xmat[b].reshape(3, 3)[:, 0] * self.layout.link_length * fraction

    def link_direction(self, link: int) -> np.ndarray:
        return self.data.xmat[self._cable_bodies[link]].reshape(3, 3)[:, 0].copy()

    def link_at_arclength(self, s: float) -> tuple[int, float]:
        return self.layout.link_at_arclength(s)

    def nearest_cable_point(self, point: np.ndarray) -> tuple[int, float, float]:
        return nearest_polyline_point(self.cable_points(), point)

    # --- grasps and clips ---------------------------------------------------------------------

    def _activate(self, eq: int, link: int, fraction: float, anchor2: np.ndarray) -> None:
        self.model.eq_data[eq, :6] = [fraction * self.layout.link_length, 0.0, 0.0, *anchor2]
        self.data.eq_active[eq] = 1

    def grasp(self, name: str, link: int, fraction: float, T_world_tcp: np.ndarray,
              holder: tuple[int, int] | None = None, center_steps: int = 0) -> None:
        """As :meth:`CableWorld.grasp`: two point constraints ``pad_span`` apart, tied to ``name``'s holder
        (``holder`` is ignored: a MuJoCo holder is fixed when the model is built, :meth:`set_holder`)."""
        self.release(name)
        half = self.pad_span / 2 / self.layout.link_length
        fractions = np.clip([fraction - half, fraction + half], 0.02, 0.98)
        points_tcp = []
        ids = self._slots.grasp[name][link]
        for eq, f in zip(ids, fractions, strict=True):
            p_tcp = T_world_tcp[:3, :3].T @ (self.link_point(link, f) - T_world_tcp[:3, 3])
            self._activate(int(eq), link, float(f), p_tcp)
            points_tcp.append(p_tcp)
        grasp = Grasp((int(ids[0]), int(ids[1])), link, np.array(points_tcp), float(fraction), True)
        if center_steps > 0:
            grasp.start_centering(center_steps)
        self.grasps[name] = grasp

    def close_jaws(self) -> None:
        for grasp in self.grasps.values():
            if not grasp.close_step():
                continue
            for eq, p_tcp in zip(grasp.constraints, grasp.points_tcp, strict=True):
                self.model.eq_data[eq, 3:6] = p_tcp

    def move_grasp(self, name: str, T_world_tcp: np.ndarray) -> None:
        """Nothing to do: every MuJoCo grasp is tied to a holder body that moves itself."""

    def grasp_wrench_world(self, name: str, T_world_tcp: np.ndarray) -> np.ndarray:
        """``[f, tau]`` (N, Nm; world axes, torque about the TCP) the hand applies to the cable; zeros when open."""
        grasp = self.grasps.get(name)
        if grasp is None:
            return np.zeros(6)
        forces = self._grasp_forces(name)
        r = grasp.points_tcp @ T_world_tcp[:3, :3].T  # (2, 3) lever arms, world
        torque = r[:, [1, 2, 0]] * forces[:, [2, 0, 1]] - r[:, [2, 0, 1]] * forces[:, [1, 2, 0]]  # r x f
        return np.concatenate([forces.sum(axis=0), torque.sum(axis=0)])

    def _grasp_forces(self, name: str) -> np.ndarray:
        """(2, 3) force (N, world) the holder applies to the cable at each pad point in the last step."""
        cached = self._forces.get(name)
        if cached is not None and cached[0] == self.steps:
            return cached[1]
        d = self.data
        rows = np.flatnonzero(d.efc_type == _EQUALITY)
        out = np.zeros((2, 3))
        for i, eq in enumerate(self.grasps[name].constraints):
            mine = rows[d.efc_id[rows] == eq]
            if len(mine) == 3:
                # efc_force of a connect row acts on body 1 (the cable link) along +J: the holder's push on it.
                out[i] = d.efc_force[mine]
        self._forces[name] = (self.steps, out)
        return out

    def release(self, name: str) -> None:
        grasp = self.grasps.pop(name, None)
        self._forces.pop(name, None)
        if grasp is not None:
            for eq in grasp.constraints:
                self.data.eq_active[eq] = 0

    def is_grasped(self, name: str) -> bool:
        return name in self.grasps

    def clip(self, k: int, link: int, fraction: float) -> None:
        eq = int(self._slots.clip[k, link])
        self._activate(eq, link, fraction, self.layout.clips[k].slot_point(self.layout.slot_height))
        self.clip_constraints[k] = eq

    def add_hand_visual(self, name: str, color=(0.85, 0.4, 0.1, 1.0)) -> None:
        """A kinematic hand's holder body carries its visual box (:meth:`add_free_holder`): colour it."""
        body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, self._holder_names.get(name, ""))
        if body >= 0:
            self.model.geom_rgba[self.model.body_geomadr[body]] = color

    def set_hand_pose(self, name: str, T_world_tcp: np.ndarray) -> None:
        """The drawn hand follows its holder body (nothing to set)."""

    def step(self) -> None:
        """One physics step; then the positions (not the forces) are brought to the new state, as PyBullet's are,
        and a grasp pulled beyond ``grasp_max_force`` for ``slip_s`` slips (module docstring)."""
        mujoco.mj_step(self.model, self.data)
        if any(self.data.warning[w].number for w in _BAD):
            # MuJoCo resets the state and carries on: a replay would go on from the initial pose, plausibly wrong.
            raise InputError(f"the MuJoCo simulation went unstable at {self.t:.3f} s (NaN or huge accelerations; "
                             f"{1 / self.time_step:g} Hz physics): try a higher --physics-rate")
        mujoco.mj_kinematics(self.model, self.data)
        self.t += self.time_step
        self.steps += 1
        for hand in list(self.grasps):
            force = float(np.linalg.norm(self._grasp_forces(hand).sum(axis=0)))
            self._over[hand] = self._over.get(hand, 0) + 1 if force > self.grasp_max_force else 0
            if self._over[hand] >= self.slip_steps:
                self.release(hand)
                self.slips.append((self.t, hand, force))

    # --- rendering ----------------------------------------------------------------------------

    def render(self, width: int, height: int, view: np.ndarray, projection: np.ndarray) -> np.ndarray:
        """RGB ``(height, width, 3)`` uint8 from MuJoCo's renderer (EGL off screen), through the camera whose
        OpenGL ``view`` matrix is given (the projection's field of view is read from ``projection``)."""
        if self._renderer is None or (self._renderer.width, self._renderer.height) != (width, height):
            # torchvision imported after Mesa's EGL context exists segfaults inside its own import (exit 139: the
            # demo's segmenter stage after a MuJoCo render); imported before the first context, both work. Here, not
            # at module import: a run without the camera does not pay its 2-5 s.
            import torchvision  # noqa: F401
            try:
                self._renderer = mujoco.Renderer(self.model, height, width)
            except (mujoco.FatalError, RuntimeError, ImportError) as exc:
                raise InputError(f"MuJoCo cannot render off screen with MUJOCO_GL={os.environ.get('MUJOCO_GL')} "
                                 f"({str(exc).splitlines()[0]}); record without the camera (--no-camera) or set "
                                 "MUJOCO_GL to a platform this machine has (egl, osmesa)") from None
            # Shadows and reflections cost three quarters of a frame (32 against 9 ms at 64x48, software EGL).
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                         mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_HAZE):
                self._renderer.scene.flags[flag] = 0
        T_world_cam = np.linalg.inv(view)  # OpenGL camera: looks along -z, y up
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        forward = -T_world_cam[:3, 2]
        eye = T_world_cam[:3, 3]
        cam.lookat[:] = eye + forward
        cam.distance = 1.0
        cam.azimuth = float(np.degrees(np.arctan2(forward[1], forward[0])))
        cam.elevation = float(np.degrees(np.arcsin(np.clip(forward[2], -1, 1))))
        self.model.vis.global_.fovy = float(np.degrees(2 * np.arctan(1.0 / projection[1, 1])))
        self._renderer.update_scene(self.data, cam)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> MujocoCableWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
