"""Pose error metrics against values computed by hand."""

from __future__ import annotations

import math

import pytest
import torch

from graphmatic_pl.kinematics.pose import matrix_to_quat, rpy_to_matrix
from graphmatic_pl.metrics import (
    angle_difference,
    euler_error_deg,
    geodesic_error_deg,
    geodesic_error_deg_from_matrix,
    position_error_cm,
    summarize,
)

F64 = torch.float64


def deg(*values: float) -> torch.Tensor:
    return torch.deg2rad(torch.tensor(values, dtype=F64))


def quat_axis_angle(axis: tuple[float, float, float], angle: float) -> torch.Tensor:
    a = torch.tensor(axis, dtype=F64)
    a = a / a.norm()
    return torch.cat([torch.tensor([math.cos(angle / 2)], dtype=F64), math.sin(angle / 2) * a])


# --- position -----------------------------------------------------------------------------------


def test_position_error_3_4_5():
    pred = torch.zeros(1, 3)
    target = torch.tensor([[0.03, 0.04, 0.0]])
    err = position_error_cm(pred, target)
    assert err.shape == (1,)
    torch.testing.assert_close(err, torch.tensor([5.0]))


def test_position_error_batch_and_symmetry():
    pred = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]], dtype=F64)
    target = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, -0.01]], dtype=F64)
    torch.testing.assert_close(position_error_cm(pred, target), torch.tensor([0.0, 1.0], dtype=F64))
    torch.testing.assert_close(position_error_cm(target, pred), position_error_cm(pred, target))


# --- angle difference ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("a_deg", "b_deg", "expected_deg"),
    [
        (359.5, 0.2, 0.7),
        (0.2, 359.5, 0.7),
        (10.0, -10.0, 20.0),
        (170.0, -170.0, 20.0),
        (0.0, 180.0, 180.0),
        (720.0 + 5.0, -5.0, 10.0),
        (90.0, 90.0, 0.0),
    ],
)
def test_angle_difference(a_deg, b_deg, expected_deg):
    d = angle_difference(deg(a_deg), deg(b_deg))
    torch.testing.assert_close(torch.rad2deg(d), torch.tensor([expected_deg], dtype=F64))


def test_angle_difference_range_and_broadcast():
    a = torch.linspace(-20.0, 20.0, 401, dtype=F64).unsqueeze(1)
    b = torch.linspace(-7.0, 7.0, 15, dtype=F64)
    d = angle_difference(a, b)
    assert d.shape == (401, 15)
    assert (d >= 0).all() and (d <= math.pi + 1e-12).all()
    # Agrees with the atan2 formula of the wrapped difference.
    torch.testing.assert_close(d, torch.atan2(torch.sin(a - b), torch.cos(a - b)).abs())


def test_angle_difference_bad_shapes():
    with pytest.raises(ValueError, match="broadcastable"):
        angle_difference(torch.zeros(3), torch.zeros(4))


# --- Euler error --------------------------------------------------------------------------------


def test_euler_error_by_hand():
    pred = torch.zeros(1, 3, dtype=F64)
    target = deg(10.0, -20.0, 350.0).unsqueeze(0)
    err = euler_error_deg(pred, target)
    assert err.shape == (1,)
    torch.testing.assert_close(err, torch.tensor([40.0 / 3.0], dtype=F64))


def test_euler_error_zero_for_equal_and_wrapped():
    rpy = deg(30.0, 45.0, -170.0).unsqueeze(0)
    torch.testing.assert_close(euler_error_deg(rpy, rpy), torch.zeros(1, dtype=F64))
    torch.testing.assert_close(
        euler_error_deg(rpy, rpy + 2 * math.pi), torch.zeros(1, dtype=F64), atol=1e-10, rtol=0
    )


# --- geodesic error -----------------------------------------------------------------------------


def test_geodesic_identity_vs_90_about_x():
    identity = torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=F64)
    rx90 = quat_axis_angle((1.0, 0.0, 0.0), math.pi / 2).unsqueeze(0)
    torch.testing.assert_close(geodesic_error_deg(identity, rx90), torch.tensor([90.0], dtype=F64))
    torch.testing.assert_close(geodesic_error_deg(rx90, identity), torch.tensor([90.0], dtype=F64))
    rot_i = rpy_to_matrix(torch.zeros(1, 3, dtype=F64))
    rot_x = rpy_to_matrix(deg(90.0, 0.0, 0.0).unsqueeze(0))
    torch.testing.assert_close(geodesic_error_deg_from_matrix(rot_i, rot_x), torch.tensor([90.0], dtype=F64))


def test_geodesic_sign_invariant():
    q = quat_axis_angle((1.0, -2.0, 0.5), 1.234).unsqueeze(0)
    torch.testing.assert_close(geodesic_error_deg(q, -q), torch.zeros(1, dtype=F64), atol=1e-12, rtol=0)
    torch.testing.assert_close(geodesic_error_deg(q, q), torch.zeros(1, dtype=F64), atol=1e-12, rtol=0)
    other = quat_axis_angle((0.0, 1.0, 1.0), 0.4).unsqueeze(0)
    torch.testing.assert_close(geodesic_error_deg(q, -other), geodesic_error_deg(q, other))
    torch.testing.assert_close(geodesic_error_deg(-q, other), geodesic_error_deg(q, other))


def test_geodesic_composition_angle():
    # q2 = q1 * r where r rotates by a known angle: the error is that angle, whatever q1 is.
    q1 = quat_axis_angle((0.3, 0.2, -0.9), 2.5)
    for angle in (0.1, 1.0, 2.0, 3.0, math.pi):
        r = quat_axis_angle((-1.0, 4.0, 2.0), angle)
        aw, av = q1[0], q1[1:]
        bw, bv = r[0], r[1:]
        q2 = torch.cat([(aw * bw - av @ bv).reshape(1), aw * bv + bw * av + torch.linalg.cross(av, bv)])
        err = geodesic_error_deg(q1.unsqueeze(0), q2.unsqueeze(0))
        torch.testing.assert_close(err, torch.tensor([math.degrees(angle)], dtype=F64))


@pytest.mark.parametrize("angle", [1e-4, 1e-6, 1e-8])
def test_geodesic_small_angles_accurate(angle):
    identity = torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=F64)
    q = quat_axis_angle((1.0, 2.0, 3.0), angle).unsqueeze(0)
    expected = torch.tensor([math.degrees(angle)], dtype=F64)
    torch.testing.assert_close(geodesic_error_deg(identity, q), expected, rtol=1e-6, atol=0)
    rot_i = torch.eye(3, dtype=F64).unsqueeze(0)
    rot_q = rpy_to_matrix(torch.tensor([[angle, 0.0, 0.0]], dtype=F64))
    torch.testing.assert_close(geodesic_error_deg_from_matrix(rot_i, rot_q), expected, rtol=1e-6, atol=0)


def test_geodesic_not_unit_norm_inputs():
    q1 = quat_axis_angle((0.0, 0.0, 1.0), 0.0).unsqueeze(0) * 3.0
    q2 = quat_axis_angle((0.0, 0.0, 1.0), math.pi / 3).unsqueeze(0) * 0.5
    torch.testing.assert_close(geodesic_error_deg(q1, q2), torch.tensor([60.0], dtype=F64))


def test_quaternion_and_matrix_geodesic_agree():
    gen = torch.Generator().manual_seed(0)
    rpy1 = (torch.rand(64, 3, generator=gen, dtype=F64) - 0.5) * 2 * math.pi
    rpy2 = (torch.rand(64, 3, generator=gen, dtype=F64) - 0.5) * 2 * math.pi
    rot1, rot2 = rpy_to_matrix(rpy1), rpy_to_matrix(rpy2)
    from_quat = geodesic_error_deg(matrix_to_quat(rot1), matrix_to_quat(rot2))
    from_matrix = geodesic_error_deg_from_matrix(rot1, rot2)
    torch.testing.assert_close(from_quat, from_matrix)
    assert (from_quat >= 0).all() and (from_quat <= 180.0 + 1e-9).all()


def test_gimbal_lock_euler_large_geodesic_small():
    # At pitch = +90 deg, Rz(yaw) Ry(90) Rx(roll) depends only on yaw - roll.
    rpy1 = torch.tensor([[0.3, math.pi / 2, 0.5]], dtype=F64)
    rpy2 = torch.tensor([[0.3 + 1.0, math.pi / 2, 0.5 + 1.0]], dtype=F64)
    rot1, rot2 = rpy_to_matrix(rpy1), rpy_to_matrix(rpy2)
    torch.testing.assert_close(rot1, rot2)  # the same rotation

    geo = geodesic_error_deg(matrix_to_quat(rot1), matrix_to_quat(rot2))
    torch.testing.assert_close(geo, torch.zeros(1, dtype=F64), atol=1e-6, rtol=0)
    torch.testing.assert_close(
        geodesic_error_deg_from_matrix(rot1, rot2), torch.zeros(1, dtype=F64), atol=1e-6, rtol=0
    )
    euler = euler_error_deg(rpy1, rpy2)
    torch.testing.assert_close(euler, torch.tensor([2.0 * math.degrees(1.0) / 3.0], dtype=F64))
    assert euler.item() > 30.0


def test_gradients_flow():
    pred = torch.tensor([[0.9, 0.1, 0.2, 0.3]], dtype=F64, requires_grad=True)
    target = torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=F64)
    geodesic_error_deg(pred, target).sum().backward()
    assert pred.grad is not None and torch.isfinite(pred.grad).all()


# --- shapes -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fn", "good"),
    [
        (position_error_cm, (5, 3)),
        (euler_error_deg, (5, 3)),
        (geodesic_error_deg, (5, 4)),
        (geodesic_error_deg_from_matrix, (5, 3, 3)),
    ],
)
def test_shape_errors(fn, good):
    ok = torch.zeros(good)
    assert fn(ok, ok).shape == (5,)
    with pytest.raises(ValueError, match="shape"):
        fn(torch.zeros(5, 7), ok)
    with pytest.raises(ValueError, match="shape"):
        fn(ok, ok[0])  # missing batch dimension
    with pytest.raises(ValueError, match="same number of rows"):
        fn(ok, ok[:4])
    with pytest.raises(ValueError, match="floating-point"):
        fn(ok.long(), ok)


# --- summarize ----------------------------------------------------------------------------------


def test_summarize_by_hand():
    s = summarize(torch.tensor([1.0, 2.0, 3.0, 4.0]))
    assert set(s) == {"mean", "std", "median", "p95", "max"}
    assert all(isinstance(v, float) for v in s.values())
    assert s["mean"] == pytest.approx(2.5)
    assert s["median"] == pytest.approx(2.5)
    assert s["max"] == pytest.approx(4.0)
    assert s["p95"] == pytest.approx(3.85)
    assert s["std"] == pytest.approx(math.sqrt(5.0 / 3.0))


def test_summarize_single_value():
    s = summarize(torch.tensor([7.0]))
    assert s == {"mean": 7.0, "std": 0.0, "median": 7.0, "p95": 7.0, "max": 7.0}


def test_summarize_errors():
    with pytest.raises(ValueError, match="empty"):
        summarize(torch.tensor([]))
    with pytest.raises(ValueError, match="shape"):
        summarize(torch.zeros(2, 2))
