"""`execute` against franky-sim (the libfranka network protocol on 127.x.y.z, MuJoCo FR3): a retimed FR3 skill
streamed end to end and recorded; pre-flight refusals before any motion; the FR3 model against MuJoCo's."""

from __future__ import annotations

import json
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import calibration_files, file_digest, one_clip_demo, true_rig

from tacumi_transfer.cli.main import main
from tacumi_transfer.episode import read_episode, write_episode
from tacumi_transfer.retiming import check_limits
from tacumi_transfer.robots import load_robot

pytest.importorskip("pylibfranka", reason="the [franka] extra is not installed")
pytest.importorskip("franky_sim", reason="the [franka] extra is not installed")

SERVER = Path(__file__).parent / "franka_sim_server.py"


def _free_loopback_host() -> str:
    """A 127.x.y.z address whose FCI port (1337, fixed by libfranka) is free on TCP and UDP."""
    rng = random.Random()
    for _ in range(50):
        host = f"127.{rng.randint(1, 254)}.{rng.randint(1, 254)}.{rng.randint(1, 254)}"
        try:
            for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
                with socket.socket(socket.AF_INET, kind) as s:
                    s.bind((host, 1337))
            return host
        except OSError:
            continue
    raise RuntimeError("no free loopback address for port 1337")


class SimServer:
    """franky-sim in a subprocess, started and ended by the test."""

    def __init__(self, q0) -> None:
        self.host = _free_loopback_host()
        self.proc = subprocess.Popen([sys.executable, str(SERVER), self.host, ",".join(f"{x:.9f}" for x in q0)],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.time() + 60
        line = ""
        while not line.startswith("ready"):
            line = self.proc.stdout.readline()
            if (not line and self.proc.poll() is not None) or time.time() > deadline:
                raise RuntimeError(f"franky-sim did not start: {line}")

    def joint_positions(self) -> np.ndarray:
        import pylibfranka as pf

        robot = pf.Robot(self.host, pf.RealtimeConfig.kIgnore)
        q = np.asarray(robot.read_once().q)
        del robot
        return q

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture(scope="module")
def fr3_retimed(tmp_path_factory):
    """A one-clip handheld demo mapped onto two FR3s and retimed (true calibration)."""
    root = tmp_path_factory.mktemp("fr3")
    demo = one_clip_demo(root / "demo.h5", 31)
    rig = true_rig(demo)
    cal = calibration_files(rig, root)
    latency = ",".join(f"{h}={rig.latency_s[h] * 1e3:.3f}" for h in ("left", "right"))
    assert main(["map", str(demo), *cal[:4], "--tracker-latency-ms", latency, "--robot", "fr3",
                 "--out", str(root / "mapped.h5"), "--json"]) == 0
    assert main(["retime", str(root / "mapped.h5"), "--out", str(root / "retimed.h5"), "--json"]) == 0
    return root / "retimed.h5"


def _short_skill(retimed, lo=0.3, hi=2.0) -> int:
    record = read_episode(retimed).metadata.stage
    spans = [s.robot_end - s.robot_start for s in record.skills]
    return next(i for i, d in enumerate(spans) if lo <= d <= hi)


def _skill_start(retimed, skill, arm="right") -> np.ndarray:
    ep = read_episode(retimed)
    s = ep.metadata.stage.skills[skill]
    stream = ep.streams[f"{arm}/joint_position"]
    return stream.data[np.searchsorted(stream.timestamps, s.robot_start - 1e-9)]


def test_fr3_forward_kinematics_agree_with_mujoco_menagerie_model():
    mujoco = pytest.importorskip("mujoco")
    import os
    import re

    import franky_sim

    assets = os.path.join(os.path.dirname(franky_sim.__file__), "assets")
    xml = re.sub(r'meshdir="[^"]*"', f'meshdir="{assets}/meshes"', open(os.path.join(assets, "fr3.xml")).read())
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    fr3 = load_robot("fr3")
    np.testing.assert_allclose(m.jnt_range[:7, 0], fr3.q_min, atol=1e-9)  # the FCI limits in robot.yaml
    np.testing.assert_allclose(m.jnt_range[:7, 1], fr3.q_max, atol=1e-9)
    frame = fr3.model.getFrameId("fr3_link7")
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(fr3.q_min, fr3.q_max)
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        T = fr3.fk(q, frame)
        np.testing.assert_allclose(T[:3, 3], d.xpos[m.body("fr3_link7").id], atol=1e-9)
        np.testing.assert_allclose(T[:3, :3], d.xmat[m.body("fr3_link7").id].reshape(3, 3), atol=1e-9)


def test_execute_streams_a_retimed_fr3_skill_and_records_the_robot(fr3_retimed, tmp_path, capsys):
    skill = _short_skill(fr3_retimed)
    q0 = _skill_start(fr3_retimed, skill)
    server = SimServer(q0)
    try:
        out = tmp_path / "executed.h5"
        capsys.readouterr()
        assert main(["execute", str(fr3_retimed), "--robot-ip", server.host, "--arm", "right", "--skill", str(skill),
                     "--out", str(out), "--json"]) == 0
        summary = json.loads(capsys.readouterr().out)
        q_end = server.joint_positions()
    finally:
        server.close()
    ep = read_episode(out)
    record = ep.metadata.stage
    assert record.stage == "executed" and record.completed and record.robot == "fr3"
    # franky-sim under load loses cycles: the commands then skip those plan samples (the arm stays on the
    # plan's clock), so sent + skipped is what was planned
    assert record.commands_sent + record.samples_skipped == record.commands_planned
    assert record.commands_sent == summary["commands_sent"] and record.samples_skipped == record.lost_cycles
    planned = read_episode(fr3_retimed)
    s = planned.metadata.stage.skills[skill]
    traj = planned.streams["right/joint_position"]
    keep = (traj.timestamps >= s.robot_start - 1e-9) & (traj.timestamps <= s.robot_end + 1e-9)
    commands = ep.streams["right/joint_position_command"].data
    t = ep.streams["right/joint_position"].timestamps
    lead_in, lead_out = record.lead_in_commands, record.lead_out_commands
    assert record.commands_planned == lead_in + keep.sum() + lead_out and lead_in > 0
    index = np.round((t - t[0]) / 1e-3).astype(int)  # each row's plan sample, by the robot's clock
    assert np.all(np.diff(index) >= 1) and index[-1] == record.commands_planned - 1
    in_skill = (index >= lead_in) & (index < lead_in + keep.sum())
    np.testing.assert_array_equal(commands[in_skill], traj.data[keep][index[in_skill] - lead_in])  # as planned
    np.testing.assert_allclose(t[index == lead_in], s.robot_start, atol=1e-9)  # on the retimed clock
    assert np.abs(commands[0] - ep.streams["right/joint_position"].data[0]).max() < 1e-3  # from where it stood
    q = ep.streams["right/joint_position"].data
    err = ep.streams["right/joint_position_command"].data - q
    np.testing.assert_allclose(ep.streams["right/joint_tracking_error"].data, err)
    # joint impedance tracking of the commanded path on franky-sim's MuJoCo FR3 (figure in the closing note)
    assert np.abs(err).max() == pytest.approx(summary["tracking_error_rad"]["max_rad"])
    assert summary["tracking_error_rad"]["max_rad"] < 0.02
    assert np.abs(q_end - commands[-1]).max() < 0.01  # the arm ended where its stop after the skill left it
    periods = ep.streams["right/control_period"].data
    assert np.median(periods) == pytest.approx(1e-3)
    # regression: `export mcap` of an executed recording ended in a traceback (its external-wrench estimates went
    # out as Float64 scalars, its command streams had no JointState field); every stream now goes out
    pytest.importorskip("rosbags", reason="the [ros] extra is not installed")
    from tacumi_transfer.interop.mcap import export_mcap

    counts = export_mcap(out, tmp_path / "executed.mcap")
    assert len(counts) >= len(ep.streams) and sum(counts.values()) > 0
    assert not np.any(ep.streams["right/ext_wrench_base"].data)  # franky-sim estimates no external wrench
    assert main(["validate", str(out)]) == 0


@pytest.mark.parametrize("case", ["beyond_limits", "start_far_away", "panda_trajectory"])
def test_execute_refuses_before_any_motion(case, fr3_retimed, tmp_path, capsys):
    skill = _short_skill(fr3_retimed)
    q0 = _skill_start(fr3_retimed, skill)
    retimed = tmp_path / "retimed.h5"
    retimed.write_bytes(fr3_retimed.read_bytes())
    server_q = q0.copy()
    if case == "beyond_limits":
        with h5py.File(retimed, "r+") as f:  # a step of 0.01 rad in 1 ms: 10 rad/s on joint 2
            d = f["streams/right/joint_position/data"][()]
            t = f["streams/right/joint_position/timestamps"][()]
            i = int(np.searchsorted(t, read_episode(fr3_retimed).metadata.stage.skills[skill].robot_start)) + 50
            d[i:, 1] += 0.01
            f["streams/right/joint_position/data"][...] = d
        expect = "exceeds fr3's velocity limit"
    elif case == "start_far_away":
        server_q[3] += 0.2
        expect = "0.200 rad from the trajectory's start on joint 4"
    else:
        with h5py.File(retimed, "r+") as f:
            meta = json.loads(f["metadata"].attrs["stage"])
            meta["robot"] = "panda"
            f["metadata"].attrs["stage"] = json.dumps(meta)
        expect = "retimed for panda"
    server = SimServer(server_q)
    try:
        capsys.readouterr()
        code = main(["execute", str(retimed), "--robot-ip", server.host, "--skill", str(skill),
                     "--out", str(tmp_path / "executed.h5")])
        err = capsys.readouterr().err
        q_after = server.joint_positions()
    finally:
        server.close()
    assert code == 2 and len(err.strip().splitlines()) == 1 and expect in err, err
    assert not (tmp_path / "executed.h5").exists()
    assert np.abs(q_after - server_q).max() < 2e-3  # nothing moved the arm


def test_execute_dry_run_and_a_missing_robot_are_one_line(fr3_retimed, capsys):
    code = main(["execute", str(fr3_retimed), "--robot-ip", _free_loopback_host(), "--dry-run"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot connect to a Franka" in err and len(err.strip().splitlines()) == 1


def _moving_execution(retimed, out):
    """franky-sim at the start of the longest skill and `execute` in a subprocess, one second into the motion."""
    import os
    import signal

    record = read_episode(retimed).metadata.stage
    skill = int(np.argmax([s.robot_end - s.robot_start for s in record.skills]))  # long enough to interrupt
    server = SimServer(_skill_start(retimed, skill))
    # A dropped ssh session hangs up a process started in it; one started under `nohup` ignores SIGHUP by design
    # (execute leaves an inherited SIG_IGN alone), so the child starts with SIGHUP's default whoever runs the suite.
    proc = subprocess.Popen([sys.executable, "-m", "tacumi_transfer", "execute", str(retimed), "--robot-ip",
                             server.host, "--skill", str(skill), "--out", str(out), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))
    line = proc.stderr.readline()  # the pre-flight passed: the arm is about to move
    assert "streaming" in line, line
    time.sleep(1.0)
    return server, proc


def _settled_joint_positions(server, still_rad=1e-3, window_s=0.3, limit_s=5.0):
    """The arm's joint positions once two readings `window_s` apart differ by less than `still_rad`.

    franky-sim holds the last commanded position with its joint PD once a motion ends; how long the light
    wrist joint takes to settle in wall time depends on the machine's load (the simulator slows under it),
    so the test waits for rest rather than sampling a fixed delay (CI once read joint 7 still creeping
    1.2 mrad per 0.3 s at 0.3 s). Returns (q, seconds waited) or (q, None) if it never settled.
    """
    start = time.time()
    q_prev = server.joint_positions()
    while time.time() - start < limit_s:
        time.sleep(window_s)
        q = server.joint_positions()
        if np.abs(q - q_prev).max() < still_rad:
            return q, time.time() - start
        q_prev = q
    return q_prev, None


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGHUP"])  # Ctrl-C, `timeout`/kill, a dropped ssh session
def test_ctrl_c_stops_the_arm_keeps_the_partial_recording_and_exits_130(fr3_retimed, tmp_path, sig):
    import signal

    out = tmp_path / "executed.h5"
    server, proc = _moving_execution(fr3_retimed, out)
    try:
        proc.send_signal(getattr(signal, sig))
        _, err = proc.communicate(timeout=60)
        q_rest, settle_s = _settled_joint_positions(server)
    finally:
        server.close()
    signum = getattr(signal, sig)
    assert proc.returncode == (130 if sig == "SIGINT" else 128 + signum), err
    lines = [line for line in err.splitlines() if line.startswith("tacumi-transfer:")]
    expected = "tacumi-transfer: interrupted" + ("" if sig == "SIGINT" else f" by {sig}")
    assert lines[-1] == expected, err
    assert out.exists(), err
    ep = read_episode(out)
    assert ep.metadata.stage.stopped == "interrupted" and not ep.metadata.stage.completed
    assert 0 < ep.metadata.stage.commands_sent < ep.metadata.stage.commands_planned
    # the arm comes to rest where the recorded controlled stop left it, rather than running on along the skill
    assert settle_s is not None, "the arm was still moving 5 s after execute exited"
    stop = ep.metadata.stage.stop_commands
    commands = ep.streams["right/joint_position_command"]
    assert stop > 0 and len(commands.timestamps) == ep.metadata.stage.commands_sent + stop  # the stop is recorded
    periods = ep.streams["right/control_period"].data
    # stamped by the robot's clock: one reported period apart (1 ms, more where franky-sim lost cycles)
    assert np.allclose(np.diff(commands.timestamps[-stop - 1:]), periods[-stop:], atol=1e-6)
    assert np.abs(commands.data[-1] - commands.data[-2]).max() < 1e-6  # the stop's last command is at rest
    q = ep.streams["right/joint_position"].data
    # the recording ends with the arm still: < 0.01 rad/s over its last 10 cycles in the robot's time, the very
    # samples the stop was judged on (a sum's rounding aside) ...
    speed = np.abs(q[-1] - q[-11]).max() / periods[-10:].sum()
    assert speed < 0.01 * (1 + 1e-9), f"{speed:.5f} rad/s at the end of a {stop}-cycle stop; periods {periods[-10:]}"
    # ... and it rests where the recording last measured and commanded it (within the impedance's steady error)
    assert np.abs(q_rest - q[-1]).max() < 5e-3 and np.abs(q_rest - commands.data[-1]).max() < 5e-3
    assert not list(tmp_path.glob(".*part"))


class LaggingArm:
    """A FrankaClient whose joints follow the command through a first-order lag (time constant 5 ms);
    on cycle ``press_at`` it sends this process a SIGINT, as a Ctrl-C on the terminal does. ``lost`` maps a
    cycle to the control cycles lost before it (libfranka then reports a longer period)."""

    def __init__(self, q0: np.ndarray, press_at: int, lost: dict[int, int] | None = None) -> None:
        self.q, self.dq, self.press_at, self.cycle, self.finished = q0.copy(), np.zeros(7), press_at, 0, []
        self.lost, self.time_ms = lost or {}, 0

    def info(self):
        from tacumi_transfer.execution.franka import RobotInfo

        return RobotInfo("fr3", "0.15.0", self.q.copy())

    def start(self) -> None:
        pass

    def step(self, command):
        import os
        import signal

        skipped = self.lost.get(self.cycle, 0)
        period = 0.0 if self.cycle == 0 else 1e-3 * (1 + skipped)
        self.time_ms += 0 if self.cycle == 0 else 1 + skipped
        q_command, finished = command(period, self.q.copy())
        state = {
            "q": self.q.copy(),
            "dq": self.dq.copy(),
            "q_d": np.asarray(q_command, float),
            "tau_J": np.zeros(7),
            "O_F_ext_hat_K": np.zeros(6),
            "K_F_ext_hat_K": np.zeros(6),
            "period_s": period,
            "time_s": 100.0 + self.time_ms * 1e-3,  # the robot's own clock, not the plan's
        }
        q_next = self.q + (np.asarray(q_command) - self.q) * 0.2  # 1 ms steps, tau = 5 ms
        self.dq, self.q = (q_next - self.q) / 1e-3, q_next
        self.finished.append(bool(finished))
        self.cycle += 1
        if self.cycle == self.press_at:
            os.kill(os.getpid(), signal.SIGINT)
        return state, np.asarray(q_command, float)

    def close(self) -> None:
        pass


def test_a_ctrl_c_during_streaming_is_read_as_a_flag_and_the_recorded_stop_ends_at_rest(fr3_retimed):
    """The SIGINT comes inside the client's step after the command went out (as it can after libfranka's
    writeOnce): raised there, the loop would not have counted that command and the stop would start one cycle
    back. Held as a flag read between cycles, the stop continues from the command really sent, ramps down,
    holds until the arm is still and ends the motion."""
    from tacumi_transfer.execution import execute, join_to_arm, plan_from_retimed

    record = read_episode(fr3_retimed).metadata.stage
    skill = int(np.argmax([s.robot_end - s.robot_start for s in record.skills]))
    plan = plan_from_retimed(fr3_retimed, "right", skill=skill)
    arm = LaggingArm(plan.q[0], press_at=700)
    with pytest.raises(KeyboardInterrupt) as caught:
        execute(plan, arm)
    result = caught.value.result
    plan = join_to_arm(plan, plan.q[0], load_robot("fr3").limits)  # what was sent: the skill and its lead-in
    stage = result.record
    assert stage.stopped == "interrupted" and not stage.completed
    assert stage.commands_sent == 700  # the flag is read at the next cycle
    assert arm.finished.count(True) == 1 and arm.finished[-1]  # motion_finished once, on the very last command
    assert len(arm.finished) == stage.commands_sent + stage.stop_commands
    commands = result.episode.streams["right/joint_position_command"].data
    q = result.episode.streams["right/joint_position"].data
    assert len(commands) == len(arm.finished) and len(q) == len(commands)
    np.testing.assert_array_equal(commands[:700], plan.q[:700])
    assert np.abs(np.diff(plan.q[690:700], axis=0)).max() > 1e-5  # it was interrupted while moving
    # the stop continues from the last sent command within the FR3's acceleration limits (no step back)
    ddq = (commands[700] - 2 * commands[699] + commands[698]) / 1e-3 ** 2
    assert np.all(np.abs(ddq) <= load_robot("fr3").limits.ddq_max * 1.01)
    assert np.abs(commands[-1] - commands[-2]).max() < 1e-9  # the stop's command ends at rest ...
    assert np.abs(q[-1] - q[-11]).max() < 1e-4 and np.abs(arm.q - commands[-1]).max() < 1e-3  # ... and so does the arm


def test_a_libfranka_error_mid_run_is_one_line_and_keeps_the_partial_recording(fr3_retimed, tmp_path):
    """The robot end goes away mid-motion (as after a reflex or a cable pull): libfranka raises, the run ends."""
    out = tmp_path / "executed.h5"
    server, proc = _moving_execution(fr3_retimed, out)
    server.proc.kill()
    server.proc.wait(10)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert len(err.strip().splitlines()) == 1 and "execution stopped after" in err and "libfranka" in err, err
    ep = read_episode(out)
    assert ep.metadata.stage.stopped.startswith("libfranka") and not ep.metadata.stage.completed
    assert 0 < ep.metadata.stage.commands_sent < ep.metadata.stage.commands_planned


@pytest.mark.parametrize("gap_rad", [0.0, 0.04])
def test_a_skill_that_starts_and_ends_moving_is_joined_to_the_arm_from_rest_to_rest_within_the_limits(
        fr3_retimed, gap_rad):
    """Regression: 18 of 19 skills start or end moving (up to 0.72 rad/s); ``execute --skill K`` commanded the jump
    from rest to that speed in 1 ms (72x the acceleration limit), a 0.04 rad start gap became a 40 rad/s first
    step, and ``motion_finished`` went out while the arm moved. Now a ruckig lead-in brings the arm from rest where
    it stands into the skill's first state, a ruckig stop ends it at rest, and every command sent, junctions
    included, keeps the FR3's limits by libfranka's 1-ms differences."""
    from tacumi_transfer.execution import execute, plan_from_retimed

    record = read_episode(fr3_retimed).metadata.stage
    plan0 = plan_from_retimed(fr3_retimed, "right")
    moving = [k for k, s in enumerate(record.skills) if 0.3 < s.robot_end - s.robot_start < 3.0
              and np.abs(np.diff(plan_from_retimed(fr3_retimed, "right", skill=k).q[:2], axis=0)).max() > 5e-5
              and np.abs(np.diff(plan_from_retimed(fr3_retimed, "right", skill=k).q[-2:], axis=0)).max() > 5e-5]
    assert moving, "no skill of this demo starts and ends moving"
    plan = plan_from_retimed(fr3_retimed, "right", skill=moving[0])
    assert len(plan0.q) > len(plan.q)
    q_arm = plan.q[0].copy()
    q_arm[3] += gap_rad
    arm = LaggingArm(q_arm, press_at=-1)
    result = execute(plan, arm)
    stage = result.record
    commands = result.episode.streams["right/joint_position_command"].data
    limits = load_robot("fr3").limits
    assert stage.completed and stage.lead_in_commands > 0 and stage.lead_out_commands > 0
    np.testing.assert_array_equal(commands[stage.lead_in_commands:stage.lead_in_commands + len(plan.q)], plan.q)
    sent = np.vstack([q_arm, q_arm, q_arm, commands, commands[-1:], commands[-1:], commands[-1:]])  # rest at both ends
    check = check_limits(sent, 1e-3, limits)
    assert max(check.velocity, check.acceleration, check.jerk) <= 1.0 + 1e-6, check
    assert np.abs(commands[-1] - commands[-2]).max() < 1e-6  # the last command is at rest (< 1 mrad/s) ...
    assert arm.finished.count(True) == 1 and arm.finished[-1]  # ... and carries motion_finished
    assert stage.commands_planned == len(commands) == stage.commands_sent


def test_regression_a_stop_is_judged_at_rest_on_the_reading_it_ends_on_and_in_the_robots_time():
    """CI read 1.97e-4 rad over a stop recording's last 10 samples: the stop was judged on the 10 cycles before
    the reading it ended on, and per sample rather than per second of the robot's clock."""
    from tacumi_transfer.execution.franka import REST_RAD_S, REST_WINDOW, _at_rest

    def log_of(speed_rad_s: float, period_s: float) -> tuple[dict, np.ndarray]:
        q = [np.full(7, speed_rad_s * period_s * k) for k in range(REST_WINDOW + 1)]
        return {"q": q[:-1], "period_s": [period_s] * REST_WINDOW}, q[-1]

    for period_s in (1e-3, 3e-3):  # 1-ms cycles, and every cycle 2 lost
        log, q = log_of(0.9 * REST_RAD_S, period_s)
        assert _at_rest(q, period_s, log)
        log, q = log_of(1.1 * REST_RAD_S, period_s)
        assert not _at_rest(q, period_s, log)
    log, q = log_of(0.0, 1e-3)  # still for 10 cycles, then this cycle's reading jumps
    assert not _at_rest(q + 2e-4, 1e-3, log)
    assert not _at_rest(q, 1e-3, {"q": log["q"][1:], "period_s": log["period_s"][1:]})  # too few cycles yet


def test_after_lost_cycles_the_command_and_the_recording_follow_the_robots_clock(fr3_retimed):
    """Regression: one plan sample went out per control cycle whatever period libfranka reported, and the
    recording was stamped with the plan's times, so after 176 lost cycles the arm ran 0.176 s behind the plan and
    the recording did not show the stall. Now each cycle sends the plan's sample at the robot's time and the
    recording is stamped by the robot's clock: a stall of 82 ms shows as an 83-ms gap, the arm stays on the plan."""
    from tacumi_transfer.execution import execute, join_to_arm, plan_from_retimed
    from tacumi_transfer.execution.franka import executed_platform

    record = read_episode(fr3_retimed).metadata.stage
    skill = int(np.argmax([s.robot_end - s.robot_start for s in record.skills]))
    plan = plan_from_retimed(fr3_retimed, "right", skill=skill)
    arm = LaggingArm(plan.q[0], press_at=-1, lost={300: 82, 900: 3})
    result = execute(plan, arm)
    joined = join_to_arm(plan, plan.q[0], load_robot("fr3").limits)
    stage, streams = result.record, result.episode.streams
    t = streams["right/joint_position"].timestamps
    commands = streams["right/joint_position_command"].data
    assert stage.completed and stage.lost_cycles == 85 and stage.samples_skipped == 85
    assert stage.commands_sent == len(joined.q) - 85 == len(t)
    gaps = np.diff(t)
    assert np.isclose(gaps, 0.083).sum() == 1 and np.isclose(gaps, 0.004).sum() == 1
    assert np.allclose(np.delete(gaps, np.flatnonzero(~np.isclose(gaps, 1e-3))), 1e-3)
    # each command is the plan's sample at the robot's time: no lag behind the plan after the stall
    index = np.round((t - joined.t[0]) / 1e-3).astype(int)
    np.testing.assert_array_equal(commands, joined.q[index])
    assert np.isclose(t[-1] - t[0], joined.t[-1] - joined.t[0])
    assert result.episode.metadata.platform == "sim"
    assert executed_platform("172.16.0.2") == "robot" and executed_platform("127.4.5.6") == "sim"


def test_the_rehearsal_a_plan_passed_is_recorded_with_its_execution(fr3_retimed, tmp_path):
    from tacumi_transfer.execution import execute, plan_from_retimed

    record = read_episode(fr3_retimed).metadata.stage
    skill = int(np.argmin([s.robot_end - s.robot_start for s in record.skills]))
    plan = plan_from_retimed(fr3_retimed, "right", skill=skill)
    plan.rehearsed = "rehearsal.h5"  # what execute --rehearsed sets once check_rehearsal passed
    result = execute(plan, LaggingArm(plan.q[0], press_at=-1))
    written = write_episode(tmp_path / "executed.h5", result.episode)
    assert read_episode(written).metadata.stage.rehearsed == "rehearsal.h5"


class PressingArm(LaggingArm):
    """A LaggingArm whose libfranka reports a known external wrench estimate: ``O_F_ext_hat_K`` (base axes)."""

    def __init__(self, q0: np.ndarray, wrench_base: np.ndarray) -> None:
        super().__init__(q0, press_at=-1)
        self.wrench_base = np.asarray(wrench_base, float)

    def step(self, command):
        state, q = super().step(command)
        state["O_F_ext_hat_K"] = self.wrench_base.copy()
        return state, q


@pytest.fixture(scope="module")
def executed_whole(fr3_retimed, tmp_path_factory):
    """The right arm's whole retimed trajectory executed on a lagging arm that reports a constant external
    wrench estimate, and that recording."""
    from tacumi_transfer.execution import execute, plan_from_retimed

    plan = plan_from_retimed(fr3_retimed, "right")
    wrench_base = np.array([0.5, -1.0, 2.0, 0.05, 0.0, -0.1])
    result = execute(plan, PressingArm(plan.q[0], wrench_base))
    path = write_episode(tmp_path_factory.mktemp("executed") / "executed.h5", result.episode)
    return path, wrench_base


def test_an_executed_run_lies_on_the_demo_clock_of_its_retimed_file(fr3_retimed, executed_whole):
    path, _ = executed_whole
    executed, retimed = read_episode(path), read_episode(fr3_retimed)
    stage = executed.metadata.stage
    t, demo_t = (executed.streams["right/demo_time"].timestamps, executed.streams["right/demo_time"].data)
    plan_t, plan_demo = (retimed.streams["right/demo_time"].timestamps, retimed.streams["right/demo_time"].data)
    inside = (t >= plan_t[0]) & (t <= plan_t[-1])
    np.testing.assert_allclose(demo_t[inside], np.interp(t[inside], plan_t, plan_demo), atol=1e-9)
    assert stage.lead_in_commands == 0 or np.all(demo_t[t < plan_t[0]] == plan_demo[0])  # held through the lead-in
    flange = executed.streams["right/flange_pose"].data
    tcp = executed.streams["right/tcp_pose"].data
    offset = np.linalg.norm(flange[:, :3] - tcp[:, :3], axis=1)
    assert np.allclose(offset, offset[0], atol=1e-9) and 0.05 < offset[0] < 0.5  # the gripper's length


def test_compare_reads_an_executed_run_through_franka_s_estimate_in_the_sensor_frame_and_names_unseen_events(
        fr3_retimed, executed_whole):
    from tacumi_transfer.compare import compare_episodes
    from tacumi_transfer.compare.api import FRANKA_ESTIMATE, replay_wrench
    from tacumi_transfer.transforms import matrix_from_xyzquat

    path, wrench_base = executed_whole
    run = replay_wrench(path)
    R = matrix_from_xyzquat(read_episode(path).streams["right/flange_pose"].data)[:, :3, :3]
    np.testing.assert_allclose(run.wrench_R[:, :3], np.einsum("nji,j->ni", R, wrench_base[:3]), atol=1e-9)
    np.testing.assert_allclose(run.wrench_R[:, 3:], np.einsum("nji,j->ni", R, wrench_base[3:]), atol=1e-9)
    assert run.sensing == FRANKA_ESTIMATE and not run.observes_events
    demo = fr3_retimed.parent / "demo.h5"
    result = compare_episodes(demo, path, true_rig(demo))["calibrated"]
    assert result.events == [] and result.extra["robot_wrench"] == FRANKA_ESTIMATE
    assert result.verdict.overall != "transfers" and "events_unobserved" in result.verdict.faults
    assert any("task events not observed" in r and "O_F_ext_hat_K" in r for r in result.verdict.reasons)
    assert len(result.skills) == len(read_episode(fr3_retimed).metadata.stage.skills)


def test_a_wrist_ft_bag_merged_into_an_execution_finds_its_clock_offset_and_compare_reads_its_contact(
        fr3_retimed, executed_whole, tmp_path, capsys):
    """Ground truth: a bag whose WrenchStamped is the tool's predicted weight and inertia at the recorded flange
    poses, a sensor bias, noise and a 3-N press, on a clock 1.0 s before the robot's start."""
    from bag_builders import EPOCH_NS, NS, Msgs, ros2_types, write_ros2_bag

    from tacumi_transfer.compare.api import MERGED_FT, replay_wrench
    from tacumi_transfer.episode.stages import base_poses
    from tacumi_transfer.replay.wrench import robot_tool_payload
    from tacumi_transfer.transforms import matrix_from_xyzquat
    from tacumi_transfer.wrench import GRAVITY_WORLD, payload_wrench

    path, _ = executed_whole
    executed = read_episode(path)
    t = executed.streams["right/flange_pose"].timestamps
    T_world_R = base_poses(executed.metadata.stage)["right"] @ matrix_from_xyzquat(
        executed.streams["right/flange_pose"].data)
    weight = payload_wrench(robot_tool_payload(), T_world_R, 1e-3, GRAVITY_WORLD)
    press = np.zeros((len(t), 6))
    middle = (t > t[0] + 0.4 * (t[-1] - t[0])) & (t < t[0] + 0.5 * (t[-1] - t[0]))
    press[middle, 2] = 3.0  # 3 N along the sensor's z
    bias = np.array([0.8, -0.4, 1.5, 0.02, -0.01, 0.03])
    rng = np.random.default_rng(0)
    reading = weight + press + bias + rng.normal(0, [0.02] * 3 + [0.001] * 3, (len(t), 6))
    # the sensor's clock: it started 1.0 s before the robot's recording and runs 1.0 s past it, at 1 kHz
    t_ft = np.arange(t[0] - 1.0, t[-1] + 1.0, 1e-3)
    rows = np.stack([np.interp(t_ft, t, reading[:, j]) for j in range(6)], axis=1)
    msgs = Msgs(ros2_types())
    stamps = [EPOCH_NS + int(round((x - t_ft[0]) * NS)) for x in t_ft]
    bag = write_ros2_bag(tmp_path / "wrist", {"/ft": ("geometry_msgs/msg/WrenchStamped",
                                                      [(ns, msgs.wrench(ns, w)) for ns, w in zip(stamps, rows,
                                                                                                 strict=True)])})
    (tmp_path / "topics.yaml").write_text("stamp: header\nplatform: robot\n"
                                          "streams:\n  right/ft_wrench: {topic: /ft}\n")
    merged = tmp_path / "merged.h5"
    digest = file_digest(path)
    capsys.readouterr()
    assert main(["import", "rosbag", str(bag), "--topics", str(tmp_path / "topics.yaml"), "--into", str(path),
                 "--out", str(merged), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert abs(report["offset_s"] - t_ft[0]) < 2e-3, report  # bag time 0 is robot time t_ft[0]
    assert report["correlation"] > 0.7  # the press and the noise are what the prediction lacks
    np.testing.assert_allclose(report["bias"], bias, atol=0.02)
    assert file_digest(path) == digest  # the input recording is not modified
    run = replay_wrench(merged)
    assert run.sensing == MERGED_FT
    err = run.wrench_R[:, :3] - press[:, :3]
    assert np.sqrt(np.mean(err ** 2)) < 0.1 and abs(np.median(run.wrench_R[middle, 2]) - 3.0) < 0.1
    demo = fr3_retimed.parent / "demo.h5"  # compare DEMO MERGED, as a user runs it
    rig = true_rig(demo)
    latency = ",".join(f"{h}={rig.latency_s[h] * 1e3:.3f}" for h in ("left", "right"))
    assert main(["compare", str(demo), str(merged), *calibration_files(rig, tmp_path), "--tracker-latency-ms",
                 latency, "--json"]) == 0
    verdict = json.loads(capsys.readouterr().out)["calibrated"]
    assert verdict["robot_wrench"] == MERGED_FT and "events_unobserved" in verdict["verdict"]["faults"]
    # merged into anything but an executed recording: one line, exit 2, nothing written
    assert main(["import", "rosbag", str(bag), "--topics", str(tmp_path / "topics.yaml"), "--into",
                 str(fr3_retimed), "--out", str(tmp_path / "wrong.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(fr3_retimed) in err and not (tmp_path / "wrong.h5").exists()


class ConnectionLog:
    """One simulated arm reached through several connections (``execute --repeat`` connects once per motion):
    each connection's commands are kept apart, so each can be checked by 1-ms finite differences."""

    def __init__(self, arm: LaggingArm) -> None:
        self.arm, self.motions = arm, []

    def connect(self):
        log = self.motions
        log.append([])
        arm = self.arm

        class Connection:
            def info(self):
                return arm.info()

            def start(self):
                pass

            def step(self, command):
                state, q = arm.step(command)
                log[-1].append(q)
                return state, q

            def close(self):
                pass

        return Connection()


def _far_travelling_skill(retimed) -> int:
    """The skill whose end lies farthest from its start in joint space (its return move is the longest)."""
    ep = read_episode(retimed)
    stream = ep.streams["right/joint_position"]
    gaps = []
    for s in ep.metadata.stage.skills:
        i, j = np.searchsorted(stream.timestamps, [s.robot_start - 1e-9, s.robot_end - 1e-9])
        gaps.append(np.abs(stream.data[min(j, len(stream.data) - 1)] - stream.data[i]).max())
    return int(np.argmax(gaps))


def test_repeated_executions_return_the_arm_to_the_start_within_the_limits_and_are_numbered(fr3_retimed):
    from tacumi_transfer.execution import plan_from_retimed
    from tacumi_transfer.execution.franka import execute_repeated

    plan = plan_from_retimed(fr3_retimed, "right", skill=_far_travelling_skill(fr3_retimed))
    assert np.abs(plan.q[-1] - plan.q[0]).max() > 0.05  # the arm must really travel back
    robot = ConnectionLog(LaggingArm(plan.q[0], press_at=-1))
    returns = []
    runs = list(execute_repeated(plan, robot.connect, 3, before_return=returns.append))
    assert [(r.record.run, r.record.runs, r.record.completed) for r in runs] == [(k, 3, True) for k in (1, 2, 3)]
    assert returns == [2, 3] and len(robot.motions) == 5  # run, back, run, back, run
    limits = load_robot("fr3").limits
    for motion in robot.motions:
        check = check_limits(np.asarray(motion), 1e-3, limits)
        assert max(check.position, check.velocity, check.acceleration, check.jerk) <= 1.0 + 1e-6, check
    for back in robot.motions[1::2]:  # each move back ends at the plan's start (to ruckig's 1e-5), at rest
        assert np.abs(back[-1] - plan.q[0]).max() < 1e-5 and np.abs(back[-1] - back[-2]).max() < 1e-6
    for run in runs:  # every run starts where the plan does (the lag of the move back, not a jump)
        q = run.episode.streams["right/joint_position"].data
        assert np.abs(q[0] - plan.q[0]).max() < 1e-3
        assert run.episode.metadata.episode_id.endswith(f"_run{run.record.run:02d}")


def test_a_move_back_to_the_start_lower_than_the_run_itself_goes_is_refused_before_anything_moves(fr3_retimed):
    from tacumi_transfer.errors import InputError
    from tacumi_transfer.execution import plan_from_retimed
    from tacumi_transfer.execution.franka import return_to_start

    plan = plan_from_retimed(fr3_retimed, "right", skill=_short_skill(fr3_retimed))
    model = load_robot("fr3")
    floor = model.fk_many(plan.q, model.flange_id)[:, 2, 3].min()
    low = plan.q[0].copy()
    low[1] = min(low[1] + 0.6, model.q_max[1] - 0.05)  # the shoulder leans forward: the flange goes down
    low[3] = max(low[3] - 0.3, model.q_min[3] + 0.05)
    assert model.fk(low, model.flange_id)[2, 3] < floor - 0.02
    with pytest.raises(InputError, match="below the .* m the run itself reaches"):
        return_to_start(plan, low, model)
    back = return_to_start(plan, plan.q[-1], model)  # the run's own end: a move it may make
    assert np.abs(back.q[-1] - plan.q[0]).max() < 1e-5 and np.abs(back.q[0] - plan.q[-1]).max() == 0


def test_execute_repeat_writes_each_run_where_compare_finds_the_robots_runs(fr3_retimed, tmp_path, capsys):
    skill = _short_skill(fr3_retimed)
    server = SimServer(_skill_start(fr3_retimed, skill))
    out = tmp_path / "executed.h5"
    stale = tmp_path / "executed.ensemble" / "robot_02.h5"  # of an earlier, longer series: not this one's
    stale.parent.mkdir()
    stale.write_bytes(b"old")
    try:
        capsys.readouterr()
        assert main(["execute", str(fr3_retimed), "--robot-ip", server.host, "--skill", str(skill), "--repeat", "2",
                     "--out", str(out), "--json"]) == 0
        summary = json.loads(capsys.readouterr().out)
    finally:
        server.close()
    member = tmp_path / "executed.ensemble" / "robot_01.h5"
    assert [r["run"] for r in summary["runs"]] == [1, 2] and summary["runs"][1]["out"] == str(member)
    assert all(r["completed"] for r in summary["runs"]) and not stale.exists()
    from tacumi_transfer.episode.members import robot_members

    assert robot_members(out) == [member]
    stages = [read_episode(p).metadata.stage for p in (out, member)]
    assert [(s.run, s.runs, s.skill) for s in stages] == [(1, 2, skill), (2, 2, skill)]
    q0 = _skill_start(fr3_retimed, skill)
    assert np.abs(read_episode(member).streams["right/joint_position"].data[0] - q0).max() < 0.01  # back at start


def test_execute_repeat_on_a_real_arm_without_a_terminal_is_refused_before_connecting(fr3_retimed, tmp_path,
                                                                                       capsys):
    assert main(["execute", str(fr3_retimed), "--robot-ip", "172.16.0.2", "--repeat", "3",
                 "--out", str(tmp_path / "e.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--yes" in err[0] and "cannot connect" not in err[0], err
    assert not any(tmp_path.iterdir())


def test_compare_tests_repeated_executions_as_the_robots_runs_and_refuses_a_run_of_another_skill(fr3_retimed,
                                                                                                 tmp_path):
    from tacumi_transfer.compare import compare_episodes
    from tacumi_transfer.compare.api import Ensembles
    from tacumi_transfer.errors import InputError
    from tacumi_transfer.execution import execute, plan_from_retimed
    from tacumi_transfer.execution.franka import execute_repeated

    plan = plan_from_retimed(fr3_retimed, "right")
    robot = ConnectionLog(PressingArm(plan.q[0], np.array([0.5, -1.0, 2.0, 0.05, 0.0, -0.1])))
    paths = [write_episode(tmp_path / f"run{r.record.run}.h5", r.episode)
             for r in execute_repeated(plan, robot.connect, 3)]
    demo = fr3_retimed.parent / "demo.h5"
    result = compare_episodes(demo, paths[0], true_rig(demo), ensembles=Ensembles(robot=paths[1:]))["calibrated"]
    test = result.test
    assert test is not None and (test.robot_runs, test.reference_runs) == (3, 1)
    assert test.min_p == pytest.approx(1 / 4) and "underpowered" in result.verdict.faults  # the demo alone
    other = plan_from_retimed(fr3_retimed, "right", skill=_short_skill(fr3_retimed))
    single = execute(other, LaggingArm(other.q[0], press_at=-1))
    wrong = write_episode(tmp_path / "skill.h5", single.episode)
    with pytest.raises(InputError, match="differs from the one it repeats in its skill"):
        compare_episodes(demo, paths[0], true_rig(demo), ensembles=Ensembles(robot=[paths[1], wrong]))


def test_regression_a_ctrl_c_during_the_move_back_is_not_written_as_the_next_run(fr3_retimed):
    """The move back between two runs of ``--repeat`` was executed like a run, so a Ctrl-C during it left its
    stopped commands in the interruption's result, which ``execute`` then wrote as run k. Now it carries none."""
    from tacumi_transfer.execution import plan_from_retimed
    from tacumi_transfer.execution.franka import InterruptedExecution, execute_repeated

    plan = plan_from_retimed(fr3_retimed, "right", skill=_far_travelling_skill(fr3_retimed))
    arm = LaggingArm(plan.q[0], press_at=-1)
    robot = ConnectionLog(arm)
    runs = []

    def press_soon(k):  # a Ctrl-C 20 cycles into the move back
        arm.press_at = arm.cycle + 20

    with pytest.raises(InterruptedExecution) as caught:
        for run in execute_repeated(plan, robot.connect, 3, before_return=press_soon):
            runs.append(run)
    assert [r.record.run for r in runs] == [1] and caught.value.result is None
    assert len(robot.motions) == 2 and np.abs(np.diff(np.asarray(robot.motions[1])[-2:], axis=0)).max() < 1e-6
