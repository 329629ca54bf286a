"""Analytic IK: every exact solution of a pose on the arms EAIK decomposes, in the multi-solution solver's form.

EAIK (Ostermeier et al., "Automatic geometric decomposition for analytical inverse kinematics", BSD-3;
``pip install graphmatic_pl[analytic]``) finds the subproblem decomposition of a 6R arm from its joint axes (a UR5,
UR10, PUMA 560, IRB 120: three parallel axes or a spherical wrist) and solves each pose in closed form, all
solutions at once, in microseconds. It refuses the paper's dof6 (no known decomposition): there the learned seed
and the refinement stand alone (:func:`graphmatic_pl.solve`'s ``method="auto"`` chooses).

What this module adds to EAIK's answer: the D-H offsets (EAIK's angles include ``theta_off``), the joint limits
(a periodic joint wrapped into its turn; a multi-turn joint, whose range exceeds a turn, in the copy
``theta + 2 pi k`` within its range nearest to the current joints ``near``, else to zero; a solution with no copy
within the limits dropped), EAIK's least-squares answers of unreachable poses dropped, every solution's
errors checked by this package's own forward kinematics against the tolerances, and repeats merged
(:func:`graphmatic_pl.ik.solutions.collect`).
"""

from __future__ import annotations

import importlib.util
import itertools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import Tensor

from graphmatic_pl.ik.refine import IKSolution, JointLimits, refine
from graphmatic_pl.ik.solutions import MultiSolution, collect
from graphmatic_pl.kinematics.family import DH_FIELDS, DHTable

__all__ = ["AVAILABLE", "decomposes", "why_not", "solve_analytic"]

#: Whether EAIK is installed (the ``analytic`` extra).
AVAILABLE = importlib.util.find_spec("eaik") is not None
_TWO_PI = 2.0 * math.pi
#: EAIK robots by their D-H rows (building one finds the decomposition: ~50 us); bounded, cleared when full.
_ROBOTS: dict[bytes, Any] = {}


def _rows(dh: DHTable | Mapping[str, Any], size: int | None = None) -> dict[str, np.ndarray]:
    """The D-H fields as float64 NumPy arrays, each (B, n) (``size`` given) or as they come."""
    get = (lambda k: getattr(dh, k)) if isinstance(dh, DHTable) else dh.__getitem__
    fields = {k: np.asarray(get(k).detach().cpu() if isinstance(get(k), Tensor) else get(k), dtype=np.float64)
              for k in DH_FIELDS}
    if size is None:
        return fields
    n = fields["a"].shape[-1]
    return {k: np.broadcast_to(v, (size, n)) for k, v in fields.items()}


def _robot(a: np.ndarray, d: np.ndarray, alpha: np.ndarray) -> Any:
    from eaik.IK_DH import DhRobot

    key = np.stack([a, d, alpha]).tobytes()
    robot = _ROBOTS.get(key)
    if robot is None:
        if len(_ROBOTS) > 256:
            _ROBOTS.clear()
        robot = _ROBOTS[key] = DhRobot(alpha, a, d)
    return robot


def why_not(dh: Mapping[str, Any]) -> str | None:
    """Why ``analytic`` cannot solve these arms (``None``: it can): EAIK missing, not 6 joints, or an arm with no
    known decomposition."""
    if not AVAILABLE:
        return "EAIK is not installed (pip install 'graphmatic_pl[analytic]')"
    rows = _rows(dh)
    n = rows["a"].shape[-1]
    if n != 6:
        return f"EAIK solves whole poses of 6-joint arms; this arm has {n}"
    flat = [rows[k].reshape(-1, n) for k in ("a", "d", "alpha")]
    size = max(len(f) for f in flat)
    arms = np.unique(np.concatenate([np.broadcast_to(f, (size, n)) for f in flat], axis=1), axis=0)
    for arm in arms:
        if not _robot(arm[:n], arm[n:2 * n], arm[2 * n:]).hasKnownDecomposition():
            return "EAIK knows no decomposition of this arm (its joint axes are neither three parallel nor a " \
                   "spherical wrist, as the paper's dof6)"
    return None


def decomposes(dh: Mapping[str, Any]) -> bool:
    """Whether ``analytic`` solves every arm of ``dh`` (D-H rows, (n,) or (B, n) per field)."""
    return why_not(dh) is None


def _copies(lower: np.ndarray, upper: np.ndarray, periodic: np.ndarray) -> list[tuple[int, ...]]:
    """The turns ``k`` (per joint) whose ``theta + 2 pi k`` may lie in the limits (above the smallest copy at or
    above ``lower``), as every combination: one for a periodic joint or a range under a turn, up to
    ``floor(range / 2 pi) + 1`` for a multi-turn joint."""
    turns = [1 if p else int(math.floor((hi - lo) / _TWO_PI + 1e-12)) + 1
             for lo, hi, p in zip(lower, upper, periodic)]
    return list(itertools.product(*(range(t) for t in turns)))


def solve_analytic(position: Tensor, rotation: Tensor, dh: Mapping[str, Any], limits: JointLimits, *,
                   pos_tol: float = 1e-3, rot_tol: float = 1e-2, near: Tensor | None = None,
                   threads: int = 1) -> MultiSolution:
    """Every exact solution of each target within the joint limits, by EAIK.

    Args:
        position, rotation: (B, 3) and (B, 3, 3) targets, base frame of the chain (D-H frame 0).
        dh: D-H rows ``a, d, alpha, theta_off``, each (n,) or (B, n), of arms EAIK decomposes (:func:`why_not`).
        limits: the joint limits.
        pos_tol, rot_tol: the tolerances each solution is checked against (this package's forward kinematics).
        near: (B, n) current joints: each target's solutions are ordered by joint distance to them (closest first),
            and a multi-turn joint takes the turn nearest to them (default: ``None``: by error, the turn nearest
            zero).
        threads: EAIK's worker threads for a batch of poses on one arm.

    Returns:
        A :class:`MultiSolution`: ``theta`` (B, K, n) with K the most solutions of any target, ``count`` (B,),
        ``iterations`` zero.

    Raises:
        ValueError: EAIK missing, or an arm it cannot solve (:func:`why_not`'s reason).
    """
    reason = why_not(dh)
    if reason is not None:
        raise ValueError(f"method 'analytic': {reason}")
    position = torch.as_tensor(position, dtype=torch.float64).cpu()
    rotation = torch.as_tensor(rotation, dtype=torch.float64).cpu()
    size = position.shape[0]
    rows = _rows(dh, size)
    n = rows["a"].shape[1]
    poses = np.zeros((size, 4, 4))
    poses[:, :3, :3], poses[:, :3, 3], poses[:, 3, 3] = rotation.numpy(), position.numpy(), 1.0
    # One EAIK call per arm: the targets grouped by their (a, d, alpha) rows.
    keys = np.concatenate([rows[k] for k in ("a", "d", "alpha")], axis=1)
    arms, arm_of = np.unique(keys, axis=0, return_inverse=True)
    q_sets: list[np.ndarray] = [np.empty((0, n))] * size
    exact: list[np.ndarray] = [np.empty(0, dtype=bool)] * size
    for i, arm in enumerate(arms):
        members = np.flatnonzero(arm_of.reshape(-1) == i)
        robot = _robot(arm[:n], arm[n:2 * n], arm[2 * n:])
        found = (robot.IK_batched(poses[members], threads) if len(members) > 1 else [robot.IK(poses[members[0]])])
        for b, result in zip(members, found):
            q_sets[b], exact[b] = result.Q, result.is_LS
    # Exact answers only (an unreachable pose gets least-squares ones), less the offsets, in every turn the
    # limits allow: one array of all the answers, vectorized.
    counts = np.fromiter((len(q) for q in q_sets), dtype=np.int64, count=size)
    q = np.concatenate(q_sets).reshape(-1, n)
    owner = np.repeat(np.arange(size), counts)
    keep = ~np.concatenate(exact).astype(bool) if len(q) else np.zeros(0, dtype=bool)
    q, owner = q[keep] - rows["theta_off"][owner[keep]], owner[keep]
    lower, upper = limits.lower.cpu().numpy(), limits.upper.cpu().numpy()
    periodic = limits.periodic.cpu().numpy().astype(bool)
    turns = np.array(_copies(lower, upper, periodic), dtype=np.float64) * _TWO_PI  # (C, n)
    first = lower + np.mod(q - lower, _TWO_PI)  # the smallest copy >= lower (a periodic joint's only one)
    copies = first[:, None, :] + turns[None]  # (S, C, n)
    inside = ((copies <= upper) | periodic).all(-1)
    # One turn per solution (the merge compares multi-turn joints modulo 2 pi): the copy within the limits
    # nearest to the target's `near` joints, else nearest to zero.
    toward = np.zeros((len(q), n)) if near is None else torch.as_tensor(near).double().cpu().numpy()[owner]
    cost = np.where(inside, ((copies - toward[:, None, :]) ** 2).sum(-1), np.inf)
    pick = cost.argmin(-1)
    keep = inside.any(-1)
    every, owner = copies[np.arange(len(q)), pick][keep], owner[keep]
    # (B, K) slots: each target's solutions in its first rows
    per_target = np.bincount(owner, minlength=size)
    width = max(1, int(per_target.max()) if size else 1)
    slot = np.arange(len(owner)) - np.repeat(np.cumsum(per_target) - per_target, per_target)
    theta = np.zeros((size, width, n))
    real = np.zeros((size, width), dtype=bool)
    theta[owner, slot], real[owner, slot] = every, True
    # The errors by this package's kinematics (refine's evaluation of the start, no step taken).
    flat = torch.from_numpy(theta.reshape(size * width, n))
    fields = {k: torch.from_numpy(np.ascontiguousarray(np.repeat(rows[k], width, axis=0))) for k in DH_FIELDS}
    checked = refine(flat, position.repeat_interleave(width, 0), rotation.repeat_interleave(width, 0), fields,
                     limits, max_iterations=0, pos_tol=pos_tol, rot_tol=rot_tol)
    mask = torch.from_numpy(real.reshape(-1))
    sol = IKSolution(checked.theta, torch.where(mask, checked.pos_err, math.inf),
                     torch.where(mask, checked.rot_err, math.inf), checked.converged & mask,
                     torch.zeros(size * width, dtype=torch.long), checked.start, method="analytic")
    return collect(sol, size, width, limits, pos_tol, rot_tol, near=near)
