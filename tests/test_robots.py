"""robots/: gripper geometry, mounting on the Panda flange, Franka limits."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from tacumi_transfer.robots import default_gripper, load_robot

Q_HOME = load_robot("panda").q_home
FLANGE = load_robot("panda").flange


def test_planning_velocity_limits_match_libfranka_margins():
    limits = load_robot("panda").limits
    np.testing.assert_allclose(limits.dq_max_planning, [2.129, 2.1515, 2.144, 2.1365, 2.564, 2.549, 2.549], atol=1e-4)


def test_limits_file_matches_example_robot_data_position_limits():
    model = load_robot("panda").model
    limits = load_robot("panda").limits
    np.testing.assert_allclose(model.lowerPositionLimit[:7], limits.q_min, atol=1e-4)
    np.testing.assert_allclose(model.upperPositionLimit[:7], limits.q_max, atol=1e-4)


def test_gripper_mounts_on_the_panda_flange():
    """Appending the gripper at panda_link8 puts its TCP where T_flange_tcp says."""
    panda = pin.buildModelFromUrdf(str(load_robot("panda").urdf_path))  # the plain URDF, without our added tcp frame
    gripper = default_gripper()
    mounted = pin.appendModel(panda, gripper.model, panda.getFrameId(FLANGE), pin.SE3.Identity())
    data = mounted.createData()
    q = pin.neutral(mounted)
    q[:7] = Q_HOME
    pin.framesForwardKinematics(mounted, data, q)
    T_flange = data.oMf[mounted.getFrameId(FLANGE)]
    T_tcp = data.oMf[mounted.getFrameId("tcp")]
    np.testing.assert_allclose(T_flange.actInv(T_tcp).homogeneous, gripper.T("handle", "tcp"), atol=1e-12)


def test_tcp_lies_between_the_fingertip_pads_on_the_tool_axis():
    T = default_gripper().T("handle", "tcp")
    np.testing.assert_allclose(T[:3, :3], np.eye(3))
    assert T[0, 3] == pytest.approx(0.0) and T[1, 3] == pytest.approx(0.0) and 0.15 < T[2, 3] < 0.25


def test_regression_the_assembled_urdf_folder_is_removed_when_the_process_exits():
    # every process that built a robot for the simulator used to leave a tacumi-panda-* folder in /tmp:
    # the parent's is removed at its exit (not at a forked child's), a pool worker's at the worker's exit
    import subprocess
    import sys
    from pathlib import Path

    code = ("import os, multiprocessing as mp\nfrom concurrent.futures import ProcessPoolExecutor\n"
            "from tacumi_transfer.robots.urdf import robot_urdf_path\n"
            "def build(_):\n    return str(robot_urdf_path('panda'))\n"
            "if __name__ == '__main__':\n"  # the toolkit's pools: workers leave at shutdown, not killed
            "    with ProcessPoolExecutor(1, mp_context=mp.get_context('fork')) as pool:\n"
            "        worker = list(pool.map(build, [0]))[0]\n"
            "    p = robot_urdf_path('panda')\n"
            "    if os.fork() == 0:\n        raise SystemExit(0)\n"
            "    os.wait()\n    assert p.is_file()\n    print(p)\n    print(worker)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    parent, worker = out.stdout.split()
    assert parent != worker
    assert not Path(parent).parent.exists()
    assert not Path(worker).parent.exists()
