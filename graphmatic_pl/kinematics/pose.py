"""End-effector poses: position, roll-pitch-yaw (the paper's Phi, Theta, Psi) and unit quaternions.

Orientation convention: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (intrinsic Z-Y'-X''), angles in
radians with roll, yaw in (-pi, pi] and pitch in [-pi/2, pi/2]. Quaternions are (w, x, y, z) with
w >= 0, so that one rotation has one quaternion.
"""

from __future__ import annotations

import torch
from pytorch_kinematics.transforms import (
    euler_angles_to_matrix,
    matrix_to_euler_angles,
    matrix_to_quaternion,
    quaternion_to_matrix,
    standardize_quaternion,
)

__all__ = ["matrix_to_rpy", "rpy_to_matrix", "matrix_to_quat", "quat_to_matrix", "pose_from_matrix"]


def matrix_to_rpy(rot: torch.Tensor) -> torch.Tensor:
    """Roll, pitch, yaw of rotation matrices.

    Args:
        rot: rotation matrices, shape (..., 3, 3).

    Returns:
        (..., 3) tensor ``[roll, pitch, yaw]`` with ``rot = Rz(yaw) Ry(pitch) Rx(roll)``.
    """
    # Round-off can push |R[2, 0]| a hair above 1, where asin returns NaN; entries of a rotation
    # matrix lie in [-1, 1], so clamping changes nothing else.
    yaw_pitch_roll = matrix_to_euler_angles(rot.clamp(-1.0, 1.0), "ZYX")
    return yaw_pitch_roll.flip(-1)


def rpy_to_matrix(rpy: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`matrix_to_rpy`: (..., 3) ``[roll, pitch, yaw]`` to (..., 3, 3) matrices."""
    return euler_angles_to_matrix(rpy.flip(-1), "ZYX")


def matrix_to_quat(rot: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (w, x, y, z), w >= 0, of rotation matrices of shape (..., 3, 3)."""
    q = standardize_quaternion(matrix_to_quaternion(rot))
    return q / q.norm(dim=-1, keepdim=True)


def quat_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) (w, x, y, z) of any length, the one conversion of
    the package's targets. Normalised first as the three copies it replaces were; pytorch_kinematics 0.10's
    ``quaternion_to_matrix`` scales by ``2 / |q|²`` itself, so the result is the same either way."""
    return quaternion_to_matrix(quat / quat.norm(dim=-1, keepdim=True))


def pose_from_matrix(transform: torch.Tensor) -> torch.Tensor:
    """The stored pose of homogeneous transforms.

    Args:
        transform: (..., 4, 4) end-effector poses T_0^n.

    Returns:
        (..., 10) tensor ``[x, y, z, roll, pitch, yaw, qw, qx, qy, qz]`` (metres, radians).
    """
    rot = transform[..., :3, :3]
    return torch.cat([transform[..., :3, 3], matrix_to_rpy(rot), matrix_to_quat(rot)], dim=-1)
