"""Batched damped least squares (Levenberg-Marquardt) on the chain's Jacobian: from a start to a solution.

Every target has its own start, damping and iteration count; a target leaves the batch as soon as both
tolerances hold, so a batch costs what its slowest targets need and an easy target costs a step or two.
One iteration evaluates the chain once (pose and Jacobian, :func:`~graphmatic_pl.kinematics.jacobian.dh_kinematics`)
and solves one n x n system per target:

.. math::
    (J_w^\\top J_w + \\lambda\\, \\mathrm{diag}(J_w^\\top J_w))\\, \\delta = J_w^\\top e_w, \\qquad
    e_w = \\left[\\frac{p_t - p}{\\epsilon_p},\\ \\frac{\\log(R_t R^\\top)}{\\epsilon_R}\\right],

with the pose error weighted by the tolerances (``pos_tol`` metres, ``rot_tol`` radians), so that "converged"
is ``|e_w|`` below 1 in both parts. The step is taken (and projected into the joint limits) only if it
lowers ``|e_w|^2``; then ``lambda`` shrinks by 3, else it grows by 10 and the target tries again from
where it was (Marquardt's scaling by the diagonal; the factors are Nielsen's usual ones, rounded). The
angles a target ends with are therefore the best it met: an unreachable target ends unconverged with
finite errors and the closest angles found.

Shapes: B targets, n joints; angles in radians, positions in metres, poses in the chain's base frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torch import Tensor

from graphmatic_pl.kinematics.family import DH_FIELDS, Family
from graphmatic_pl.kinematics.jacobian import dh_kinematics, pose_error

__all__ = ["JointLimits", "IKSolution", "refine", "closeness", "DAMPING", "MAX_DAMPING"]

#: The damping ``lambda`` every target starts with (relative to the diagonal of J_w^T J_w).
DAMPING = 1e-3
#: A target whose damping grows beyond this has stopped making progress (a local minimum of an unreachable
#: target): it leaves the batch unconverged.
MAX_DAMPING = 1e8
_SHRINK, _GROW, _MIN_DAMPING = 3.0, 10.0, 1e-9
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class JointLimits:
    """The joint ranges of a family, per joint: ``lower`` <= theta <= ``upper`` (radians).

    A periodic joint (a full turn, as every joint of the paper's families) is wrapped into
    ``[lower, lower + 2 pi)``, which leaves the pose unchanged; any other is clamped.
    """

    lower: Tensor
    upper: Tensor
    periodic: Tensor

    @classmethod
    def of_family(cls, family: Family, dtype: torch.dtype = torch.float64,
                  device: torch.device | str = "cpu") -> JointLimits:
        """The family file's ``theta`` ranges."""
        lower = torch.tensor([j.theta_range[0] for j in family.joints], dtype=dtype, device=device)
        upper = torch.tensor([j.theta_range[1] for j in family.joints], dtype=dtype, device=device)
        periodic = torch.tensor([j.is_periodic for j in family.joints], device=device)
        return cls(lower, upper, periodic)

    def to(self, dtype: torch.dtype, device: torch.device | str) -> JointLimits:
        return JointLimits(self.lower.to(device, dtype), self.upper.to(device, dtype), self.periodic.to(device))

    def project(self, theta: Tensor) -> Tensor:
        """``theta`` (..., n) wrapped (periodic joints) or clamped (the others) into the limits."""
        wrapped = self.lower + torch.remainder(theta - self.lower, _TWO_PI)
        return torch.where(self.periodic, wrapped, torch.minimum(torch.maximum(theta, self.lower), self.upper))

    def sample(self, size: int, generator: torch.Generator | None = None) -> Tensor:
        """(size, n) angles uniform in the limits: random starts."""
        u = torch.rand(size, len(self.lower), generator=generator, dtype=self.lower.dtype,
                       device=self.lower.device if generator is None else generator.device)
        return self.lower + u.to(self.lower.device) * (self.upper - self.lower)


@dataclass
class IKSolution:
    """The result of an IK solve, one row per target.

    Attributes:
        theta: (B, n) joint angles, radians, within the joint limits: a solution where ``converged``, else the
            closest angles found.
        pos_err: (B,) position error of ``theta``'s pose against the target, metres.
        rot_err: (B,) geodesic rotation error, radians, in [0, pi].
        converged: (B,) whether both errors are within the tolerances.
        iterations: (B,) refinement iterations taken (each one chain evaluation and one n x n solve; a rejected
            step counts); 0 where the start already met the tolerances.
        seed: (B, n) the start the refinement began from (the learned angles for :func:`graphmatic_pl.solve`).
    """

    theta: Tensor
    pos_err: Tensor
    rot_err: Tensor
    converged: Tensor
    iterations: Tensor
    seed: Tensor

    def __len__(self) -> int:
        return self.theta.shape[0]


def closeness(pos_err: Tensor, rot_err: Tensor, pos_tol: float, rot_tol: float) -> Tensor:
    """How far from converged: the larger of the two errors in units of its tolerance (<= 1: converged). What
    picks the closest of several attempts at a target."""
    return torch.maximum(pos_err / pos_tol, rot_err / rot_tol)


def _rows(dh: Mapping[str, Tensor], index: Tensor | None) -> dict[str, Tensor]:
    if index is None:
        return dict(dh)
    return {k: v if v.dim() == 1 else v[index] for k, v in dh.items()}


def refine(theta: Tensor, target_position: Tensor, target_rotation: Tensor, dh: Mapping[str, Tensor],
           limits: JointLimits | None = None, *, max_iterations: int = 30, pos_tol: float = 1e-3,
           rot_tol: float = 1e-2, damping: float = DAMPING) -> IKSolution:
    """Refine joint angles by batched damped least squares until both tolerances hold or the steps are done.

    Args:
        theta: (B, n) start angles, radians.
        target_position: (B, 3) target positions, metres, base frame.
        target_rotation: (B, 3, 3) target rotations, base frame.
        dh: the D-H rows ``a, d, alpha, theta_off`` (metres, radians), each (n,) (one arm) or (B, n) (one arm
            per target), in ``theta``'s device; computed in float64.
        limits: the joint limits (default: ``None``: no limits, angles as they come).
        max_iterations: refinement iterations at most per target (0: evaluate the start only).
        pos_tol: position tolerance, metres (default: 1 mm).
        rot_tol: rotation tolerance, radians (default: 0.01).
        damping: the starting damping ``lambda`` (default: :data:`DAMPING`).

    Returns:
        The :class:`IKSolution` (float64), its ``seed`` the start projected into the limits.
    """
    if theta.dim() != 2:
        raise ValueError(f"theta of shape {tuple(theta.shape)}: expected (B, n)")
    if max_iterations < 0 or not pos_tol > 0 or not rot_tol > 0:
        raise ValueError("max_iterations must be >= 0 and pos_tol, rot_tol > 0")
    size, n = theta.shape
    device, dtype = theta.device, torch.float64
    dh = {k: torch.as_tensor(dh[k], dtype=dtype, device=device) for k in DH_FIELDS}
    for k, v in dh.items():
        if v.shape not in ((n,), (size, n)):
            raise ValueError(f"dh.{k} of shape {tuple(v.shape)}: expected ({n},) or ({size}, {n})")
    limits = limits.to(dtype, device) if limits is not None else None
    project = limits.project if limits is not None else (lambda t: t)
    target_position = target_position.to(device, dtype).expand(size, 3)
    target_rotation = target_rotation.to(device, dtype).expand(size, 3, 3)
    weight = torch.tensor([1 / pos_tol] * 3 + [1 / rot_tol] * 3, dtype=dtype, device=device)

    seed = project(theta.to(dtype))
    position, rotation, jacobian = dh_kinematics(seed, **dh)
    error, pos_err, rot_err = pose_error(position, rotation, target_position, target_rotation)
    out_theta, out_pos, out_rot = seed.clone(), pos_err, rot_err
    out_iterations = torch.zeros(size, dtype=torch.long, device=device)
    converged = (pos_err <= pos_tol) & (rot_err <= rot_tol)

    # The working set: the targets still running, compacted whenever some finish.
    index = (~converged).nonzero().squeeze(1)
    work = {"theta": seed[index], "error": error[index] * weight, "jacobian": jacobian[index] * weight[:, None],
            "pos": target_position[index], "rot": target_rotation[index],
            "lam": torch.full((len(index),), damping, dtype=dtype, device=device)}
    work["cost"] = work["error"].square().sum(-1)
    rows = _rows(dh, index)
    eye = torch.eye(n, dtype=dtype, device=device)
    for step in range(1, max_iterations + 1):
        if len(index) == 0:
            break
        jw = work["jacobian"]
        hessian = jw.transpose(1, 2) @ jw
        gradient = (jw.transpose(1, 2) @ work["error"][:, :, None])
        scale = torch.diagonal(hessian, dim1=1, dim2=2) * work["lam"][:, None]
        delta, info = torch.linalg.solve_ex(hessian + scale[:, :, None] * eye, gradient)
        candidate = project(work["theta"] + delta.squeeze(-1))
        position, rotation, jacobian = dh_kinematics(candidate, **rows)
        error, pos_err, rot_err = pose_error(position, rotation, work["pos"], work["rot"])
        error = error * weight
        cost = error.square().sum(-1)
        better = (cost < work["cost"]) & (info == 0)
        new = {"theta": candidate, "error": error, "jacobian": jacobian * weight[:, None], "cost": cost}
        if bool(better.all()):  # the common case: no row keeps its old state
            work.update(new)
        else:
            for k, v in new.items():
                work[k] = torch.where(better.view(-1, *(1,) * (v.dim() - 1)), v, work[k])
        work["lam"] = torch.where(better, (work["lam"] / _SHRINK).clamp_min(_MIN_DAMPING), work["lam"] * _GROW)
        done = better & (pos_err <= pos_tol) & (rot_err <= rot_tol)
        finished = done | (work["lam"] > MAX_DAMPING) | (step == max_iterations)
        if not bool(finished.any()):
            continue
        # Write back the finished targets, with the errors of their accepted angles (the weighted error's parts,
        # unweighted), and keep the rest.
        ids = index[finished]
        accepted = work["error"][finished]
        out_theta[ids] = work["theta"][finished]
        out_pos[ids] = accepted[:, :3].norm(dim=-1) * pos_tol
        out_rot[ids] = accepted[:, 3:].norm(dim=-1) * rot_tol  # |log(R_t R^T)| is the geodesic angle
        out_iterations[ids] = step
        converged[ids] = done[finished]
        keep = ~finished
        index = index[keep]
        work = {k: v[keep] for k, v in work.items()}
        rows = _rows(dh, index)
    return IKSolution(out_theta, out_pos, out_rot, converged, out_iterations, seed)

