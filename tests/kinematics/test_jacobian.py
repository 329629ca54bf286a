"""Pose, Jacobian and pose error of batched D-H chains against closed forms, finite differences and
pytorch_kinematics' own Jacobian."""

import math

import numpy as np
import pytest
import torch

from graphmatic_pl.kinematics import dh_chain, load_family
from graphmatic_pl.kinematics.jacobian import (
    ENTRYWISE_MIN_ROWS,
    _kinematics_entrywise,
    _kinematics_matrices,
    dh_kinematics,
    pose_error,
    rotation_log,
)
from tests.closed_form import dof3_pose, elementary_product, rodrigues

PATHS = {"matrices": _kinematics_matrices, "entrywise": _kinematics_entrywise}


def tables(family: str, count: int, seed: int = 0):
    fam = load_family(family)
    rng = np.random.default_rng(seed)
    return [fam.dh_table(fam.sample_link_lengths(rng)) for _ in range(count)]


def stacked(rows) -> dict[str, torch.Tensor]:
    return {k: torch.tensor(np.stack([getattr(t, k) for t in rows])) for k in ("a", "d", "alpha", "theta_off")}


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("family", ["dof3", "dof5", "dof6"])
def test_pose_is_the_product_of_elementary_transforms_one_arm_per_row(path, family):
    rows = tables(family, 9)
    theta = torch.rand(9, len(rows[0].a), dtype=torch.float64, generator=torch.Generator().manual_seed(1)) * 7 - 1
    position, rotation, _ = PATHS[path](theta, **stacked(rows))
    for k, table in enumerate(rows):
        expected = elementary_product(theta[k].numpy(), table.a, table.d, table.alpha, table.theta_off)
        np.testing.assert_allclose(position[k].numpy(), expected[:3, 3], atol=1e-14)
        np.testing.assert_allclose(rotation[k].numpy(), expected[:3, :3], atol=1e-14)


def test_pose_of_the_3dof_arm_in_closed_form():
    table = tables("dof3", 1)[0]
    theta = torch.rand(300, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(2)) * 2 * math.pi
    dh = {k: torch.tensor(getattr(table, k)) for k in ("a", "d", "alpha", "theta_off")}
    position, rotation, _ = dh_kinematics(theta, **dh)  # 300 rows: the entrywise path
    want_p, want_r = dof3_pose(theta.numpy(), table.d[0], table.a[1], table.a[2])
    np.testing.assert_allclose(position.numpy(), want_p, atol=1e-14)
    np.testing.assert_allclose(rotation.numpy(), want_r, atol=1e-14)


@pytest.mark.parametrize("path", PATHS)
def test_jacobian_matches_central_differences_of_the_pose(path):
    rows = tables("dof6", 5, seed=3)
    dh = stacked(rows)
    theta = torch.rand(5, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(4)) * 2 * math.pi
    position, rotation, jacobian = PATHS[path](theta, **dh)
    h = 1e-6
    for i in range(6):
        step = torch.zeros(6, dtype=torch.float64)
        step[i] = h
        p_plus, r_plus, _ = PATHS[path](theta + step, **dh)
        p_minus, r_minus, _ = PATHS[path](theta - step, **dh)
        np.testing.assert_allclose(((p_plus - p_minus) / (2 * h)).numpy(), jacobian[:, :3, i].numpy(), atol=1e-8)
        # the world-frame angular velocity: log(R(+h) R(-h)^T) / 2h
        omega = rotation_log(r_plus @ r_minus.transpose(-1, -2))[0] / (2 * h)
        np.testing.assert_allclose(omega.numpy(), jacobian[:, 3:, i].numpy(), atol=1e-8)


def test_jacobian_matches_pytorch_kinematics():
    table = tables("dof6", 1, seed=5)[0]
    chain = dh_chain(table, dtype=torch.float64)
    theta = torch.rand(40, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(6)) * 2 * math.pi
    dh = {k: torch.tensor(getattr(table, k)) for k in ("a", "d", "alpha", "theta_off")}
    for path in PATHS.values():
        _, _, jacobian = path(theta, **dh)
        np.testing.assert_allclose(jacobian.numpy(), chain.jacobian(theta).numpy(), atol=1e-13)


def test_both_paths_agree_and_the_public_function_switches_by_size():
    rows = tables("dof5", ENTRYWISE_MIN_ROWS + 1, seed=7)
    dh = stacked(rows)
    theta = torch.rand(len(rows), 5, dtype=torch.float64, generator=torch.Generator().manual_seed(8)) * 7
    for a, b in zip(_kinematics_matrices(theta, **dh), _kinematics_entrywise(theta, **dh)):
        np.testing.assert_allclose(a.numpy(), b.numpy(), atol=1e-14)
    small = {k: v[:3] for k, v in dh.items()}
    for a, b in zip(dh_kinematics(theta[:3], **small), _kinematics_matrices(theta[:3], **small)):
        assert torch.equal(a, b)
    for a, b in zip(dh_kinematics(theta, **dh), _kinematics_entrywise(theta, **dh)):
        assert torch.equal(a, b)


def test_rotation_log_inverts_the_exponential_from_zero_to_pi():
    generator = torch.Generator().manual_seed(9)
    axis = torch.randn(3000, 3, dtype=torch.float64, generator=generator)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    angle = torch.rand(3000, dtype=torch.float64, generator=generator) * math.pi
    angle[:100] = 10.0 ** -torch.arange(100, dtype=torch.float64).remainder(12)  # 1 .. 1e-11 rad
    angle[100:200] = math.pi - 10.0 ** -torch.arange(100, dtype=torch.float64).remainder(9)  # up to pi - 1e-8
    vector = axis * angle[:, None]
    got, got_angle = rotation_log(rodrigues(vector))
    np.testing.assert_allclose(got_angle.numpy(), angle.numpy(), rtol=1e-9, atol=1e-15)
    # near pi a rotation and its opposite are within |2 pi - 2 angle| of each other; far from it, exact
    np.testing.assert_allclose(got[200:].numpy(), vector[200:].numpy(), atol=1e-12)
    np.testing.assert_allclose(got[:100].numpy(), vector[:100].numpy(), rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(got[100:200].numpy(), vector[100:200].numpy(), atol=1e-7)


def test_pose_error_of_a_known_offset():
    rotation = rodrigues(torch.tensor([[0.3, -0.2, 0.1]], dtype=torch.float64))
    position = torch.tensor([[0.1, 0.2, 0.3]], dtype=torch.float64)
    turn = rodrigues(torch.tensor([[0.0, 0.0, 0.25]], dtype=torch.float64))
    target_p, target_r = position + torch.tensor([[0.03, 0.0, -0.04]], dtype=torch.float64), turn @ rotation
    error, pos_err, rot_err = pose_error(position, rotation, target_p, target_r)
    np.testing.assert_allclose(error.numpy(), [[0.03, 0.0, -0.04, 0.0, 0.0, 0.25]], atol=1e-15)
    assert pos_err.item() == pytest.approx(0.05, abs=1e-15) and rot_err.item() == pytest.approx(0.25, abs=1e-15)
    zero, zero_p, zero_r = pose_error(position, rotation, position, rotation)
    assert zero.abs().max() == 0 and zero_p.item() == 0 and zero_r.item() == 0


@pytest.mark.parametrize("gap", [0.0, 1e-12, 1e-9, 1e-6])
def test_rotation_log_at_and_next_to_pi(gap):
    axis = torch.tensor([[1.0, 2.0, -2.0], [0.0, 0.0, 1.0], [0.6, -0.8, 0.0]], dtype=torch.float64) / \
        torch.tensor([[3.0], [1.0], [1.0]], dtype=torch.float64)
    vector = axis * (math.pi - gap)
    got, angle = rotation_log(rodrigues(vector))
    np.testing.assert_allclose(angle.numpy(), math.pi - gap, atol=1e-12)
    err = torch.minimum((got - vector).norm(dim=-1), (got + vector).norm(dim=-1)) if gap == 0 else \
        (got - vector).norm(dim=-1)  # at pi exactly, +axis and -axis are the same rotation
    assert err.max() <= 1e-9, err


def test_rotation_log_keeps_every_digit_from_154_degrees_to_pi():
    generator = torch.Generator().manual_seed(0)
    axis = torch.randn(20000, 3, dtype=torch.float64, generator=generator)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    gap = 10 ** (-torch.rand(20000, dtype=torch.float64, generator=generator) * 2.5 - 0.35)  # 0.45 .. 1.4e-3 rad
    vector = axis * (math.pi - gap)[:, None]
    got, _ = rotation_log(rodrigues(vector))
    assert (got - vector).norm(dim=-1).max() <= 5e-14  # 1e-15 here; the skew-based vector alone: 1.6e-13


def test_quat_to_matrix_normalises_a_quaternion_first():
    from graphmatic_pl.kinematics.pose import matrix_to_quat, quat_to_matrix, rpy_to_matrix

    rot = rpy_to_matrix(torch.tensor([[0.3, -0.4, 1.2], [2.0, 0.1, -2.5]], dtype=torch.float64))
    quat = matrix_to_quat(rot)
    torch.testing.assert_close(quat_to_matrix(quat), rot, atol=1e-12, rtol=0)
    torch.testing.assert_close(quat_to_matrix(3.0 * quat), rot, atol=1e-12, rtol=0)  # any length, one rotation
    # (pytorch_kinematics' conversion handles the length too: this guards the contract, not our division)
