"""Every solution of a pose: K refined attempts per target, merged into the distinct configurations they reached.

Two results are the same configuration when every joint agrees within ``atol`` (1e-3 rad), modulo 2 pi for a joint
whose range is a full turn or more (:func:`same_configuration`). Refinement stops at the tolerances (1 mm,
0.01 rad), where two attempts at one solution may still differ by more than 1e-3 rad; :func:`polish` first takes
every converged attempt a few damped-least-squares steps further (to tolerances 1e5 times tighter, each accepted step
lowering the error), so that the merge compares solutions, not where their attempts happened to stop.

Shapes: B targets, K attempts per target, n joints; radians.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from graphmatic_pl.ik import compiled as _compiled
from graphmatic_pl.ik.refine import IKSolution, JointLimits, closeness, refine

__all__ = ["MultiSolution", "same_configuration", "full_turn", "distinct", "joint_distance", "spread_out", "polish",
           "collect", "refine_all", "coverage", "SAME_ATOL", "POLISH_STEPS"]

#: Joint agreement, radians, within which two results are the same configuration.
SAME_ATOL = 1e-3
#: How much tighter than the solve's tolerances :func:`polish` refines converged attempts.
POLISH_FACTOR = 1e-5
#: Polishing steps at most: a converged attempt usually needs 2-3; near a singularity (a UR5's wrist at theta_5 near
#: 0 or pi) the error is flat along one direction and it needs many more (measured on 100 UR5 poses x 320 random
#: starts: attempts at one solution left more than 1e-3 rad apart, 6.3 per pose after 5 steps, 2.0 after 50, at 8 %
#: more time; docs/solver.md).
POLISH_STEPS = 50
_TWO_PI = 2.0 * math.pi


@dataclass
class MultiSolution:
    """Every distinct solution found per target, first, then the other attempts.

    Attributes:
        theta: (B, K, n) joint angles, radians, in the joint limits. Per target, its ``count`` distinct converged
            solutions come first (ordered by joint distance to ``near`` where it was given, else by error), then its
            other attempts: repeats of those solutions and unconverged attempts, closest first.
        pos_err, rot_err: (B, K) position error (metres) and geodesic rotation error (radians) of each.
        converged: (B, K) whether each is within both tolerances (a repeat of a solution is converged too).
        count: (B,) distinct converged solutions per target (0: none; row 0 is then the closest attempt).
        distinct: (B, K) ``arange(K) < count``: the rows that are the distinct solutions.
        start: (B, K, n) the start of each row's refinement (the learned candidates for
            :func:`graphmatic_pl.solve`; EAIK's solutions themselves for ``analytic``; before 0.6 named ``seed``).
        iterations: (B,) refinement iterations per target, over all its attempts.
        method: what solved it: ``"learned"``, ``"refined"`` or ``"analytic"`` (as :class:`IKSolution`'s).
    """

    theta: Tensor
    pos_err: Tensor
    rot_err: Tensor
    converged: Tensor
    count: Tensor
    distinct: Tensor
    start: Tensor
    iterations: Tensor
    method: str = "refined"

    def __len__(self) -> int:
        return self.theta.shape[0]

    @property
    def seed(self) -> Tensor:
        """The old name of :attr:`start`."""
        warnings.warn("MultiSolution.seed is now MultiSolution.start", DeprecationWarning, stacklevel=2)
        return self.start

    def best(self) -> IKSolution:
        """One answer per target: its first row (its first distinct solution, else its closest attempt)."""
        return IKSolution(self.theta[:, 0], self.pos_err[:, 0], self.rot_err[:, 0], self.converged[:, 0],
                          self.iterations, self.start[:, 0], self.method)


def full_turn(limits: JointLimits) -> Tensor:
    """(n,) bool: the joints whose range is a full turn or more, whose angles are compared modulo 2 pi
    (:meth:`JointLimits.full_turn`)."""
    return limits.full_turn()


def _difference(a: Tensor, b: Tensor, turn: Tensor) -> Tensor:
    """``a - b``, wrapped into [-pi, pi) on the joints of ``turn``."""
    delta = a - b
    return torch.where(turn, torch.remainder(delta + math.pi, _TWO_PI) - math.pi, delta)


def same_configuration(a: Tensor, b: Tensor, turn: Tensor, atol: float = SAME_ATOL) -> Tensor:
    """Whether configurations ``a`` and ``b`` (..., n; broadcast) are the same: every joint within ``atol``,
    modulo 2 pi where ``turn`` (n,) holds. Returns the broadcast shape without the last dimension."""
    return (_difference(a, b, turn).abs() <= atol).all(-1)


def joint_distance(a: Tensor, b: Tensor, turn: Tensor) -> Tensor:
    """Euclidean joint-space distance of ``a`` and ``b`` (..., n), each joint of ``turn`` the shorter way round."""
    return _difference(a, b, turn).norm(dim=-1)


def spread_out(candidates: Tensor, count: int, turn: Tensor) -> Tensor:
    """The ``count`` of each target's candidates (B, M, n) that lie farthest apart: farthest-point selection in
    joint space (:func:`joint_distance`), from the first candidate, each next one the candidate farthest from those
    already taken (the first of equal ones). Returns (B, count, n), in the order taken; all of them where
    ``count >= M``.

    Refining candidates that are spread over the configuration space reaches more of a pose's distinct solutions
    than refining as many drawn at random, which bunch on the likeliest ones (``docs/models.md`` measures it).
    Float64 CPU tensors take a compiled loop (one pose: ~0.2 ms where the tensor operations take ~1.3 ms); others
    the tensor operations, which it is tested against. Candidates at distances equal in exact arithmetic (a grid)
    may be taken in another order by the two, whose roundings differ."""
    size, drawn, n = candidates.shape
    if count >= drawn:
        return candidates
    if (_compiled.AVAILABLE and candidates.device.type == "cpu" and candidates.dtype == torch.float64
            and not candidates.requires_grad):
        values = candidates.detach().contiguous()
        taken = np.empty((size, count), dtype=np.int64)
        kernel = _spread_parallel if size >= _compiled.PARALLEL_MIN_ROWS else _spread_serial
        kernel(values.numpy(), turn.cpu().numpy().astype(np.bool_), count, taken)
        picked = torch.from_numpy(taken)
    else:
        picked = _spread_torch(candidates, count, turn)
    return candidates.gather(1, picked.to(candidates.device)[:, :, None].expand(-1, -1, n))


def _spread_torch(candidates: Tensor, count: int, turn: Tensor) -> Tensor:
    """:func:`spread_out`'s picks (B, count) by tensor operations."""
    size, drawn, _ = candidates.shape
    rows = torch.arange(size, device=candidates.device)
    taken = torch.zeros(size, count, dtype=torch.long, device=candidates.device)
    nearest = torch.full((size, drawn), math.inf, dtype=candidates.dtype, device=candidates.device)
    current = torch.zeros(size, dtype=torch.long, device=candidates.device)
    for k in range(count):
        taken[:, k] = current
        step = _difference(candidates, candidates[rows, current][:, None, :], turn).square().sum(-1)
        nearest = torch.minimum(nearest, step)
        current = nearest.argmax(-1)
    return taken


def _wrapped(delta):
    """``delta`` wrapped into [-pi, pi) by floor, as ``torch.remainder(delta + pi, 2 pi) - pi`` to rounding (for the
    compiled loops; Python's ``%`` calls fmod there: ~10x slower)."""
    w = delta + math.pi
    return w - _TWO_PI * math.floor(w / _TWO_PI) - math.pi


def _spread_loops(candidates, turn, count, taken):
    """:func:`_spread_torch` as loops, into ``taken`` (B, count): the same squared wrapped distances (to rounding:
    a floored modulo, as ``torch.remainder``), the first of equal maxima."""
    size, drawn, n = candidates.shape
    for b in numba.prange(size):
        nearest = np.full(drawn, np.inf)
        current = 0
        for k in range(count):
            taken[b, k] = current
            best, pick = -1.0, 0
            for m in range(drawn):
                total = 0.0
                for j in range(n):
                    delta = candidates[b, m, j] - candidates[b, current, j]
                    if turn[j]:
                        delta = _wrapped(delta)
                    total += delta * delta
                if total < nearest[m]:
                    nearest[m] = total
                if nearest[m] > best:
                    best, pick = nearest[m], m
            current = pick


def distinct(theta: Tensor, converged: Tensor, rank: Tensor, turn: Tensor, atol: float = SAME_ATOL) -> Tensor:
    """Which attempts are distinct solutions: (B, K) bool.

    Attempts are visited by ``rank`` (B, K), smallest first; a converged attempt is kept unless it is the same
    configuration (:func:`same_configuration`) as one kept before it. So of a group of repeats, the best-ranked
    stays.

    Args:
        theta: (B, K, n) attempts.
        converged: (B, K).
        rank: (B, K) the visiting order's key (for example the error in tolerance units).
        turn: (n,) the joints compared modulo 2 pi (:func:`full_turn`).
        atol: joint agreement, radians.
    """
    order = rank.argsort(dim=-1, stable=True)
    ordered = theta.gather(1, order[:, :, None].expand_as(theta))
    ok = converged.gather(1, order)
    if (_compiled.AVAILABLE and ordered.device.type == "cpu" and ordered.dtype == torch.float64
            and not ordered.requires_grad and tuple(turn.shape) == (ordered.shape[-1],)):
        # the visit as loops: one pose, K = 32, 0.06 ms a call where the K steps of tensor operations took 2.6 ms
        # (one core of the 2-core AMD EPYC, a slow hour)
        kept = np.empty(tuple(ok.shape), dtype=np.bool_)
        _distinct_serial(ordered.detach().contiguous().numpy(), ok.contiguous().numpy(),
                         turn.cpu().numpy().astype(np.bool_), float(atol), kept)
        kept = torch.from_numpy(kept).to(ok.device)
    else:
        kept = _distinct_torch(ordered, ok, turn, atol)
    out = torch.zeros_like(kept)
    return out.scatter(1, order, kept)


def _distinct_torch(ordered: Tensor, ok: Tensor, turn: Tensor, atol: float) -> Tensor:
    """:func:`distinct`'s visit by tensor operations, the attempts already in visiting order: (B, K) kept."""
    kept = torch.zeros_like(ok)
    for k in range(ordered.shape[1]):
        repeat = (same_configuration(ordered[:, k:k + 1], ordered, turn, atol) & kept).any(-1)
        kept[:, k] = ok[:, k] & ~repeat
    return kept


def _distinct_loops(ordered, ok, turn, atol, kept):
    """:func:`_distinct_torch` as loops, into ``kept`` (B, K): the same wrapped differences (:func:`_wrapped`, to
    rounding: for angles a dozen turns apart the two can differ in the last bit, which matters only for a difference
    at ``atol`` exactly) against the same ``atol``."""
    size, count, n = ordered.shape
    for b in range(size):
        for k in range(count):
            keep = ok[b, k]
            for r in range(k if keep else 0):
                if not kept[b, r]:
                    continue
                same = True
                for j in range(n):
                    delta = ordered[b, k, j] - ordered[b, r, j]
                    if turn[j]:
                        delta = _wrapped(delta)
                    if not abs(delta) <= atol:  # as the tensor path's `<= atol`: a NaN is never the same
                        same = False
                        break
                if same:
                    keep = False
                    break
            kept[b, k] = keep


def polish(sol: IKSolution, position: Tensor, rotation: Tensor, dh: Mapping[str, Tensor], limits: JointLimits,
           pos_tol: float, rot_tol: float, steps: int = POLISH_STEPS) -> None:
    """Take ``sol``'s converged rows up to ``steps`` damped-least-squares steps closer (tolerances times
    :data:`POLISH_FACTOR`, their ratio kept), in place; a row keeps its new angles only if both errors stay within
    ``pos_tol`` and ``rot_tol``."""
    todo = sol.converged.nonzero().squeeze(1)
    if len(todo) == 0:
        return
    rows = {k: v if v.dim() == 1 else v[todo] for k, v in dh.items()}
    finer = refine(sol.theta[todo], position[todo], rotation[todo], rows, limits, max_iterations=steps,
                   pos_tol=pos_tol * POLISH_FACTOR, rot_tol=rot_tol * POLISH_FACTOR)
    ok = (finer.pos_err <= pos_tol) & (finer.rot_err <= rot_tol)
    take = todo[ok]
    sol.theta[take], sol.pos_err[take], sol.rot_err[take] = finer.theta[ok], finer.pos_err[ok], finer.rot_err[ok]
    sol.iterations[take] += finer.iterations[ok]


def collect(sol: IKSolution, size: int, count: int, limits: JointLimits, pos_tol: float, rot_tol: float,
            near: Tensor | None = None, atol: float = SAME_ATOL) -> MultiSolution:
    """The :class:`MultiSolution` of ``size * count`` attempts (``sol``, target-major: row ``b * count + k`` is
    attempt ``k`` of target ``b``), merged and ordered.

    Args:
        sol: the refined attempts.
        size, count: B targets, K attempts each.
        limits: the joint limits (which joints are compared modulo 2 pi).
        pos_tol, rot_tol: the tolerances (the errors' units when ranking).
        near: (B, n) joints to order each target's distinct solutions by (closest first); ``None``: by error.
        atol: joint agreement of the merge, radians.
    """
    n = sol.theta.shape[-1]
    theta = sol.theta.reshape(size, count, n)
    pos, rot = sol.pos_err.reshape(size, count), sol.rot_err.reshape(size, count)
    converged = sol.converged.reshape(size, count)
    error = closeness(pos, rot, pos_tol, rot_tol)
    turn = full_turn(limits.to(theta.dtype, theta.device))
    keep = distinct(theta, converged, error, turn, atol)
    # Distinct solutions first (by distance to `near`, else by error), then the other attempts by error.
    if near is not None:
        key = joint_distance(theta, near.to(theta)[:, None, :], turn)
    else:
        key = error
    rank = torch.where(keep, key, key.new_tensor(math.inf))
    rest = torch.where(keep, key.new_tensor(-math.inf), error)
    # Two stable sorts: by the secondary key, then by the primary (distinct first).
    first = rest.argsort(dim=-1, stable=True)
    second = rank.gather(1, first).argsort(dim=-1, stable=True)
    order = first.gather(1, second)

    def pick(t: Tensor) -> Tensor:
        index = order if t.dim() == 2 else order[:, :, None].expand_as(t)
        return t.gather(1, index)

    number = keep.sum(-1)
    return MultiSolution(theta=pick(theta), pos_err=pick(pos), rot_err=pick(rot), converged=pick(converged),
                         count=number, distinct=torch.arange(count, device=theta.device) < number[:, None],
                         start=pick(sol.start.reshape(size, count, n)), method=sol.method,
                         iterations=sol.iterations.reshape(size, count).sum(-1))


def refine_all(starts: Tensor, position: Tensor, rotation: Tensor, dh: Mapping[str, Tensor], limits: JointLimits, *,
               max_iterations: int, pos_tol: float = 1e-3, rot_tol: float = 1e-2,
               near: Tensor | None = None) -> MultiSolution:
    """Refine K starts per target in one batch, polish the converged ones and merge them: every solution reached.

    Args:
        starts: (B, K, n) start angles, radians.
        position, rotation: (B, 3) and (B, 3, 3) targets, base frame.
        dh: D-H rows ``a, d, alpha, theta_off``, each (n,) or (B, n).
        limits: the joint limits.
        max_iterations, pos_tol, rot_tol: as :func:`graphmatic_pl.ik.refine.refine`'s.
        near: (B, n) joints that order each target's solutions (default: ``None``: by error).
    """
    size, count, n = starts.shape
    position = position.repeat_interleave(count, 0)
    rotation = rotation.repeat_interleave(count, 0)
    flat = {k: torch.as_tensor(v).repeat_interleave(count, 0) if torch.as_tensor(v).dim() == 2 else torch.as_tensor(v)
            for k, v in dh.items()}
    sol = refine(starts.reshape(size * count, n), position, rotation, flat, limits, max_iterations=max_iterations,
                 pos_tol=pos_tol, rot_tol=rot_tol)
    polish(sol, position, rotation, flat, limits, pos_tol, rot_tol)
    return collect(sol, size, count, limits, pos_tol, rot_tol, near=near)


def coverage(found: Tensor, found_mask: Tensor, oracle: Tensor, oracle_mask: Tensor, turn: Tensor,
             atol: float = SAME_ATOL) -> tuple[Tensor, Tensor]:
    """How many of a reference set of solutions were found, per target.

    Args:
        found: (B, K, n) solutions found; ``found_mask`` (B, K) which rows are solutions (``MultiSolution.distinct``).
        oracle: (B, M, n) the reference solutions (EAIK's exact set, or a union of many refinements);
            ``oracle_mask`` (B, M) which rows are real.
        turn: (n,) joints compared modulo 2 pi.
        atol: joint agreement, radians (:func:`same_configuration`).

    Returns:
        ``(hit, total)``: (B,) reference solutions matched by some found one, and (B,) reference solutions.
    """
    same = same_configuration(oracle[:, :, None, :], found[:, None, :, :], turn, atol)  # (B, M, K)
    matched = (same & found_mask[:, None, :]).any(-1) & oracle_mask
    return matched.sum(-1), oracle_mask.sum(-1)


if _compiled.AVAILABLE:
    import numba

    from graphmatic_pl.ik.compiled import _renamed

    # serial for a few targets (no threads to wake), parallel for a batch: two copies, as the refinement's kernels
    _wrapped = numba.njit(cache=True, nogil=True)(_wrapped)
    _spread_serial = numba.njit(cache=True, nogil=True)(_renamed(_spread_loops, "_spread_serial"))
    _spread_parallel = numba.njit(cache=True, nogil=True, parallel=True)(_renamed(_spread_loops, "_spread_parallel"))
    _distinct_serial = numba.njit(cache=True, nogil=True)(_renamed(_distinct_loops, "_distinct_serial"))
