"""The package's architecture: layers without import cycles, one robot model, typed stage contracts."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "tacumi_transfer"


def _subpackage_graph() -> dict[str, set[str]]:
    """Subpackage (or top module) -> the ones it imports, module-level and function-level imports alike."""
    graph = grimp.build_graph("tacumi_transfer")
    edges: dict[str, set[str]] = {}
    for module in graph.modules:
        parts = module.split(".")
        if len(parts) < 2:
            continue
        for imported in graph.find_modules_directly_imported_by(module):
            other = imported.split(".")
            if len(other) >= 2 and other[1] != parts[1]:
                edges.setdefault(parts[1], set()).add(other[1])
    return edges


def test_import_linter_contracts_are_kept():
    result = subprocess.run([sys.executable, "-c", "from importlinter.cli import lint_imports_command; "
                             "lint_imports_command()"], cwd=PACKAGE.parent, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "2 kept, 0 broken" in result.stdout
    assert "pipeline layers KEPT" in result.stdout
    assert "commands reach the segmenter through the pipeline KEPT" in result.stdout


def test_no_import_cycle_between_subpackages_counting_imports_inside_functions():
    edges = _subpackage_graph()
    # The graph includes imports written inside functions (the kind that hid the old cycles) ...
    assert "compare" in edges["segmentation"]
    # ... and has no cycle: a depth-first search finds no back edge.
    state: dict[str, int] = {}

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                pytest.fail(f"import cycle: {' -> '.join(path + [node, nxt])}")
            if nxt not in state:
                visit(nxt, path + [node])
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node, [])


_SIZED_CALLS = {"zeros", "ones", "empty", "full", "Ruckig", "InputParameter", "OutputParameter", "Trajectory",
                "range", "repeat", "tile", "eye"}


def test_no_module_outside_the_robot_model_hard_codes_the_joint_count():
    """No 7 sizes an array, a ruckig object, a loop or a slice outside robots/ (the count is RobotModel.dof)."""
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        if path.parent.name == "robots":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            sized = []
            if isinstance(node, ast.Call):
                name = getattr(node.func, "attr", getattr(node.func, "id", ""))
                if name in _SIZED_CALLS:
                    sized = [n for arg in node.args for n in ast.walk(arg)]
            elif isinstance(node, ast.Slice):
                sized = [n for part in (node.lower, node.upper) if part is not None for n in ast.walk(part)]
            if any(isinstance(n, ast.Constant) and type(n.value) is int and n.value == 7 for n in sized):
                offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert not offenders, offenders


def test_only_the_robot_model_names_the_panda_s_files():
    """The Panda's URDF, joint names and home posture come from robots/panda/robot.yaml via RobotModel."""
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        if path.parent.name == "robots":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and \
                    re.search(r"panda_(joint|link|description|finger)|panda\.urdf", node.value):
                offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: {node.value!r}")
    assert not offenders, "\n".join(offenders)


UR5_YAML = """
name: ur5
description: a 6-joint arm from example-robot-data, to prove nothing assumes the Panda's 7 joints
urdf: {package: example-robot-data, path: ur_description/urdf/ur5_robot.urdf}
arm_joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
flange: tool0
home: [0.0, -1.2, 1.4, -1.8, -1.57, 0.3]
limits:
  q_min: [-6.28, -6.28, -3.14, -6.28, -6.28, -6.28]
  q_max: [6.28, 6.28, 3.14, 6.28, 6.28, 6.28]
  dq_max: [3.15, 3.15, 3.15, 3.2, 3.2, 3.2]
  ddq_max: [15.0, 15.0, 15.0, 25.0, 25.0, 25.0]
  dddq_max: [5000.0, 5000.0, 5000.0, 8000.0, 8000.0, 8000.0]
  tau_max: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
  libfranka_margin: {velocity_epsilon: 1.0e-3, lost_packets: 3, control_period_s: 1.0e-3}
"""


@pytest.fixture
def with_ur5(tmp_path, monkeypatch):
    import shutil

    from tacumi_transfer.robots import robots_dir

    robots = tmp_path / "robots"
    shutil.copytree(robots_dir(), robots)
    (robots / "ur5").mkdir()
    (robots / "ur5" / "robot.yaml").write_text(UR5_YAML)
    monkeypatch.setenv("TACUMI_ROBOTS_DIR", str(robots))
    return robots


def test_a_second_robot_is_a_folder_and_every_kinematic_stage_takes_its_joint_count(with_ur5):
    import numpy as np
    import pybullet
    from pybullet_utils import bullet_client

    from tacumi_transfer.retiming import check_limits, retime
    from tacumi_transfer.robots import IkSolver, load_robot, robot_names
    from tacumi_transfer.sim.franka import SimFranka

    assert {"panda", "ur5"} <= set(robot_names())
    ur5 = load_robot("ur5")
    assert ur5.dof == 6 and ur5.model.existFrame("tcp")
    t = np.linspace(0.0, 3.0, 181)
    Q = ur5.q_home + 0.3 * np.sin(np.outer(t, [0.7, 0.5, 0.9, 0.4, 0.6, 0.8]))
    ik = IkSolver(ur5).solve_trajectory(ur5.fk_many(Q), Q[0])
    assert ik.q.shape == (len(t), 6) and ik.reached.all()
    traj = retime(t, {"left": Q, "right": Q}, None, robot="ur5")
    assert traj.q["left"].shape[1] == 6 and check_limits(traj.q["left"], limits=ur5.limits).ok
    bc = bullet_client.BulletClient(pybullet.DIRECT)
    try:
        arm = SimFranka.load(bc, np.eye(4), Q[10], robot="ur5")
        assert arm.dof == 6
        np.testing.assert_allclose(arm.T_world_link("tcp"), ur5.fk(Q[10]), atol=1e-6)
    finally:
        bc.disconnect()


def test_a_robot_description_with_a_wrong_joint_count_is_refused_in_one_line(with_ur5):
    from tacumi_transfer.errors import InputError
    from tacumi_transfer.robots.model import load_robot_spec

    (with_ur5 / "ur5" / "robot.yaml").write_text(UR5_YAML.replace("home: [0.0, -1.2, 1.4, -1.8, -1.57, 0.3]",
                                                                  "home: [0.0, -1.2, 1.4]"))
    with pytest.raises(InputError) as err:
        load_robot_spec("ur5")
    assert "robot.yaml" in str(err.value) and "home" in str(err.value) and "\n" not in str(err.value)
