"""The task world's embodiments in MuJoCo: a human's two hands and a Franka pair with the TacUMI gripper.

Same commands, same TCP and the same readings as their PyBullet counterparts
(:class:`~tacumi_transfer.sim.hands.HumanHands`, :class:`~tacumi_transfer.sim.franka.FrankaPair`);
only the engine calls differ.

**Hands**: a collision-free 5 kg body per hand on a free joint, its weight cancelled
(``gravcomp``), given before each step the velocity that carries it to the next pose and set
exactly onto that pose after it, as in PyBullet: the constraint solver sees the hand's
velocity, so a held cable does not trail it.

**Arms**: the robot + gripper URDF (:func:`tacumi_transfer.robots.urdf.build_robot_urdf`) through
MuJoCo's URDF compiler with fixed links kept as bodies (``fusestatic="false"``: ``handle`` and
``tcp`` must exist), attached twice with the prefixes ``left/`` and ``right/``. Joint control
is a PD law per joint, ``tau = kp (q* - q) + kv (dq* - dq)`` capped at the robot's ``tau_max``,
written as MuJoCo's affine actuator ``kp (u - q) - kv dq`` with ``u = q* + (kv / kp) dq*``;
its velocity term is integrated implicitly (``implicitfast``). The controller adds the
arm's own gravity and Coriolis torques (``qfrc_bias`` of the previous step) and the inertial
torque of the commanded acceleration (``M(q) ddq*``, ``ddq*`` the commanded velocity's
difference over one step), as Franka's controller tracks its 1-kHz commands within a fraction of a
millimetre, so the PD terms only correct errors (without the inertial term the TCP lagged by about
a millimetre, and a jaw passing 2-3 mm above a clip's slot captured it there); the gripper's weight
still flows through the flange, which the wrist sensor must see. The wrist F/T is MuJoCo's
force and torque sensors at a site in ``handle`` = {R}: they report the interaction between
``handle`` and its parent (the flange) in the site frame; the sign is chosen so the reading is
what the tool puts on the flange, as the PyBullet arm's reading (checked against it on a
static posture by the tests).

**The wrist reading is evaluated by inverse dynamics of the step just taken.** MuJoCo computes
its sensors in the step's forward pass, from the *explicit* acceleration; the implicit
integrator then moves the joints with a different one, since the PD law's damping is
integrated implicitly (``dt kv / I`` is about 4 at the wrist at 240 Hz). The tool's inertial
force in the sensor then disagrees with the motion the poses record, and tared with the tool
model the reading kept 1-2 N sd of the arm's 11-Hz servo ringing and 0.13 N mean (0.27 N p95)
after the comparison's 4-Hz low-pass with nothing held (seed 5100's first one-clip demo); the
robot ensemble's peak force in the first idle skill read 0.6-0.8 N above the hands'. So after
each step the reading is MuJoCo's own sensor from ``mj_inverse`` at the step's start pose
``q_k`` with the acceleration it realised, ``(v_k+1 - v_k) / dt``, and the step's mean velocity
``(v_k + v_k+1) / 2`` (the velocity terms then agree to second order with the central differences
a tare takes of the poses: at ``v_k`` a fast swing kept 0.4 N, at the mean 0.03 N). The same
sensor, now consistent with the motion: nothing held, 0.001 N mean after the low-pass; held, the
tared reading's |f| equals the grasp constraints' own force to 0.1 %; a fast free swing of every
joint, 0.03 N after the low-pass (10 N before; PyBullet's reading 4.5 N). These readings describe
the state one step before the world's clock, and are stamped so (``readings_lag_steps``).
The inverse dynamics runs on a copy of the model without the cable's contacts and the joints'
friction: given the accelerations, MuJoCo's inverse computes each constraint's force from its own
rows, and only the grasp constraints and the arms' contacts act on a handle, so the readings are
bit-identical while a step's 110-130 constraint rows drop to the grasps' 6 (half the call's cost).

Collisions: left-arm geoms collide with right-arm geoms only (contype/conaffinity bits), so
neither arm touches itself, the board, the clips or the cable, as the PyBullet pair filters.
"""

from __future__ import annotations

import copy
from functools import cache

import numpy as np
import pinocchio as pin

from ..conventions import HANDS
from ..robots import load_robot
from ..robots.urdf import build_robot_urdf
from ..transforms import quat_wxyz_from_rotation
from .embodiment import Embodiment
from .franka import PoseCommand
from .mujoco_scene import MujocoCableWorld, mujoco

ARMS = HANDS
ARM_BITS = {"left": (4, 8), "right": (8, 4)}
"""(contype, conaffinity) per arm: each collides with the other only."""
KP = 4000.0
"""Joint stiffness of the tracking PD law (N m/rad)."""
KV = 120.0
"""Joint damping of the tracking PD law (N m s/rad)."""
ARMATURE = 0.1
"""Reflected motor inertia per joint (kg m^2; MuJoCo Menagerie's Panda has 0.1). Without it the PD law's
stiffness, explicit in the integrator, rings the light wrist at 240 Hz (F/T sd 3-15 N holding nothing)."""


class MujocoHumanHands(Embodiment):
    """Two kinematic hands in the MuJoCo world (see module docstring)."""

    HAND_MASS_KG = 5.0
    world: MujocoCableWorld

    def __init__(self) -> None:
        self.poses: dict[str, np.ndarray] = {}
        self._next: dict[str, np.ndarray] = {}
        self._adr: dict[str, tuple[int, int]] = {}

    def attach(self, world: MujocoCableWorld) -> None:
        self.world = world
        for hand in self.hands:
            world.add_free_holder(hand, self.HAND_MASS_KG)

    def _addresses(self, hand: str) -> tuple[int, int]:
        if hand not in self._adr:
            m = self.world.model
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"holder_{hand}")
            self._adr[hand] = (int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]))
        return self._adr[hand]

    def _place(self, hand: str, T: np.ndarray) -> None:
        qadr, _ = self._addresses(hand)
        position, quaternion = slice(qadr, qadr + 3), slice(qadr + 3, qadr + 3 + 4)  # a free joint's qpos
        self.world.data.qpos[position] = T[:3, 3]
        self.world.data.qpos[quaternion] = quat_wxyz_from_rotation(T[:3, :3])
        self.poses[hand] = np.array(T, dtype=float)

    def T_world_tcp(self, hand: str) -> np.ndarray:
        return self.poses[hand]

    def holder(self, hand: str) -> tuple[int, int]:
        return -1, -1  # the MuJoCo world ties grasps to the holder body it made for ``hand``

    def apply(self, command: dict[str, np.ndarray]) -> None:
        dt, d = self.world.time_step, self.world.data
        for hand in self.hands:
            T1 = command[hand]
            if hand not in self.poses:
                self._place(hand, T1)  # appears at its first commanded pose
            T0 = self.poses[hand]
            _, vadr = self._addresses(hand)
            d.qvel[vadr:vadr + 3] = (T1[:3, 3] - T0[:3, 3]) / dt
            d.qvel[vadr + 3:vadr + 6] = pin.log3(T0[:3, :3].T @ T1[:3, :3]) / dt  # a free joint's: body axes
        self._next = command

    def settle(self) -> None:
        for hand in self.hands:
            self._place(hand, self._next[hand])
        mujoco.mj_kinematics(self.world.model, self.world.data)


@cache
def _arm_urdf(robot: str) -> str:
    text = build_robot_urdf(robot)
    tag = ('<mujoco><compiler fusestatic="false" discardvisual="true" strippath="false" balanceinertia="true"/>'
           '</mujoco>')
    start = text.index(">", text.index("<robot")) + 1
    return text[:start] + tag + text[start:]


class MujocoFrankaPair(Embodiment):
    """Two arms at ``T_world_base`` starting at ``q0``; command ``{arm: (q, dq)}`` joint targets."""

    has_geometry = True
    readings_lag_steps = 1
    """:meth:`robot_readings` describe the step's start state (module docstring)."""
    world: MujocoCableWorld

    def __init__(self, T_world_base: dict[str, np.ndarray], q0: dict[str, np.ndarray], robot: str = "panda") -> None:
        self.robot = robot
        self.model_ = load_robot(robot)
        self.T_world_base = {a: np.asarray(T, dtype=float) for a, T in T_world_base.items()}
        self.q0 = {a: np.asarray(q, dtype=float) for a, q in q0.items()}

    def attach(self, world: MujocoCableWorld) -> None:
        self.world = world
        spec = world.spec
        for arm in ARMS:
            child = mujoco.MjSpec.from_string(_arm_urdf(self.robot))
            T = self.T_world_base[arm]
            frame = spec.worldbody.add_frame(pos=T[:3, 3], quat=quat_wxyz_from_rotation(T[:3, :3]))
            spec.attach(child, frame=frame, prefix=f"{arm}/")
            contype, conaffinity = ARM_BITS[arm]
            for body in spec.bodies:
                if body.name.startswith(f"{arm}/"):
                    for geom in body.geoms:
                        geom.contype, geom.conaffinity = contype, conaffinity
            handle = spec.body(f"{arm}/handle")
            handle.add_site(name=f"{arm}/ft", pos=[0, 0, 0])
            spec.add_sensor(name=f"{arm}/ft_force", type=mujoco.mjtSensor.mjSENS_FORCE,
                            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"{arm}/ft")
            spec.add_sensor(name=f"{arm}/ft_torque", type=mujoco.mjtSensor.mjSENS_TORQUE,
                            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"{arm}/ft")
            for name, tau in zip(self.model_.spec.arm_joints, self.model_.limits.tau_max, strict=True):
                spec.joint(f"{arm}/{name}").armature = ARMATURE
                spec.add_actuator(name=f"{arm}/{name}", target=f"{arm}/{name}",
                                  trntype=mujoco.mjtTrn.mjTRN_JOINT,
                                  gaintype=mujoco.mjtGain.mjGAIN_FIXED, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                                  gainprm=[KP] + [0.0] * 9, biasprm=[0.0, -KP, -KV] + [0.0] * 7,
                                  forcelimited=True, forcerange=[-float(tau), float(tau)])
            world.set_holder(arm, f"{arm}/tcp")

    def bind(self) -> None:
        """Resolve addresses once the world is compiled, and put the arms at ``q0``."""
        m, d = self.world.model, self.world.data
        joints = self.model_.spec.arm_joints
        self._qadr = {a: np.array([m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{a}/{n}")]
                                   for n in joints]) for a in ARMS}
        self._vadr = {a: np.array([m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{a}/{n}")]
                                   for n in joints]) for a in ARMS}
        self._act = {a: np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{a}/{n}") for n in joints])
                     for a in ARMS}
        self._tcp = {a: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{a}/tcp") for a in ARMS}
        self._ft = {a: (int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{a}/ft_force")]),
                        int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{a}/ft_torque")]))
                    for a in ARMS}
        self._geom_arm = np.zeros(m.ngeom, dtype=np.int8)
        """Per geom: 1 on the left arm, 2 on the right, 0 elsewhere."""
        for k, a in enumerate(ARMS, start=1):
            self._geom_arm[(m.geom_contype == ARM_BITS[a][0]) & (m.geom_conaffinity == ARM_BITS[a][1])] = k
        for a in ARMS:
            d.qpos[self._qadr[a]] = self.q0[a]
            d.qvel[self._vadr[a]] = 0.0
        mujoco.mj_forward(m, d)
        self._qdd = np.zeros(m.nv)
        self._tau_ff = np.zeros(m.nv)
        self._dq_cmd: dict[str, np.ndarray] = {}
        self._inverse_model = copy.copy(m)
        """The model the wrist readings' inverse dynamics runs on (module docstring): the world's, less the
        constraints no force reaches the handles through (cable-board contacts, joint friction)."""
        self._inverse_model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)
        off_arm = self._geom_arm == 0
        self._inverse_model.geom_contype[off_arm] = 0
        self._inverse_model.geom_conaffinity[off_arm] = 0
        self._inverse = mujoco.MjData(self._inverse_model)
        """Scratch data for the wrist readings' inverse dynamics."""
        self._drive({a: (self.q0[a], np.zeros(len(joints))) for a in ARMS})

    def T_world_tcp(self, hand: str) -> np.ndarray:
        d, b = self.world.data, self._tcp[hand]
        T = np.eye(4)
        T[:3, :3] = d.xmat[b].reshape(3, 3)
        T[:3, 3] = d.xpos[b]
        return T

    def holder(self, hand: str) -> tuple[int, int]:
        return self._tcp[hand], -1

    def apply(self, command: dict) -> None:
        """``command``: ``{arm: (q, dq)}`` joint targets (rad, rad/s)."""
        self._drive(command)

    def _drive(self, command: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        m, d = self.world.model, self.world.data
        self._qdd[:] = 0.0
        for arm, (q, dq) in command.items():
            dq = np.asarray(dq, dtype=float)
            d.ctrl[self._act[arm]] = np.asarray(q) + (KV / KP) * dq
            self._qdd[self._vadr[arm]] = (dq - self._dq_cmd.get(arm, dq)) / self.world.time_step
            self._dq_cmd[arm] = dq
        self._start = (d.qpos.copy(), d.qvel.copy(), d.eq_active.copy())  # the next step's start state
        mujoco.mj_mulM(m, d, self._tau_ff, self._qdd)  # M(q) qdd*: the arms' rows only (no inertia couples them)
        for arm in command:
            v = self._vadr[arm]
            d.qfrc_applied[v] = d.qfrc_bias[v] + self._tau_ff[v]

    def arm_contact(self) -> tuple[float, list[str]]:
        """Total normal force (N) the two arms press on each other after the last step, and the touching links."""
        m, d = self.world.model, self.world.data
        total, links = 0.0, set()
        if d.ncon == 0:
            return total, []
        # Vectorised over the step's contacts (mostly the cable's on the board): a Python loop over them cost 78 us.
        geom1, geom2 = d.contact.geom1, d.contact.geom2
        between = np.flatnonzero(self._geom_arm[geom1] * self._geom_arm[geom2] == 2)  # one left, one right
        force = np.zeros(6)
        for i in between:
            mujoco.mj_contactForce(m, d, int(i), force)
            total += float(force[0])
            for g in (geom1[i], geom2[i]):
                links.add(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]))
        return total, sorted(links)

    def robot_readings(self):
        """Per arm ``(q, dq, tau, F/T)`` at the last step's start state, the F/T by inverse dynamics of the
        acceleration the step realised at its mean velocity (module docstring)."""
        m, d, inv = self._inverse_model, self.world.data, self._inverse
        q, dq, eq_active = self._start
        m.eq_data[:] = self.world.model.eq_data  # the grasps' and clips' anchors, written at run time
        inv.qpos[:], inv.qvel[:], inv.eq_active[:] = q, 0.5 * (dq + d.qvel), eq_active
        inv.qacc[:] = (d.qvel - dq) / self.world.time_step
        mujoco.mj_inverse(m, inv)
        out = {}
        for a in ARMS:
            f, t = self._ft[a]
            # MuJoCo's sensor: the force the flange applies to the handle subtree; the tool puts its opposite on it.
            ft = -np.concatenate([inv.sensordata[f:f + 3], inv.sensordata[t:t + 3]])
            # tau: the step's forward pass computed the motor torques at the same start state
            out[a] = (q[self._qadr[a]].copy(), dq[self._vadr[a]].copy(),
                      d.actuator_force[self._act[a]] + d.qfrc_applied[self._vadr[a]], ft)
        return out


class MujocoTeleoperatedFrankaPair(MujocoFrankaPair):
    """The pair commanded by TCP poses (``{arm: T_world_tcp}``) through a
    :class:`~tacumi_transfer.sim.franka.PoseCommand`, as PyBullet's teleoperated pair."""

    def __init__(self, T_world_base: dict[str, np.ndarray], start: dict[str, np.ndarray], robot: str = "panda") -> None:
        self.pose = PoseCommand(T_world_base, start, robot)
        super().__init__(T_world_base, self.pose.q0, robot)

    def apply(self, command: dict) -> None:
        """``command``: ``{arm: T_world_tcp}``."""
        self._drive(self.pose.targets(command, self.world.time_step))
