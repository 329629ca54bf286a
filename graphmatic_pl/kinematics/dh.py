"""Standard Denavit-Hartenberg kinematics: per-joint matrices A_i and pytorch_kinematics chains.

Frame convention (as pytorch_kinematics): ``p_world = T_world_link @ p_link`` with column vectors.
Joint i moves frame i-1 to frame i by

.. math::
    A_i = R_z(\\theta_i + \\theta_{\\mathrm{off},i})\\, T_z(d_i)\\, T_x(a_i)\\, R_x(\\alpha_i),

and the end-effector pose is :math:`T_0^n = A_1 A_2 \\cdots A_n`. A prismatic joint (``DHTable.prismatic``) slides
instead: its variable q_i, metres, is added to d_i and its angle is theta_off_i,
:math:`A_i = R_z(\\theta_{\\mathrm{off},i})\\, T_z(d_i + q_i)\\, T_x(a_i)\\, R_x(\\alpha_i)`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytorch_kinematics as pk
import torch

from graphmatic_pl.kinematics.family import DHTable

__all__ = ["joint_split", "dh_matrices", "dh_frames", "dh_frame_components", "dh_chain", "chain_frames"]


def joint_split(theta: torch.Tensor, d, prismatic) -> tuple[torch.Tensor, torch.Tensor | object]:
    """The turning and the sliding part of joint variables: ``(angle, d)``, the variables of the revolute joints
    (0 on the prismatic ones) and ``d`` plus those of the prismatic ones. ``prismatic`` (n,) bool or ``None``
    (every joint revolute: ``theta`` and ``d`` as they are)."""
    kinds = None if prismatic is None else torch.as_tensor(prismatic, dtype=torch.bool, device=theta.device)
    if kinds is None or not bool(kinds.any()):
        return theta, d
    zero = torch.zeros((), dtype=theta.dtype, device=theta.device)
    return torch.where(kinds, zero, theta), torch.where(kinds, theta, zero) + torch.as_tensor(
        d, dtype=theta.dtype, device=theta.device)


def dh_matrices(
    theta: torch.Tensor,
    a: torch.Tensor,
    d: torch.Tensor,
    alpha: torch.Tensor,
    theta_off: torch.Tensor | None = None,
    prismatic: torch.Tensor | np.ndarray | None = None,
) -> torch.Tensor:
    """The standard D-H matrix A_i of every joint.

    Args:
        theta: joint variables, shape (..., n): angles, radians (q, metres, on prismatic joints).
        a, d, alpha, theta_off: D-H parameters broadcastable to ``theta`` (metres, radians);
            ``theta_off`` defaults to zero.
        prismatic: (n,) bool, the sliding joints (default: ``None``, every joint revolute).

    Returns:
        A tensor of shape (..., n, 4, 4): A_i maps frame i coordinates to frame i-1 coordinates.
    """
    theta, d = joint_split(theta, d, prismatic)
    angle = theta if theta_off is None else theta + theta_off
    a, d, alpha = (torch.as_tensor(x, dtype=theta.dtype, device=theta.device) for x in (a, d, alpha))
    a, d, alpha = torch.broadcast_tensors(a, d, alpha, angle)[:3]
    ct, st = torch.cos(angle), torch.sin(angle)
    ca, sa = torch.cos(alpha), torch.sin(alpha)
    zero, one = torch.zeros_like(angle), torch.ones_like(angle)
    rows = [
        ct, -st * ca, st * sa, a * ct,
        st, ct * ca, -ct * sa, a * st,
        zero, sa, ca, d,
        zero, zero, zero, one,
    ]  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(*angle.shape, 4, 4)


def dh_frame_components(theta: torch.Tensor, table: DHTable) -> list[tuple[list[torch.Tensor], list[torch.Tensor]]]:
    """World poses T_0^i of the D-H frames i = 0..n as separate entries (structure of arrays).

    The serial product is written out entry by entry on contiguous (B,) tensors: for millions of
    samples this is several times faster than batched 4x4 matmuls of strided views.

    Args:
        theta: joint angles, shape (B, n), radians.
        table: D-H rows of the configuration.

    Returns:
        For every frame i = 0..n a pair ``(R, p)``: ``R`` the 9 rotation entries row by row
        (r00, r01, r02, r10, ...), ``p`` the 3 translation entries, each a (B,) tensor (frame 0 holds
        Python floats 0 and 1, which broadcast).
    """
    one, zero = 1.0, 0.0
    rot: list = [one, zero, zero, zero, one, zero, zero, zero, one]
    pos: list = [zero, zero, zero]
    frames = [(rot, pos)]
    turning, slid = joint_split(theta, table.d, table.prismatic)  # slid: d_i + q_i where joint i slides
    angle = turning + torch.as_tensor(table.theta_off, dtype=theta.dtype, device=theta.device)
    cos, sin = torch.cos(angle), torch.sin(angle)
    for i in range(table.dof):
        ct, st = cos[:, i].contiguous(), sin[:, i].contiguous()
        ca, sa = float(np.cos(table.alpha[i])), float(np.sin(table.alpha[i]))
        slides = table.prismatic is not None and table.prismatic[i]
        a, d = float(table.a[i]), (slid[:, i].contiguous() if slides else float(table.d[i]))
        # A_i = [[ct, -st ca, st sa, a ct], [st, ct ca, -ct sa, a st], [0, sa, ca, d]]
        cols = ((ct, st, zero), (-st * ca, ct * ca, sa), (st * sa, -ct * sa, ca))
        new_rot = []
        for r in range(3):
            r0, r1, r2 = rot[3 * r], rot[3 * r + 1], rot[3 * r + 2]
            for c0, c1, c2 in cols:
                new_rot.append(r0 * c0 + r1 * c1 + r2 * c2)
        # p_i = p_(i-1) + R_(i-1) [a ct, a st, d]
        lx, ly = a * ct, a * st
        pos = [pos[r] + rot[3 * r] * lx + rot[3 * r + 1] * ly + rot[3 * r + 2] * d for r in range(3)]
        rot = new_rot
        frames.append((rot, pos))
    return frames


def dh_frames(theta: torch.Tensor, table: DHTable) -> torch.Tensor:
    """World poses T_0^i of all D-H frames i = 0..n, by the serial product of the A_i.

    This is the same transform as ``dh_chain(table).forward_kinematics`` (the tests check it), but the
    serial product is about ten times faster than pytorch_kinematics' general tree traversal, which
    matters when generating millions of samples.

    Args:
        theta: joint angles, shape (B, n), radians.
        table: D-H rows of the configuration.

    Returns:
        (B, n + 1, 4, 4) tensor; entry 0 is the identity (base frame), entry n the end effector.
    """
    size = theta.shape[0]
    out = torch.zeros(size, table.dof + 1, 4, 4, dtype=theta.dtype, device=theta.device)
    out[:, :, 3, 3] = 1.0
    for i, (rot, pos) in enumerate(dh_frame_components(theta, table)):
        for r in range(3):
            for c in range(3):
                out[:, i, r, c] = rot[3 * r + c]
            out[:, i, r, 3] = pos[r]
    return out


def _tail_matrix(theta_off: float, d: float, a: float, alpha: float, dtype: torch.dtype) -> torch.Tensor:
    """Fixed part of A_i after the joint rotation: R_z(theta_off) T_z(d) T_x(a) R_x(alpha)."""
    zero = torch.zeros(1, dtype=dtype)
    return dh_matrices(zero, a, d, alpha, torch.tensor([theta_off], dtype=dtype))[0]


def dh_chain(
    table: DHTable, dtype: torch.dtype = torch.float64, device: str | torch.device = "cpu",
    limits: tuple[Sequence[float], Sequence[float]] | None = None,
) -> pk.SerialChain:
    """Build a pytorch_kinematics ``SerialChain`` from the D-H rows of one configuration.

    The chain has frames ``base``, ``link_1`` ... ``link_n`` and a fixed end-effector frame ``ee``.
    Frame ``link_i`` is driven by the revolute joint ``theta_i`` about its local z axis (a prismatic one,
    ``table.prismatic``, slides along it: R_z(theta_off) and T_z(q) commute); its fixed
    parent offset is the tail of A_(i-1), so ``theta_off`` is folded into the joint offsets and
    ``chain.forward_kinematics(theta)`` gives T_0^n for the paper's joint angles directly.

    Args:
        table: D-H rows (metres, radians).
        dtype: dtype of every transform (float64 for data generation).
        device: device of the chain.
        limits: ``(lower, upper)`` joint limits, radians, one per joint, given to the chain's joints
            (``chain.get_joint_limits()``, what pytorch-kinematics' solvers sample from and clamp to); default:
            ``None``, none.

    Returns:
        The serial chain; ``chain_frames`` returns the world pose of every joint frame.
    """
    n = table.dof
    tails = [
        _tail_matrix(float(table.theta_off[i]), float(table.d[i]), float(table.a[i]), float(table.alpha[i]), dtype)
        for i in range(n)
    ]
    root = pk.Frame(name="base", link=pk.Link("base"), joint=pk.Joint("base_fixed", dtype=dtype))
    parent = root
    for i in range(n):
        offset = None if i == 0 else pk.Transform3d(matrix=tails[i - 1], dtype=dtype)
        bounds = None if limits is None else (float(limits[0][i]), float(limits[1][i]))
        kind = "prismatic" if table.prismatic is not None and table.prismatic[i] else "revolute"
        joint = pk.Joint(f"theta_{i + 1}", offset=offset, joint_type=kind, axis=(0.0, 0.0, 1.0),
                         dtype=dtype, limits=bounds)
        frame = pk.Frame(name=f"link_{i + 1}", link=pk.Link(f"link_{i + 1}"), joint=joint)
        parent.add_child(frame)
        parent = frame
    ee_joint = pk.Joint("ee_fixed", offset=pk.Transform3d(matrix=tails[-1], dtype=dtype), dtype=dtype)
    parent.add_child(pk.Frame(name="ee", link=pk.Link("ee"), joint=ee_joint))
    chain = pk.Chain(root, dtype=dtype)
    return pk.SerialChain(chain, "ee", "base", dtype=dtype).to(device=device)


def chain_frames(chain: pk.SerialChain, theta: torch.Tensor) -> torch.Tensor:
    """World poses of the frames base, link_1 ... link_n, ee of a chain from :func:`dh_chain`.

    Args:
        chain: a chain built by :func:`dh_chain`.
        theta: joint angles, shape (B, n), radians.

    Returns:
        A tensor of shape (B, n + 2, 4, 4). Entry k >= 1 has origin O_(k-1) and z axis z_(k-1) of the
        D-H frame k-1 (the joint rotation turns about that axis); the last entry is T_0^n.
    """
    # pytorch_kinematics orders frames depth-first from the root, which for a serial chain is the
    # chain order; forward_kinematics_tensor skips building a dict of Transform3d objects.
    return chain.forward_kinematics_tensor(theta).transpose(0, 1)
