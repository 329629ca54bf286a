"""Analytic IK: every exact solution of a pose on the arms EAIK decomposes, in the multi-solution solver's form.

EAIK (Ostermeier et al., "Automatic geometric decomposition for analytical inverse kinematics", BSD-3;
``pip install graphmatic_pl[analytic]``) finds the subproblem decomposition of a 6R arm from its joint axes (a UR5,
UR10, PUMA 560, IRB 120: three parallel axes or a spherical wrist) and solves each pose in closed form, all
solutions at once, in microseconds. It refuses the paper's dof6 (no known decomposition): there the learned seed
and the refinement stand alone (:func:`graphmatic_pl.solve`'s ``method="auto"`` chooses).

What this module adds to EAIK's answer: the D-H offsets (EAIK's angles include ``theta_off``), the joint limits
(a periodic joint wrapped into its turn; a multi-turn joint, whose range exceeds a turn, in the copy
``theta + 2 pi k`` within its range nearest to the current joints ``near``, else to zero; a solution with no copy
within the limits dropped), EAIK's least-squares answers kept only for a pose out of reach (its closest
attempts, unconverged, as the multi-solution solver reports a target without a solution), every solution's
errors checked by this package's own forward kinematics against the tolerances, and repeats merged
(:func:`graphmatic_pl.ik.solutions.collect`).
"""

from __future__ import annotations

import importlib.util
import itertools
import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from graphmatic_pl.ik import compiled as _compiled
from graphmatic_pl.ik.refine import IKSolution, JointLimits, dh_arrays, refine
from graphmatic_pl.ik.solutions import SAME_ATOL, MultiSolution, collect
from graphmatic_pl.kinematics.family import DH_FIELDS, DHTable, joint_kinds

__all__ = ["AVAILABLE", "AnalyticIK", "AnalyticResult", "decomposes", "why_not", "solve_analytic"]

#: Whether EAIK is installed (the ``analytic`` extra).
AVAILABLE = importlib.util.find_spec("eaik") is not None
_TWO_PI = 2.0 * math.pi
#: EAIK robots by their D-H rows (building one finds the decomposition: ~50 us); bounded, cleared when full.
_ROBOTS: dict[bytes, Any] = {}
#: Whether EAIK decomposes an arm, by its (a, d, alpha) rows.
_DECOMPOSES: dict[bytes, bool] = {}
#: One arm's EAIK robot and packed rows under its limits (:func:`_pack_arm`), by the rows and the limits; bounded,
#: cleared when full (kept here, not on the limits: the limits a family keeps must stay picklable).
_ARMS: dict[bytes, tuple[Any, np.ndarray]] = {}


def _robot(a: np.ndarray, d: np.ndarray, alpha: np.ndarray) -> Any:
    from eaik.IK_DH import DhRobot

    key = np.stack([a, d, alpha]).tobytes()
    robot = _ROBOTS.get(key)
    if robot is None:
        if len(_ROBOTS) > 256:
            _ROBOTS.clear()
        robot = _ROBOTS[key] = DhRobot(alpha, a, d)
    return robot


def _arms(rows: dict[str, np.ndarray], size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The distinct arms of D-H rows as (A, 3n) ``[a, d, alpha]`` and each row's arm (B,) (``size`` rows; one arm
    for all where every field is (n,), without sorting anything)."""
    n = rows["a"].shape[-1]
    flat = [rows[k].reshape(-1, n) for k in ("a", "d", "alpha")]
    count = max(len(f) for f in flat) if size is None else size
    if all(len(f) == 1 for f in flat):
        return np.concatenate(flat, axis=1), np.zeros(count, dtype=np.int64)
    keys = np.concatenate([np.broadcast_to(f, (count, n)) for f in flat], axis=1)
    arms, arm_of = np.unique(keys, axis=0, return_inverse=True)
    return arms, arm_of.reshape(-1)


def why_not(dh: Mapping[str, Any], prismatic=None) -> str | None:
    """Why ``analytic`` cannot solve these arms (``None``: it can): EAIK missing, a prismatic joint (named by the rows,
    a :class:`DHTable`'s or a mapping's ``"prismatic"``, or by ``prismatic``: (n,) bool, the family's or the limits'),
    not 6 joints, or an arm with no known decomposition."""
    if not AVAILABLE:
        return "EAIK is not installed (pip install 'graphmatic_pl[analytic]')"
    return _slides(dh, prismatic) or _why_not(dh_arrays(dh))


def _slides(dh, prismatic) -> str | None:
    """Why the analytic path refuses these joints: a prismatic one, named by the D-H rows or by ``prismatic`` (the
    sliding joints the family or the limits name, (n,) bool, or ``None``)."""
    if joint_kinds(dh) is not None or joint_kinds({"prismatic": prismatic}) is not None:
        return "the analytic path solves arms of revolute joints; this arm has a prismatic joint (refine solves it)"
    return None


def _reason(dh, raw: dict[str, np.ndarray], prismatic) -> str | None:
    """:func:`why_not` on rows already read (``raw``, :func:`dh_arrays`'): a slide first, then EAIK's verdict."""
    return _slides(dh, prismatic) or (_why_not(raw) if AVAILABLE else why_not(dh))


def _why_not(rows: dict[str, np.ndarray]) -> str | None:
    n = rows["a"].shape[-1]
    if n != 6:
        return f"EAIK solves whole poses of 6-joint arms; this arm has {n}"
    for arm in _arms(rows)[0]:
        key = arm.tobytes()
        if key not in _DECOMPOSES:
            if len(_DECOMPOSES) > 256:
                _DECOMPOSES.clear()
            _DECOMPOSES[key] = bool(_robot(arm[:n], arm[n:2 * n], arm[2 * n:]).hasKnownDecomposition())
        if not _DECOMPOSES[key]:
            return "EAIK knows no decomposition of this arm (its joint axes are neither three parallel nor a " \
                   "spherical wrist, as the paper's dof6)"
    return None


def decomposes(dh: Mapping[str, Any]) -> bool:
    """Whether ``analytic`` solves every arm of ``dh`` (D-H rows, (n,) or (B, n) per field)."""
    return why_not(dh) is None


def _copies(limits: JointLimits) -> list[tuple[int, ...]]:
    """The turns ``k`` (per joint) whose ``theta + 2 pi k`` may lie in the limits (above the smallest copy at or
    above ``lower``), as every combination of :func:`_turns`' counts."""
    return list(itertools.product(*(range(int(t)) for t in _turns(limits)[0])))


def solve_analytic(position: Tensor, rotation: Tensor, dh: Mapping[str, Any], limits: JointLimits, *,
                   pos_tol: float = 1e-3, rot_tol: float = 1e-2, near: Tensor | None = None,
                   threads: int = 1, backend: str = "auto") -> MultiSolution:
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
        backend: what turns EAIK's answers into the sets: ``"auto"`` (the compiled pass where numba imports),
            ``"reference"`` (tensor operations; the two agree, ``tests/ik/test_analytic.py``).

    Returns:
        A :class:`MultiSolution`: ``theta`` (B, K, n) with K the most solutions of any target, ``count`` (B,),
        ``iterations`` zero.

    Raises:
        ValueError: EAIK missing, or an arm it cannot solve (:func:`why_not`'s reason).
    """
    raw = dh_arrays(dh)
    reason = _reason(dh, raw, limits.prismatic)
    if reason is not None:
        raise ValueError(f"method 'analytic': {reason}")
    return _solve_checked(position, rotation, raw, limits, pos_tol, rot_tol, near, threads, backend)


def _solve_checked(position: Tensor, rotation: Tensor, raw: dict[str, np.ndarray], limits: JointLimits,
                   pos_tol: float, rot_tol: float, near: Tensor | None, threads: int, backend: str) -> MultiSolution:
    """:func:`solve_analytic` on arms :func:`why_not` passed (``raw``: their rows as :func:`dh_arrays` gives them;
    :func:`graphmatic_pl.solve` checks them once, for its ``auto`` too)."""
    if backend not in ("auto", "reference"):
        raise ValueError(f"backend {backend!r}: expected 'auto' or 'reference'")
    position = torch.as_tensor(position, dtype=torch.float64).cpu()
    rotation = torch.as_tensor(rotation, dtype=torch.float64).cpu()
    size, n = position.shape[0] if position.dim() else 0, raw["a"].shape[-1]
    if tuple(position.shape) != (size, 3) or tuple(rotation.shape) != (size, 3, 3):
        raise ValueError(f"targets of shapes {tuple(position.shape)} and {tuple(rotation.shape)}: expected (B, 3) "
                         "positions and (B, 3, 3) rotations")
    for k, v in raw.items():
        if v.shape not in ((n,), (1, n), (size, n)):
            raise ValueError(f"dh.{k} of shape {v.shape}: expected ({n},) for every target or ({size}, {n}), one "
                             "row per target")
    limits.check(n)
    near = _check_near(near, size, n)
    if size == 0:
        empty, angles = torch.zeros(0, 1, dtype=torch.float64), torch.zeros(0, 1, n, dtype=torch.float64)
        return MultiSolution(theta=angles, pos_err=empty, rot_err=empty.clone(), converged=empty.bool(),
                             count=torch.zeros(0, dtype=torch.long), distinct=empty.bool(), start=angles.clone(),
                             iterations=torch.zeros(0, dtype=torch.long), method="analytic")
    if size == 1 and backend != "reference" and _compiled.AVAILABLE:
        return _one_pose(raw, position, rotation, limits, pos_tol, rot_tol, near)
    rows = {k: np.broadcast_to(v, (size, n)) for k, v in raw.items()}
    poses = np.zeros((size, 4, 4))
    poses[:, :3, :3], poses[:, :3, 3], poses[:, 3, 3] = rotation.numpy(), position.numpy(), 1.0
    # One EAIK call per arm: the targets grouped by their (a, d, alpha) rows.
    arms, arm_of = _arms(raw, size)
    q_sets: list[np.ndarray] = [np.empty((0, n))] * size
    exact: list[np.ndarray] = [np.empty(0, dtype=bool)] * size
    for i, arm in enumerate(arms):
        members = np.flatnonzero(arm_of == i) if len(arms) > 1 else None
        robot = _robot(arm[:n], arm[n:2 * n], arm[2 * n:])
        chosen = poses if members is None else poses[members]
        found = robot.IK_batched(chosen, threads) if len(chosen) > 1 else [robot.IK(chosen[0])]
        if members is None:  # one arm: the answers already in target order
            q_sets, exact = [r.Q for r in found], [r.is_LS for r in found]
            break
        for b, result in zip(members, found):
            q_sets[b], exact[b] = result.Q, result.is_LS
    # Exact answers only (an unreachable pose gets least-squares ones), in target order.
    counts = np.fromiter(map(len, exact), dtype=np.int64, count=size)
    q = np.concatenate(q_sets).reshape(-1, n) if size else np.empty((0, n))
    owner = np.repeat(np.arange(size), counts)
    solved = ~np.concatenate(exact).astype(bool) if len(q) else np.zeros(0, dtype=bool)
    # a target with no exact answer (out of reach) keeps EAIK's least-squares ones: its closest attempts, unconverged
    has_exact = np.zeros(size, dtype=bool)
    np.logical_or.at(has_exact, owner, solved)
    keep = solved | ~has_exact[owner]
    q, owner = np.ascontiguousarray(q[keep]), owner[keep]
    if backend == "reference" or not _compiled.AVAILABLE:
        return _sets_reference(q, owner, size, rows, position, rotation, limits, pos_tol, rot_tol, near)
    return _sets_compiled(q, owner, size, rows, position, rotation, limits, pos_tol, rot_tol, near)


def _check_near(near, size: int, n: int) -> Tensor | None:
    """``near`` as (B, n) float64 CPU, refused unless of that shape and finite."""
    if near is None:
        return None
    near = torch.as_tensor(near, dtype=torch.float64).cpu()
    if tuple(near.shape) != (size, n) or not torch.isfinite(near).all():
        raise ValueError(f"near of shape {tuple(near.shape)}: expected ({size}, {n}) finite joint angles, the current "
                         "joints of each target")
    return near


def _sets_compiled(q: np.ndarray, owner: np.ndarray, size: int, rows: dict[str, np.ndarray], position: Tensor,
                   rotation: Tensor, limits: JointLimits, pos_tol: float, rot_tol: float,
                   near: Tensor | None) -> MultiSolution:
    """EAIK's answers to solution sets by one compiled pass (:func:`_sets_kernel`): what
    :func:`_sets_reference` does with tensor operations, in a few microseconds per pose."""
    n = q.shape[1]
    per_target = np.bincount(owner, minlength=size)
    offsets = np.zeros(size + 1, dtype=np.int64)
    np.cumsum(per_target, out=offsets[1:])
    width = max(1, int(per_target.max()) if size else 1)
    copies, turn = _turns(limits)
    theta = np.zeros((size, width, n))
    errors = np.full((2, size, width), np.inf)
    converged = np.zeros((size, width), dtype=np.bool_)
    count, valid = np.zeros(size, dtype=np.int64), np.zeros(size, dtype=np.int64)
    # writeable as well as contiguous: a broadcast row (stride 0, as solve passes one arm's rows) is read-only, and
    # numba compiles a read-only array as another signature (4-5 s more of compile on a fresh install)
    fields = [np.require(rows[k] if rows[k].strides[0] else rows[k][:1], np.float64, ("C", "W")) for k in DH_FIELDS]
    toward = np.zeros((0, n)) if near is None else np.ascontiguousarray(near.numpy())
    kernel = _sets_parallel if size >= _compiled.PARALLEL_MIN_ROWS else _sets_serial
    kernel(q, offsets, *fields, np.ascontiguousarray(position.numpy()), np.ascontiguousarray(rotation.numpy()),
           limits.packed, copies, turn, toward, float(pos_tol), float(rot_tol), SAME_ATOL, theta, errors, converged,
           count, valid)
    width = max(1, int(valid.max()) if size else 1)
    theta = torch.from_numpy(np.ascontiguousarray(theta[:, :width]))
    count = torch.from_numpy(count)
    return MultiSolution(theta=theta, pos_err=torch.from_numpy(np.ascontiguousarray(errors[0, :, :width])),
                         rot_err=torch.from_numpy(np.ascontiguousarray(errors[1, :, :width])),
                         converged=torch.from_numpy(np.ascontiguousarray(converged[:, :width])), count=count,
                         distinct=torch.arange(width) < count[:, None], start=theta.clone(),
                         iterations=torch.zeros(size, dtype=torch.long), method="analytic")


def _turns(limits: JointLimits) -> tuple[np.ndarray, np.ndarray]:
    """Per joint: how many turns of it the limits hold (1: periodic, or a range under a turn), and whether it is
    compared modulo 2 pi (:func:`graphmatic_pl.ik.solutions.full_turn`); kept on the limits (they are frozen), as
    their packed form is."""
    cached = limits.__dict__.get("_analytic_turns")
    if cached is None:
        lower, upper, periodic = limits.packed[:3]
        copies = np.where(periodic != 0, 1, np.floor((upper - lower) / _TWO_PI + 1e-12).astype(np.int64) + 1)
        cached = (np.ascontiguousarray(copies, dtype=np.int64), limits.full_turn().cpu().numpy())
        limits.__dict__["_analytic_turns"] = cached
    return cached


def _pack_arm(rows: dict[str, np.ndarray], limits: JointLimits) -> np.ndarray:
    """One arm's rows (each (n,)) under ``limits``, packed for :func:`_pose_kernel`: (11, n) float64 a, d, the
    kinematics' theta_off, cos alpha, sin alpha, prismatic (none), the limits' lower, upper, periodic, the turns the
    limits hold, multi-turn (0/1)."""
    copies, turn = _turns(limits)
    alpha = rows["alpha"]
    return np.ascontiguousarray(np.stack([
        rows["a"], rows["d"], rows["theta_off"], np.cos(alpha), np.sin(alpha), np.zeros(len(alpha)),
        *limits.packed[:3], copies, turn]).astype(np.float64))


def _one_pose(rows: dict[str, np.ndarray], position: Tensor, rotation: Tensor, limits: JointLimits, pos_tol: float,
              rot_tol: float, near: Tensor | None) -> MultiSolution:
    """:func:`solve_analytic` for one target on one arm by the one-pose pass (:func:`_pose_kernel`), without the
    batch's grouping: the same sets (``tests/ik/test_analytic.py``) at a fraction of the per-call work. EAIK's robot
    and the packed arm are kept by the rows (and the limits) in this module's caches."""
    one = {k: v.reshape(-1) for k, v in rows.items()}
    n = len(one["a"])
    key = np.concatenate([one[k] for k in DH_FIELDS] + [limits.packed.ravel()]).tobytes()
    entry = _ARMS.get(key)
    if entry is None:
        if len(_ARMS) > 256:
            _ARMS.clear()
        entry = _ARMS[key] = _robot(one["a"], one["d"], one["alpha"]), _pack_arm(one, limits)
    robot, arm = entry
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation[0].numpy(), position[0].numpy()
    found = robot.IK(pose)
    q = found.Q if found.Q.ndim == 2 else found.Q.reshape(-1, n)
    width = max(len(q), 1)
    out, converged = np.empty((width, n + 2)), np.empty(width, np.bool_)
    toward = np.zeros(0) if near is None else np.ascontiguousarray(near[0].numpy())
    count, rows_written = _pose_serial(q, found.is_LS, arm, pose, toward, float(pos_tol), float(rot_tol), SAME_ATOL,
                                       out, converged)
    k = max(1, rows_written)
    # the result's (1, K) and (1, K, n) arrays made by NumPy and seen by torch (a torch operation costs a few us)
    theta = out[None, :k, :n]
    errors = np.ascontiguousarray(out[:k, n:].T)
    return MultiSolution(theta=torch.from_numpy(theta.copy()), pos_err=torch.from_numpy(errors[:1]),
                         rot_err=torch.from_numpy(errors[1:]), converged=torch.from_numpy(converged[None, :k]),
                         count=torch.from_numpy(np.array([count], dtype=np.int64)),
                         distinct=torch.from_numpy(np.arange(k)[None] < count), start=torch.from_numpy(theta.copy()),
                         iterations=torch.from_numpy(np.zeros(1, dtype=np.int64)), method="analytic")


class AnalyticResult(NamedTuple):
    """What :class:`AnalyticIK` returns for one pose: ``theta`` (K, n) radians, its distinct solutions first
    (``count`` of them), ``converged`` (K,), ``pos_err`` (K,) metres, ``rot_err`` (K,) radians. The arrays are views
    of one block written by the call (a new one each call: never changed by a later call)."""

    theta: np.ndarray
    converged: np.ndarray
    pos_err: np.ndarray
    rot_err: np.ndarray
    count: int


class AnalyticIK:
    """:func:`solve_analytic` for one arm, prepared once: every solution of one pose at a time (a control loop),
    NumPy in and out, without the per-call work of the tensor API (EAIK's call and one compiled pass).

    Args:
        dh: the arm's D-H rows (a :class:`DHTable` or a mapping, each field (n,)), an arm EAIK decomposes.
        limits: the joint limits.
        pos_tol, rot_tol: the tolerances each solution is checked against.

    Raises:
        ValueError: EAIK or numba missing, or an arm EAIK cannot solve.
    """

    def __init__(self, dh: DHTable | Mapping[str, Any], limits: JointLimits, *, pos_tol: float = 1e-3,
                 rot_tol: float = 1e-2) -> None:
        reason = why_not(dh, limits.prismatic)
        if reason is not None or not _compiled.AVAILABLE:
            raise ValueError(f"AnalyticIK: {reason or 'numba does not import'}")
        rows = dh_arrays(dh)
        if any(v.ndim != 1 for v in rows.values()):
            raise ValueError("AnalyticIK: expected the D-H rows of one arm, each field (n,)")
        limits.check(len(rows["a"]))
        self.robot = _robot(rows["a"], rows["d"], rows["alpha"])
        self.dof = len(rows["a"])
        self._arm = _pack_arm(rows, limits)
        self.tolerances = float(pos_tol), float(rot_tol)
        self._pose = np.eye(4)
        # the pose's blocks as views made once: writing a view costs half a slice assignment (0.37 us against 0.87)
        self._blocks = self._pose[:3, :3], self._pose[:3, 3]
        self._none = np.zeros(0)

    def __call__(self, position: np.ndarray, rotation: np.ndarray | None = None,
                 near: np.ndarray | None = None) -> AnalyticResult:
        """Every solution of the pose ``position`` (3,), ``rotation`` (3, 3), or of the homogeneous transform
        ``position`` (4, 4) with ``rotation`` None (EAIK's own input: read, not copied), ordered by joint distance
        to ``near`` (n,) where given, else by error."""
        if rotation is None:
            pose = position
            shape, dtype = getattr(pose, "shape", None), getattr(pose, "dtype", None)
            if shape != (4, 4) or dtype != np.float64:
                raise ValueError(f"pose of shape {shape} and dtype {dtype}: expected a (4, 4) float64 homogeneous "
                                 "transform, or position (3,) and rotation (3, 3)")
            if not (pose.flags.c_contiguous and pose.flags.writeable):
                # numba types a Fortran-order, strided or read-only array as another type: a compile of 1-3 s on
                # its first call; copied, every call takes the one compiled signature
                self._pose[...] = pose
                pose = self._pose
        else:
            pose = self._pose
            self._blocks[0][...], self._blocks[1][...] = rotation, position
        found = self.robot.IK(pose)
        q, least_squares = found.Q, found.is_LS
        if q.ndim != 2:
            q = q.reshape(-1, self.dof)
        toward = self._none
        if near is not None:
            toward = np.asarray(near, dtype=np.float64)
            if toward.shape != (self.dof,) or not np.isfinite(toward).all():
                raise ValueError(f"near of shape {toward.shape}: expected ({self.dof},) finite joint angles")
        # fresh outputs each call (the result's arrays are views of them, never shared between calls)
        n, width = self.dof, max(len(q), 1)
        out, converged = np.empty((width, n + 2)), np.empty(width, np.bool_)
        count, rows = _pose_serial(q, least_squares, self._arm, pose, toward, *self.tolerances, SAME_ATOL, out,
                                   converged)
        k = max(1, rows)
        return AnalyticResult(out[:k, :n], converged[:k], out[:k, n], out[:k, n + 1], count)


def _one_set(q, la, ld, ct_sa, position, rotation, limits, copies, turn, near, pos_tol, rot_tol, atol, theta,
             pos_err, rot_err, converged):
    """One target's set: its answers ``q`` (m, n) (EAIK's, offsets included), less the offsets, into the limits in
    the turn nearest ``near`` (n,) (zero where it is empty), checked by this package's forward kinematics (the arm's
    ``la``, ``ld`` (n,), ``ct_sa`` (4, n) as :func:`graphmatic_pl.ik.compiled._kinematics` takes them; the target
    ``position`` (3,), ``rotation`` (3, 3)), then ordered and merged as :func:`graphmatic_pl.ik.solutions.collect`
    does: visited by error (the larger of the two in tolerance units), a converged answer kept unless the same
    configuration (every joint within ``atol``, modulo 2 pi on ``turn`` joints) as one kept before it; the kept first
    (by joint distance to ``near``, else by error), then the rest by error, each sort stable in EAIK's order. Into
    ``theta`` (W, n), ``pos_err``, ``rot_err``, ``converged`` (W,); returns the distinct converged count and the
    answers within the limits (the rows written)."""
    m, n = q.shape
    w = max(m, 1)
    # every scratch array a view of one block of each type (an allocation costs ~30 ns here, a view nothing)
    work = np.empty(w * (n + 4) + 27 + 6 * n)
    cand = work[:w * n].reshape((w, n))
    perr, rerr, close, key = work[w * n:w * (n + 1)], work[w * (n + 1):w * (n + 2)], work[w * (n + 2):w * (n + 3)], \
        work[w * (n + 3):w * (n + 4)]
    rest = w * (n + 4)
    pos, rot, scratch, err = work[rest:rest + 3], work[rest + 3:rest + 12], work[rest + 12:rest + 21], \
        work[rest + 21:rest + 27]
    axes, origins = work[rest + 27:rest + 27 + 3 * n].reshape((n, 3)), work[rest + 27 + 3 * n:].reshape((n, 3))
    flags = np.zeros(2 * w, dtype=np.bool_)
    ok, kept = flags[:w], flags[w:]
    indices = np.empty(2 * w, dtype=np.int64)
    order, members = indices[:w], indices[w:]
    good = 0
    for s in range(m):
        inside = True
        for j in range(n):
            lower, upper = limits[0, j], limits[1, j]
            first = lower + _turn_mod(q[s, j] - ct_sa[0, j] - lower)
            if limits[2, j] != 0.0:
                cand[good, j] = first
                continue
            target = near[j] if near.shape[0] > 0 else 0.0
            best, pick = np.inf, 0.0
            for k in range(int(copies[j])):
                value = first + _TWO_PI * k
                if value <= upper and (value - target) ** 2 < best:
                    best, pick = (value - target) ** 2, value
            if best == np.inf:
                inside = False
                break
            cand[good, j] = pick
        if not inside:
            continue
        _kinematics(cand[good], la, ld, ct_sa, n, pos, rot, axes, origins)
        angle = _pose_error(pos, rot, position, rotation, err, scratch)
        perr[good] = math.sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2])
        rerr[good] = angle
        close[good] = max(perr[good] / pos_tol, angle / rot_tol)
        ok[good] = perr[good] <= pos_tol and angle <= rot_tol
        good += 1
    # visit by error (stable), keep the distinct converged
    for i in range(good):
        order[i] = i
    for i in range(1, good):  # insertion sort: a handful of answers
        v, k = order[i], i - 1
        while k >= 0 and close[order[k]] > close[v]:
            order[k + 1] = order[k]
            k -= 1
        order[k + 1] = v
    for i in range(good):
        s = order[i]
        if not ok[s]:
            continue
        repeat = False
        for r in range(good):
            if not kept[r]:
                continue
            same = True
            for j in range(n):
                delta = cand[s, j] - cand[r, j]
                if turn[j]:
                    delta = _turn_mod(delta + math.pi) - math.pi
                if abs(delta) > atol:
                    same = False
                    break
            if same:
                repeat = True
                break
        kept[s] = not repeat
    # the kept by key (stable in EAIK's order), then the rest by error (stable)
    for s in range(good):
        if near.shape[0] > 0:
            total = 0.0
            for j in range(n):
                delta = cand[s, j] - near[j]
                if turn[j]:
                    delta = _turn_mod(delta + math.pi) - math.pi
                total += delta * delta
            key[s] = math.sqrt(total)
        else:
            key[s] = close[s]
    row, count = 0, 0
    for group in range(2):
        size_group = 0
        for s in range(good):
            if kept[s] == (group == 0):
                members[size_group] = s
                size_group += 1
        value = key if group == 0 else close
        for i in range(1, size_group):
            v, k = members[i], i - 1
            while k >= 0 and value[members[k]] > value[v]:
                members[k + 1] = members[k]
                k -= 1
            members[k + 1] = v
        for i in range(size_group):
            s = members[i]
            for j in range(n):
                theta[row, j] = cand[s, j]
            pos_err[row], rot_err[row], converged[row] = perr[s], rerr[s], ok[s]
            row += 1
        if group == 0:
            count = size_group
    return count, good


def _sets_kernel(q, offsets, a, d, alpha, theta_off, position, rotation, limits, copies, turn, near, pos_tol,
                 rot_tol, atol, theta, errors, converged, count, valid):
    """:func:`_one_set` for every target ``b`` (its answers ``q[offsets[b]:offsets[b + 1]]``, its arm's rows
    ``a, d, alpha, theta_off`` (1 or B, n), ``near`` (B, n) or (0, n)) into ``theta`` (B, W, n), ``errors`` (2, B, W),
    ``converged`` (B, W), ``count`` and ``valid`` (B,), in parallel over the targets."""
    size, width, n = theta.shape
    stride = np.array([0 if f.shape[0] == 1 else 1 for f in (a, d, alpha, theta_off)], dtype=np.int64)
    nowhere = np.empty(0)
    for b in numba.prange(size):
        ct_sa = np.zeros((4, n))  # row 3: no joint slides
        la, ld = np.empty(n), np.empty(n)
        for j in range(n):
            la[j], ld[j] = a[b * stride[0], j], d[b * stride[1], j]
            ct_sa[0, j] = theta_off[b * stride[3], j]
            ct_sa[1, j], ct_sa[2, j] = math.cos(alpha[b * stride[2], j]), math.sin(alpha[b * stride[2], j])
        toward = near[b] if near.shape[0] > 0 else nowhere
        count[b], valid[b] = _one_set(q[offsets[b]:offsets[b + 1]], la, ld, ct_sa, position[b], rotation[b], limits,
                                      copies, turn, toward, pos_tol, rot_tol, atol, theta[b], errors[0, b],
                                      errors[1, b], converged[b])


def _pose_kernel(q, least_squares, arm, pose, near, pos_tol, rot_tol, atol, out, converged):
    """:class:`AnalyticIK`'s pass, one call: EAIK's answers ``q`` (m, n) to the pose ``pose`` (4, 4), its exact
    ones only unless all are least-squares (``least_squares`` (m,), EAIK's ``is_LS``: a pose out of reach keeps its
    closest attempts, unconverged), through :func:`_one_set` with the arm packed by :meth:`AnalyticIK.__init__`
    (``arm`` (11, n): a, d, the kinematics' (4, n) rows, lower, upper, periodic, copies, turn), into ``out``
    (W, n + 2): each row's joints, position error and rotation error, and ``converged`` (W,); returns the distinct
    converged count and the rows written (at least one: a pose with no answer within the limits gets a row of
    zeros, infinite errors). One compiled call with few arguments: numba's dispatch costs about 0.1 us an array
    argument."""
    m, n = q.shape
    exact = 0
    for s in range(m):
        if not least_squares[s]:
            exact += 1
    every = exact == 0 or exact == m
    kept = np.empty((m if every else exact, n))
    r = 0
    for s in range(m):
        if every or not least_squares[s]:
            for j in range(n):
                kept[r, j] = q[s, j]
            r += 1
    count, good = _one_set(kept, arm[0], arm[1], arm[2:6], pose[:3, 3], pose[:3, :3], arm[6:9], arm[9], arm[10],
                           near, pos_tol, rot_tol, atol, out[:, :n], out[:, n], out[:, n + 1], converged)
    if good == 0:
        for j in range(n):
            out[0, j] = 0.0
        out[0, n], out[0, n + 1], converged[0] = np.inf, np.inf, False
    return count, good


def _sets_reference(q: np.ndarray, owner: np.ndarray, size: int, rows: dict[str, np.ndarray], position: Tensor,
                    rotation: Tensor, limits: JointLimits, pos_tol: float, rot_tol: float,
                    near: Tensor | None) -> MultiSolution:
    """EAIK's answers to solution sets by tensor operations (:func:`refine` for the errors,
    :func:`~graphmatic_pl.ik.solutions.collect` for the merge): the reference the compiled pass is tested
    against, and the path where numba is missing."""
    n = q.shape[1]
    q = q - rows["theta_off"][owner]
    lower, upper = limits.lower.cpu().numpy(), limits.upper.cpu().numpy()
    periodic = limits.periodic.cpu().numpy().astype(bool)
    turns = np.array(_copies(limits), dtype=np.float64) * _TWO_PI  # (C, n)
    first = lower + np.mod(q - lower, _TWO_PI)  # the smallest copy >= lower (a periodic joint's only one)
    copies = first[:, None, :] + turns[None]  # (S, C, n)
    inside = ((copies <= upper) | periodic).all(-1)
    # One turn per solution (the merge compares multi-turn joints modulo 2 pi): the copy within the limits
    # nearest to the target's `near` joints, else nearest to zero.
    toward = np.zeros((len(q), n)) if near is None else near.numpy()[owner]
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


if _compiled.AVAILABLE:
    import numba

    from graphmatic_pl.ik.compiled import _kinematics, _pose_error, _renamed, _turn_mod

    _one_set = numba.njit(cache=True, nogil=True)(_one_set)
    _sets_serial = numba.njit(cache=True, nogil=True)(_renamed(_sets_kernel, "_sets_serial"))
    _pose_serial = numba.njit(cache=True, nogil=True)(_pose_kernel)
    _sets_parallel = numba.njit(cache=True, nogil=True, parallel=True)(_renamed(_sets_kernel, "_sets_parallel"))
else:  # pragma: no cover - numba is a dependency
    numba = None
