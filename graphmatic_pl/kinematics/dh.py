"""Standard Denavit-Hartenberg kinematics: per-joint matrices A_i and pytorch_kinematics chains.

Frame convention (as pytorch_kinematics): ``p_world = T_world_link @ p_link`` with column vectors.
Joint i moves frame i-1 to frame i by

.. math::
    A_i = R_z(\\theta_i + \\theta_{\\mathrm{off},i})\\, T_z(d_i)\\, T_x(a_i)\\, R_x(\\alpha_i),

and the end-effector pose is :math:`T_0^n = A_1 A_2 \\cdots A_n`.
"""

from __future__ import annotations

import pytorch_kinematics as pk
import torch

from graphmatic_pl.kinematics.family import DHTable

__all__ = ["dh_matrices", "dh_frames", "dh_chain", "chain_frames"]


def dh_matrices(
    theta: torch.Tensor,
    a: torch.Tensor,
    d: torch.Tensor,
    alpha: torch.Tensor,
    theta_off: torch.Tensor | None = None,
) -> torch.Tensor:
    """The standard D-H matrix A_i of every joint.

    Args:
        theta: joint angles, shape (..., n), radians.
        a, d, alpha, theta_off: D-H parameters broadcastable to ``theta`` (metres, radians);
            ``theta_off`` defaults to zero.

    Returns:
        A tensor of shape (..., n, 4, 4): A_i maps frame i coordinates to frame i-1 coordinates.
    """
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


def dh_frames(theta: torch.Tensor, table: DHTable) -> torch.Tensor:
    """World poses T_0^i of all D-H frames i = 0..n, by the serial product of :func:`dh_matrices`.

    This is the same transform as ``dh_chain(table).forward_kinematics`` (the tests check it), but the
    chain product of 4x4 matrices is about ten times faster than pytorch_kinematics' general tree
    traversal, which matters when generating millions of samples.

    Args:
        theta: joint angles, shape (B, n), radians.
        table: D-H rows of the configuration.

    Returns:
        (B, n + 1, 4, 4) tensor; entry 0 is the identity (base frame), entry n the end effector.
    """
    as_t = lambda x: torch.as_tensor(x, dtype=theta.dtype, device=theta.device)  # noqa: E731
    mats = dh_matrices(theta, as_t(table.a), as_t(table.d), as_t(table.alpha), as_t(table.theta_off))
    frames = [torch.eye(4, dtype=theta.dtype, device=theta.device).expand(theta.shape[0], 4, 4)]
    for i in range(table.dof):
        frames.append(mats[:, 0] if i == 0 else frames[-1] @ mats[:, i])
    return torch.stack(frames, dim=1)


def _tail_matrix(theta_off: float, d: float, a: float, alpha: float, dtype: torch.dtype) -> torch.Tensor:
    """Fixed part of A_i after the joint rotation: R_z(theta_off) T_z(d) T_x(a) R_x(alpha)."""
    zero = torch.zeros(1, dtype=dtype)
    return dh_matrices(zero, a, d, alpha, torch.tensor([theta_off], dtype=dtype))[0]


def dh_chain(
    table: DHTable, dtype: torch.dtype = torch.float64, device: str | torch.device = "cpu"
) -> pk.SerialChain:
    """Build a pytorch_kinematics ``SerialChain`` from the D-H rows of one configuration.

    The chain has frames ``base``, ``link_1`` ... ``link_n`` and a fixed end-effector frame ``ee``.
    Frame ``link_i`` is driven by the revolute joint ``theta_i`` about its local z axis; its fixed
    parent offset is the tail of A_(i-1), so ``theta_off`` is folded into the joint offsets and
    ``chain.forward_kinematics(theta)`` gives T_0^n for the paper's joint angles directly.

    Args:
        table: D-H rows (metres, radians).
        dtype: dtype of every transform (float64 for data generation).
        device: device of the chain.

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
        joint = pk.Joint(f"theta_{i + 1}", offset=offset, joint_type="revolute", axis=(0.0, 0.0, 1.0),
                         dtype=dtype)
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
