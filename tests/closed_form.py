"""Poses of the paper's arms worked out by hand, independent of the package's kinematics code."""

from __future__ import annotations

import math

import numpy as np


def dof3_pose(theta: np.ndarray, d1: float, a2: float, a3: float) -> tuple[np.ndarray, np.ndarray]:
    """Position (N, 3) and rotation (N, 3, 3) of the paper's 3-DOF arm (Table III).

    Joint 1 turns about the vertical base axis, then a link of height d1 with alpha_1 = 90 deg puts joints 2
    and 3 in the vertical plane through the base axis at azimuth theta_1; with theta_off_2 = 90 deg the
    in-plane angles are phi_2 = theta_2 + 90 deg and phi_23 = phi_2 + theta_3. Frame 1 has x_1 = (c1, s1, 0)
    (radial), y_1 = (0, 0, 1) (up), z_1 = (s1, -c1, 0); the end-effector frame has x_3 = c23 x_1 + s23 y_1,
    y_3 = -s23 x_1 + c23 y_1, z_3 = z_1.
    """
    t1 = theta[:, 0]
    phi2 = theta[:, 1] + math.pi / 2
    phi23 = phi2 + theta[:, 2]
    c1, s1, c23, s23 = np.cos(t1), np.sin(t1), np.cos(phi23), np.sin(phi23)
    reach = a2 * np.cos(phi2) + a3 * c23
    position = np.stack([c1 * reach, s1 * reach, d1 + a2 * np.sin(phi2) + a3 * s23], axis=-1)
    rotation = np.stack([np.stack([c1 * c23, -c1 * s23, s1], -1),
                         np.stack([s1 * c23, -s1 * s23, -c1], -1),
                         np.stack([s23, c23, np.zeros_like(t1)], -1)], axis=-2)
    return position, rotation


def rot_z(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def rot_x(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def trans(x: float, y: float, z: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def elementary_product(theta, a, d, alpha, theta_off) -> np.ndarray:
    """T_0^n of one sample as the product of Rz(theta_i + off_i) Tz(d_i) Tx(a_i) Rx(alpha_i), (4, 4)."""
    t = np.eye(4)
    for i, th in enumerate(theta):
        t = t @ rot_z(th + theta_off[i]) @ trans(0, 0, d[i]) @ trans(a[i], 0, 0) @ rot_x(alpha[i])
    return t


def rotation_angle_deg(r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Angle of r1^T r2 in degrees, from the trace (N,)."""
    rel = np.einsum("...ji,...jk->...ik", r1, r2)
    cos = np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(cos))


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll) of (N, 3) [roll, pitch, yaw], written out: (N, 3, 3)."""
    r, p, y = rpy[:, 0], rpy[:, 1], rpy[:, 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack([np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
                     np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
                     np.stack([-sp, cp * sr, cp * cr], -1)], axis=-2)


def rodrigues(vector):
    """Rotation matrices exp([v]x) = I + sin(t) K + (1 - cos(t)) K^2 of (N, 3) rotation vectors (torch, float64)."""
    import torch

    angle = vector.norm(dim=-1, keepdim=True)
    axis = vector / angle.clamp_min(1e-300)
    x, y, z = axis.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(-1, 3, 3)
    eye = torch.eye(3, dtype=vector.dtype).expand_as(k)
    s, c = torch.sin(angle)[..., None], torch.cos(angle)[..., None]
    return eye + s * k + (1 - c) * (k @ k)


def dof3_solutions(position: np.ndarray, rotation: np.ndarray, d1: float, a2: float, a3: float,
                   tol: float = 1e-6) -> np.ndarray:
    """Every configuration (S, 3) in [0, 2 pi) of the paper's 3-DOF arm that reaches one pose, by hand.

    The position alone has up to four: the azimuth theta_1 = atan2(y, x) with the signed reach r = +|(x, y)|, or
    theta_1 + pi with r = -|(x, y)|, and for each the planar two-link elbow up or down (phi_3 = +-acos(...)). The
    rotation then keeps those whose frame matches it (R = Rz(theta_1) Rx(90 deg) Rz(phi_23) fixes theta_1 by its
    third column and phi_23 by its first): a reachable 6-D pose of this arm has one solution, generically.
    """
    x, y, z = position
    rho, h = math.hypot(x, y), z - d1
    out = []
    for t1, r in ((math.atan2(y, x), rho), (math.atan2(y, x) + math.pi, -rho)):
        c3 = (r * r + h * h - a2 * a2 - a3 * a3) / (2 * a2 * a3)
        if abs(c3) > 1 + 1e-12:
            continue
        for phi3 in (math.acos(min(1.0, max(-1.0, c3))), -math.acos(min(1.0, max(-1.0, c3)))):
            phi2 = math.atan2(h, r) - math.atan2(a3 * math.sin(phi3), a2 + a3 * math.cos(phi3))
            theta = np.array([t1, phi2 - math.pi / 2, phi3]) % (2 * math.pi)
            p, rot = dof3_pose(theta[None], d1, a2, a3)
            if np.abs(p[0] - position).max() < tol and np.abs(rot[0] - rotation).max() < tol:
                out.append(theta)
    return np.array(out).reshape(-1, 3)


def dof3_ik(position: np.ndarray, rotation: np.ndarray, d1, a2, a3) -> np.ndarray:
    """The paper's 3-DOF arm's IK from a full pose, by hand (N, 3) in (-pi, pi]: four lines of atan2 and sums.

    From dof3_pose's frames: the third column of R is (s1, -c1, 0), which fixes theta_1; its third row is
    (s23, c23, 0), which fixes phi_23 = theta_2 + 90 deg + theta_3; the position less the last link,
    (c1 x + s1 y - a3 c23, z - d1 - a3 s23) = a2 (cos phi_2, sin phi_2), fixes phi_2 = theta_2 + 90 deg; no law of
    cosines (the orientation already chose the elbow). d1, a2, a3: numbers or (N,) arrays.
    """
    x, y, z = position[:, 0], position[:, 1], position[:, 2]
    t1 = np.arctan2(rotation[:, 0, 2], -rotation[:, 1, 2])
    phi23 = np.arctan2(rotation[:, 2, 0], rotation[:, 2, 1])
    phi2 = np.arctan2(z - d1 - a3 * np.sin(phi23), np.cos(t1) * x + np.sin(t1) * y - a3 * np.cos(phi23))
    return np.stack([t1, phi2 - math.pi / 2, phi23 - phi2], axis=-1)
