"""Pose errors between predicted and target end-effector poses, and their summary statistics.

Layout (the same as :mod:`graphmatic_pl.kinematics.pose`):

- positions: ``(N, 3)`` tensors ``[x, y, z]`` in metres;
- orientations as Euler angles: ``(N, 3)`` tensors ``[roll, pitch, yaw]`` in radians with
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``;
- orientations as quaternions: ``(N, 4)`` tensors ``(w, x, y, z)``;
- orientations as matrices: ``(N, 3, 3)`` rotation matrices.

Every function is pure, works on any device and floating dtype, keeps the autograd graph, and raises
``ValueError`` when a shape does not match the layout. The unit of each result is in the function's name.
"""

from __future__ import annotations

import math

import torch
from pytorch_kinematics.transforms import quaternion_invert, quaternion_raw_multiply

__all__ = [
    "angle_difference",
    "euler_error_deg",
    "geodesic_error_deg",
    "geodesic_error_deg_from_matrix",
    "position_error_cm",
    "summarize",
]


def _check_floating(name: str, x: torch.Tensor) -> None:
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if not x.is_floating_point():
        raise ValueError(f"{name} must have a floating-point dtype, got {x.dtype}")


def _check_pair(
    pred_name: str, pred: torch.Tensor, target_name: str, target: torch.Tensor, trailing: tuple[int, ...]
) -> None:
    """Both tensors must have shape ``(N, *trailing)`` with the same N."""
    expected = "(N, " + ", ".join(str(d) for d in trailing) + ")"
    for name, x in ((pred_name, pred), (target_name, target)):
        _check_floating(name, x)
        if x.dim() != 1 + len(trailing) or tuple(x.shape[1:]) != trailing:
            raise ValueError(f"{name} must have shape {expected}, got {tuple(x.shape)}")
    if pred.shape[0] != target.shape[0]:
        raise ValueError(
            f"{pred_name} and {target_name} must have the same number of rows N, "
            f"got {tuple(pred.shape)} and {tuple(target.shape)}"
        )


def position_error_cm(pred_xyz: torch.Tensor, target_xyz: torch.Tensor) -> torch.Tensor:
    """Euclidean distance between predicted and target positions, in centimetres.

    Args:
        pred_xyz: (N, 3) predicted positions ``[x, y, z]`` in metres.
        target_xyz: (N, 3) target positions ``[x, y, z]`` in metres.

    Returns:
        (N,) distances in cm.
    """
    _check_pair("pred_xyz", pred_xyz, "target_xyz", target_xyz, (3,))
    return torch.linalg.vector_norm(pred_xyz - target_xyz, dim=-1) * 100.0


def angle_difference(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Elementwise smaller angle on the circle between angles ``a`` and ``b``, in radians.

    Args:
        a: angles in radians, any shape.
        b: angles in radians, broadcastable with ``a``.

    Returns:
        The broadcast shape of ``a`` and ``b``, values in ``[0, pi]``: e.g. 359.5 deg and 0.2 deg are
        0.7 deg apart.
    """
    _check_floating("a", a)
    _check_floating("b", b)
    try:
        torch.broadcast_shapes(a.shape, b.shape)
    except RuntimeError as err:
        raise ValueError(
            f"a and b must have broadcastable shapes, got {tuple(a.shape)} and {tuple(b.shape)}"
        ) from err
    # remainder is in [0, 2 pi] (2 pi itself only by round-off), so min(d, 2 pi - d) is in [0, pi].
    d = torch.remainder(a - b, 2.0 * math.pi)
    return torch.minimum(d, 2.0 * math.pi - d)


def euler_error_deg(pred_rpy: torch.Tensor, target_rpy: torch.Tensor) -> torch.Tensor:
    """The paper's orientation error: mean over roll, pitch and yaw of the wrapped angle difference.

    Each of roll, pitch and yaw is compared as the smaller angle on the circle
    (:func:`angle_difference`), and the three are averaged. Note that this depends on the Euler
    parametrisation: near pitch = +-90 deg (gimbal lock) two triples of very different angles can
    describe the same rotation; use :func:`geodesic_error_deg` for a parametrisation-free error.

    Args:
        pred_rpy: (N, 3) predicted ``[roll, pitch, yaw]`` in radians.
        target_rpy: (N, 3) target ``[roll, pitch, yaw]`` in radians.

    Returns:
        (N,) errors in degrees, in ``[0, 180]``.
    """
    _check_pair("pred_rpy", pred_rpy, "target_rpy", target_rpy, (3,))
    return torch.rad2deg(angle_difference(pred_rpy, target_rpy).mean(dim=-1))


def geodesic_error_deg(pred_quat: torch.Tensor, target_quat: torch.Tensor) -> torch.Tensor:
    """Rotation angle between two orientations given as quaternions, in degrees.

    This equals ``2 * acos(|<q1, q2>|)`` but is computed as ``2 * atan2(|v|, |w|)`` of the relative
    quaternion ``(w, v) = q1^-1 q2``, which is accurate for small and large angles alike. It is
    sign-invariant (``q`` and ``-q`` are the same rotation) and, since atan2 only sees the ratio,
    invariant to the scale of the inputs: they need not be exactly unit norm, but must be non-zero.

    Args:
        pred_quat: (N, 4) predicted quaternions ``(w, x, y, z)``.
        target_quat: (N, 4) target quaternions ``(w, x, y, z)``.

    Returns:
        (N,) angles in degrees, in ``[0, 180]``.
    """
    _check_pair("pred_quat", pred_quat, "target_quat", target_quat, (4,))
    rel = quaternion_raw_multiply(quaternion_invert(pred_quat), target_quat)
    vec_norm = torch.linalg.vector_norm(rel[..., 1:], dim=-1)
    return torch.rad2deg(2.0 * torch.atan2(vec_norm, rel[..., 0].abs()))


def geodesic_error_deg_from_matrix(pred_rot: torch.Tensor, target_rot: torch.Tensor) -> torch.Tensor:
    """Rotation angle of ``pred_rot^T @ target_rot``, in degrees.

    The angle satisfies ``cos = (trace - 1) / 2`` and ``sin = |axial vector of (R - R^T) / 2|``; it is
    computed as ``atan2(sin, cos)`` (with ``cos`` clamped to [-1, 1]), which, unlike ``acos`` alone,
    stays accurate for small angles.

    Args:
        pred_rot: (N, 3, 3) predicted rotation matrices.
        target_rot: (N, 3, 3) target rotation matrices.

    Returns:
        (N,) angles in degrees, in ``[0, 180]``.
    """
    _check_pair("pred_rot", pred_rot, "target_rot", target_rot, (3, 3))
    rel = pred_rot.transpose(-1, -2) @ target_rot
    cos = ((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0).clamp(-1.0, 1.0)
    axial = torch.stack(
        (rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0], rel[..., 1, 0] - rel[..., 0, 1]),
        dim=-1,
    )
    sin = torch.linalg.vector_norm(axial, dim=-1) / 2.0
    return torch.rad2deg(torch.atan2(sin, cos))


def summarize(values: torch.Tensor) -> dict[str, float]:
    """Summary statistics of a batch of per-sample errors.

    Args:
        values: (N,) errors, N >= 1, e.g. the output of :func:`position_error_cm`.

    Returns:
        A dict with exactly the keys ``mean``, ``std`` (unbiased sample standard deviation, torch's
        default with ``N - 1`` in the denominator; 0.0 for N = 1), ``median`` (the average of the two
        middle values for even N, like ``torch.quantile(values, 0.5)``, not ``torch.median``'s lower
        one), ``p95`` (95th percentile with linear interpolation, as ``torch.quantile``) and ``max``,
        as Python floats, computed in float64.
    """
    if not isinstance(values, torch.Tensor):
        raise ValueError(f"values must be a torch.Tensor, got {type(values).__name__}")
    if values.dim() != 1:
        raise ValueError(f"values must have shape (N,), got {tuple(values.shape)}")
    if values.numel() == 0:
        raise ValueError("values must not be empty: cannot summarize zero errors")
    v = values.detach().to(torch.float64)
    q = torch.quantile(v, v.new_tensor([0.5, 0.95]))
    return {
        "mean": v.mean().item(),
        "std": v.std().item() if v.numel() > 1 else 0.0,
        "median": q[0].item(),
        "p95": q[1].item(),
        "max": v.max().item(),
    }
