"""Wrench change of frame {G} -> {R}: Pinocchio act, static equilibrium, the paper's sign note."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from tacumi_transfer.wrench import map_wrench, point_force_wrench


@pytest.fixture
def frames():
    rng = np.random.default_rng(0)
    T_world_G = pin.SE3(pin.rpy.rpyToMatrix(rng.normal(size=3)), rng.normal(size=3))
    T_world_R = pin.SE3(pin.rpy.rpyToMatrix(rng.normal(size=3)), rng.normal(size=3))
    return T_world_G, T_world_R


def test_vectorised_mapping_equals_se3_act_on_force(frames):
    T_world_G, T_world_R = frames
    T_R_G = T_world_R.actInv(T_world_G)
    W = np.random.default_rng(1).normal(size=(20, 6))
    expected = np.stack([T_R_G.act(pin.Force(w)).vector for w in W])
    np.testing.assert_allclose(map_wrench(T_R_G, W), expected, atol=1e-12)


def test_point_force_gives_the_same_wrench_in_every_frame(frames):
    """Static equilibrium: a force F at point P expressed about G, mapped to R, equals it computed about R."""
    T_world_G, T_world_R = frames
    F_world = np.array([3.0, -1.0, 7.5])
    P_world = np.array([0.2, 0.4, -0.1])
    w_G = point_force_wrench(T_world_G.rotation.T @ F_world, T_world_G.actInv(P_world))
    w_R = point_force_wrench(T_world_R.rotation.T @ F_world, T_world_R.actInv(P_world))
    np.testing.assert_allclose(map_wrench(T_world_R.actInv(T_world_G), w_G), w_R, atol=1e-12)


def test_equilibrium_holds_after_mapping(frames):
    """Two opposite forces with a couple: the net wrench is zero in G and stays zero in R."""
    T_world_G, T_world_R = frames
    F = np.array([1.0, 2.0, 3.0])
    P1, P2 = np.array([0.1, 0.0, 0.0]), np.array([0.3, -0.2, 0.1])
    w1 = point_force_wrench(F, P1)
    w2 = point_force_wrench(-F, P2)
    couple = np.concatenate([np.zeros(3), -(w1[3:] + w2[3:])])
    net_G = w1 + w2 + couple
    np.testing.assert_allclose(map_wrench(T_world_R.actInv(T_world_G), net_G), np.zeros(6), atol=1e-12)


def test_regression_paper_sign_note_literal_reading_is_wrong(frames):
    """Reading the seed paper's r_GR literally (from O_G to O_R) breaks equilibrium; our map does not."""
    T_world_G, T_world_R = frames
    T_R_G = T_world_R.actInv(T_world_G)
    F_world, P_world = np.array([0.0, 0.0, -10.0]), np.array([0.5, 0.1, 0.3])
    w_G = point_force_wrench(T_world_G.rotation.T @ F_world, T_world_G.actInv(P_world))
    w_R = point_force_wrench(T_world_R.rotation.T @ F_world, T_world_R.actInv(P_world))
    R, p = T_R_G.rotation, T_R_G.translation  # p: O_G in R (from O_R to O_G)
    literal = np.concatenate([R @ w_G[:3], R @ w_G[3:] + np.cross(-p, R @ w_G[:3])])
    assert not np.allclose(literal, w_R, atol=1e-6)
    np.testing.assert_allclose(map_wrench(T_R_G, w_G), w_R, atol=1e-12)
