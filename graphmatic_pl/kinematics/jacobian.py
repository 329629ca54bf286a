"""End-effector pose, geometric Jacobian and pose error of D-H chains, one chain per row of a batch.

What an iterative IK solver evaluates at every step, for a batch of targets on as many arms (each row its
own D-H values, as a family's configurations differ in their link lengths) or on one arm (shared rows).

Frame convention as :mod:`graphmatic_pl.kinematics.dh`: ``p_world = T_world_link @ p_link``, column
vectors, poses in the chain's base frame (D-H frame 0). The geometric Jacobian ``J`` (6, n) maps joint
velocities to the end effector's linear velocity (rows 0-2, metres per radian) and angular velocity
(rows 3-5), both in the base frame: for the revolute joint i (1-based) with axis z_(i-1) through O_(i-1),

.. math::
    J_i = \\begin{bmatrix} z_{i-1} \\times (O_n - O_{i-1}) \\\\ z_{i-1} \\end{bmatrix}.

The pose error of a pose (p, R) against a target (p_t, R_t) is ``[p_t - p, log(R_t R^T)]``: the
rotation vector of the world-frame rotation that takes R to R_t, whose norm is the geodesic angle between
the two orientations. A step ``J dtheta = error`` moves the end effector towards the target. A prismatic joint
(``prismatic``) slides along z_(i-1): its column is ``[z_(i-1), 0]`` (metres per metre).
"""

from __future__ import annotations

import torch
from torch import Tensor

from graphmatic_pl.kinematics.dh import dh_matrices, joint_split

__all__ = ["dh_kinematics", "dh_pose", "rotation_log", "pose_error", "ENTRYWISE_MIN_ROWS"]


#: From this many rows on, :func:`dh_kinematics` multiplies entry by entry on (B,) tensors (structure of arrays);
#: below it, as batched 3x3 products, which take fewer operations: a single target costs per operation, not per
#: number (``docs/performance.md`` measures both; the tests check they agree).
ENTRYWISE_MIN_ROWS = 512


def dh_kinematics(theta: Tensor, a: Tensor, d: Tensor, alpha: Tensor, theta_off: Tensor,
                  prismatic: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """End-effector position, rotation and geometric Jacobian of standard D-H chains.

    Args:
        theta: (B, n) joint angles, radians (q, metres, on prismatic joints).
        a, d, alpha, theta_off: D-H parameters (metres, radians), each (n,) (one arm for every row) or
            (B, n) (one arm per row), in ``theta``'s dtype and device.
        prismatic: (n,) bool, the sliding joints (default: ``None``, every joint revolute).

    Returns:
        ``(position, rotation, jacobian)``: (B, 3) O_n, (B, 3, 3) the rotation of T_0^n, and (B, 6, n)
        the geometric Jacobian (linear rows first), all in the base frame.
    """
    if theta.shape[0] >= ENTRYWISE_MIN_ROWS:
        return _kinematics_entrywise(theta, a, d, alpha, theta_off, prismatic=prismatic)
    return _kinematics_matrices(theta, a, d, alpha, theta_off, prismatic)


def _slide_columns(jacobian: Tensor, prismatic) -> Tensor:
    """The Jacobian (B, 6, n) with each prismatic joint's column ``[z, 0]`` in place of ``[z x lever, z]``."""
    if prismatic is None:
        return jacobian
    kinds = torch.as_tensor(prismatic, dtype=torch.bool, device=jacobian.device)
    if not bool(kinds.any()):
        return jacobian
    slide = torch.cat([jacobian[:, 3:], torch.zeros_like(jacobian[:, 3:])], dim=1)
    return torch.where(kinds, slide, jacobian)


def dh_pose(theta: Tensor, a: Tensor, d: Tensor, alpha: Tensor, theta_off: Tensor,
            prismatic: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """End-effector position and rotation of standard D-H chains, without the Jacobian: what a loss on the
    forward kinematics of predicted angles evaluates (differentiable, entry by entry on (B,) tensors).

    Args:
        theta: (B, n) joint angles, radians.
        a, d, alpha, theta_off: D-H parameters (metres, radians), each (n,) or (B, n), in ``theta``'s dtype.

    Returns:
        ``(position, rotation)``: (B, 3) O_n and (B, 3, 3) the rotation of T_0^n, in the base frame.
    """
    position, rotation, _ = _kinematics_entrywise(theta, a, d, alpha, theta_off, jacobian=False, prismatic=prismatic)
    return position, rotation


def _kinematics_matrices(theta: Tensor, a: Tensor, d: Tensor, alpha: Tensor, theta_off: Tensor,
                         prismatic=None) -> tuple[Tensor, Tensor, Tensor]:
    """:func:`dh_kinematics` by batched 3x3 products: about 60 operations for 6 joints."""
    size, n = theta.shape
    # A_i without its last row: (B, n, 3, 4); the serial product runs on 3x3 rotations and 3-vectors.
    frames = dh_matrices(theta, a, d, alpha, theta_off, prismatic)[..., :3, :]
    rot, pos = frames[:, 0, :, :3], frames[:, 0, :, 3]
    axes = [theta.new_tensor([0.0, 0.0, 1.0]).expand(size, 3)]
    origins = [theta.new_zeros(size, 3)]
    for i in range(1, n):
        axes.append(rot[:, :, 2])
        origins.append(pos)
        pos = pos + torch.bmm(rot, frames[:, i, :, 3:]).squeeze(-1)
        rot = torch.bmm(rot, frames[:, i, :, :3])
    axis = torch.stack(axes, dim=-1)  # (B, 3, n): z_0 .. z_(n-1)
    lever = pos[:, :, None] - torch.stack(origins, dim=-1)  # O_n - O_(i-1)
    jacobian = torch.cat([torch.linalg.cross(axis, lever, dim=1), axis], dim=1)
    return pos, rot, _slide_columns(jacobian, prismatic)


def _kinematics_entrywise(theta: Tensor, a: Tensor, d: Tensor, alpha: Tensor, theta_off: Tensor,
                          jacobian: bool = True, prismatic=None) -> tuple[Tensor, Tensor, Tensor | None]:
    """:func:`dh_kinematics` entry by entry on contiguous (B,) tensors: about 50 operations per joint, each
    vectorised over the whole batch (batched products of 3x3 matrices run at a fraction of that speed)."""
    size, n = theta.shape
    theta, d = joint_split(theta, d, prismatic)  # d (B, n) where a joint slides
    cos, sin = torch.cos((theta + theta_off).T), torch.sin((theta + theta_off).T)  # (n, B)
    cos_alpha, sin_alpha = torch.cos(alpha), torch.sin(alpha)
    if a.dim() == 2 or d.dim() == 2:  # one arm per row: joint-major, so that row i of each is contiguous
        a, d, cos_alpha, sin_alpha = (x.expand(size, n).T.contiguous() for x in (a, d, cos_alpha, sin_alpha))
    # R_(i-1) A_i, row r of R_(i-1) = (r0, r1, r2), A_i = [[ct, -st ca, st sa], [st, ct ca, -ct sa], [0, sa, ca]]:
    # u = r0 ct + r1 st and w = r1 ct - r0 st give the row (u, w ca + r2 sa, r2 ca - w sa), and the origin moves
    # by R_(i-1) [a ct, a st, d], that is by a u + d r2.
    rot: list = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    pos: list = [0.0, 0.0, 0.0]
    axes, origins = [], []
    for i in range(n):
        axes.append((rot[2], rot[5], rot[8]))
        origins.append(tuple(pos))
        ct, st, ca, sa, ai, di = cos[i], sin[i], cos_alpha[i], sin_alpha[i], a[i], d[i]
        new = []
        for r in range(3):
            r0, r1, r2 = rot[3 * r], rot[3 * r + 1], rot[3 * r + 2]
            u, w = r0 * ct + r1 * st, r1 * ct - r0 * st
            new += [u, w * ca + r2 * sa, r2 * ca - w * sa]
            pos[r] = pos[r] + u * ai + r2 * di
        rot = new
    position, rotation = torch.stack(pos, dim=-1), torch.stack(rot, dim=-1).reshape(size, 3, 3)
    if not jacobian:
        return position, rotation, None
    jacobian = theta.new_empty(6, n, size)
    for i, ((zx, zy, zz), (ox, oy, oz)) in enumerate(zip(axes, origins)):
        lx, ly, lz = pos[0] - ox, pos[1] - oy, pos[2] - oz
        jacobian[0, i], jacobian[1, i], jacobian[2, i] = zy * lz - zz * ly, zz * lx - zx * lz, zx * ly - zy * lx
        jacobian[3, i], jacobian[4, i], jacobian[5, i] = zx, zy, zz
    return position, rotation, _slide_columns(jacobian.permute(2, 0, 1), prismatic)


def rotation_log(rot: Tensor) -> tuple[Tensor, Tensor]:
    """Rotation vectors (axis times angle) of rotation matrices, and their angles.

    The angle is ``atan2(|v|, (tr R - 1) / 2)`` with ``v = vee(R - R^T) / 2 = sin(angle) axis``, accurate
    from 0 to pi (``acos`` of the trace loses half the digits near 0). Near pi, where ``v`` vanishes, the
    axis comes from the symmetric part, ``(R + R^T) / 2 - cos(angle) I = (1 - cos(angle)) axis axis^T``.

    Args:
        rot: (..., 3, 3) rotation matrices.

    Returns:
        ``(vector, angle)``: (..., 3) rotation vectors and (...,) angles in [0, pi], radians.
    """
    v = 0.5 * torch.stack([rot[..., 2, 1] - rot[..., 1, 2], rot[..., 0, 2] - rot[..., 2, 0],
                           rot[..., 1, 0] - rot[..., 0, 1]], dim=-1)
    cos = 0.5 * (rot[..., 0, 0] + rot[..., 1, 1] + rot[..., 2, 2] - 1.0)
    sin = v.norm(dim=-1)
    angle = torch.atan2(sin, cos)
    # angle / sin -> 1 as the angle -> 0; below 1e-300 the ratio is 1 to every digit.
    ratio = torch.where(sin > 1e-300, angle / sin.clamp_min(1e-300), torch.ones_like(sin))
    vector = v * ratio[..., None]
    near_pi = cos < -0.9
    if not bool(near_pi.any()):
        return vector, angle
    # Near pi (cos < -0.9: angle > 154 degrees, sin < 0.44) the skew part is small and rounding-prone; the
    # symmetric part is (R + R^T) / 2 = cos I + (1 - cos) axis axis^T, whose largest column is along the axis.
    eye = torch.eye(3, dtype=rot.dtype, device=rot.device)
    sym = 0.5 * (rot + rot.transpose(-1, -2)) - cos[..., None, None] * eye
    diag = torch.diagonal(sym, dim1=-2, dim2=-1)
    column = torch.take_along_dim(sym, diag.argmax(-1)[..., None, None].expand(*diag.shape[:-1], 3, 1),
                                  dim=-1).squeeze(-1)
    axis = column / column.norm(dim=-1, keepdim=True).clamp_min(1e-300)
    sign = torch.where((axis * v).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    vector = torch.where(near_pi[..., None], axis * sign * angle[..., None], vector)
    return vector, angle


def pose_error(position: Tensor, rotation: Tensor, target_position: Tensor,
               target_rotation: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The pose error of poses against targets, in the base frame.

    Args:
        position, rotation: (B, 3) and (B, 3, 3), the poses reached.
        target_position, target_rotation: (B, 3) and (B, 3, 3), the targets (broadcastable).

    Returns:
        ``(error, position_error, rotation_error)``: (B, 6) ``[p_t - p, log(R_t R^T)]``, (B,) its position
        norm in metres and (B,) the geodesic angle between R and R_t in radians.
    """
    delta = target_position - position
    vector, angle = rotation_log(target_rotation @ rotation.transpose(-1, -2))
    return torch.cat([delta, vector], dim=-1), delta.norm(dim=-1), angle
