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
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from graphmatic_pl.ik import compiled as _compiled
from graphmatic_pl.kinematics.family import DH_FIELDS, DHTable, Family, dh_fields, joint_kinds
from graphmatic_pl.kinematics.jacobian import dh_kinematics, pose_error

__all__ = ["JointLimits", "IKSolution", "Refiner", "RefineResult", "refine", "tolerances", "closeness", "BACKENDS",
           "DAMPING", "MAX_DAMPING"]

#: The damping ``lambda`` every target starts with (relative to the diagonal of J_w^T J_w).
DAMPING = 1e-3
#: A target whose damping grows beyond this has stopped making progress (a local minimum of an unreachable
#: target): it leaves the batch unconverged.
MAX_DAMPING = 1e8
_SHRINK, _GROW, _MIN_DAMPING = 3.0, 10.0, 1e-9
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class JointLimits:
    """The joint ranges of a family, per joint: ``lower`` <= theta <= ``upper`` (radians; metres for a prismatic
    joint, ``prismatic``).

    A periodic joint (a full turn, as every joint of the paper's families) is wrapped into
    ``[lower, lower + 2 pi)``, which leaves the pose unchanged; any other is clamped. A prismatic joint is never
    periodic nor multi-turn, whatever its travel.
    """

    lower: Tensor
    upper: Tensor
    periodic: Tensor
    #: (n,) bool, the sliding joints; ``None``: every joint revolute.
    prismatic: Tensor | None = None

    def __post_init__(self) -> None:
        if self.prismatic is not None and self.prismatic.dtype != torch.bool:  # ~ and & below need booleans
            object.__setattr__(self, "prismatic", self.prismatic.bool())

    @classmethod
    def of_family(cls, family: Family, dtype: torch.dtype = torch.float64,
                  device: torch.device | str = "cpu") -> JointLimits:
        """The family file's ``theta`` ranges, built once per family, dtype and device and kept on the family (both
        are frozen; what is derived from the limits, as :attr:`packed`, is then derived once too: ``solve`` on one
        pose spent ~110 us a call building them again)."""
        device = torch.device(device)
        if device.type == "cuda" and device.index is None:  # the GPU a bare "cuda" means now, not at the first call
            device = torch.device("cuda", torch.cuda.current_device())
        cache = family.__dict__.setdefault("_joint_limits", {})
        key = (cls, dtype, str(device))
        limits = cache.get(key)
        if limits is None:
            # normal tensors even when first asked for under torch.inference_mode (the cache serves every later call,
            # autograd's too)
            with torch.inference_mode(False):
                lower = torch.tensor([j.theta_range[0] for j in family.joints], dtype=dtype, device=device)
                upper = torch.tensor([j.theta_range[1] for j in family.joints], dtype=dtype, device=device)
                periodic = torch.tensor([j.is_periodic for j in family.joints], device=device)
                kinds = family.prismatic
                limits = cache[key] = cls(lower, upper, periodic,
                                          None if kinds is None else torch.as_tensor(kinds, device=device))
        return limits

    @cached_property
    def packed(self) -> np.ndarray:
        """(4, n) float64 NumPy: lower, upper, periodic (0/1), prismatic (0/1), as the compiled kernel takes them;
        packed once (the limits are frozen: build new ones rather than change these tensors in place)."""
        return _compiled.pack_limits(self.lower.cpu().numpy(), self.upper.cpu().numpy(),
                                     self.periodic.cpu().numpy(), len(self.lower),
                                     None if self.prismatic is None else self.prismatic.cpu().numpy())

    def to(self, dtype: torch.dtype, device: torch.device | str) -> JointLimits:
        return JointLimits(self.lower.to(device, dtype), self.upper.to(device, dtype), self.periodic.to(device),
                           None if self.prismatic is None else self.prismatic.to(device))

    def project(self, theta: Tensor) -> Tensor:
        """``theta`` (..., n) wrapped (periodic joints) or clamped (the others) into the limits."""
        wrapped = self.lower + torch.remainder(theta - self.lower, _TWO_PI)
        return torch.where(self.periodic, wrapped, torch.minimum(torch.maximum(theta, self.lower), self.upper))

    @cached_property
    def _dof(self) -> int | None:
        """The joints the limits are of, or ``None`` where their tensors disagree (found once: the limits are
        frozen, and ``len`` of a tensor costs a microsecond, a noticeable share of one target's refinement)."""
        sizes = {len(self.lower), len(self.upper), len(self.periodic)}
        if self.prismatic is not None:
            sizes.add(len(self.prismatic))
        return sizes.pop() if len(sizes) == 1 else None

    def check(self, n: int) -> None:
        """Refuse limits of another number of joints than the arm's ``n`` (the compiled kernels index them per
        joint and do not check bounds)."""
        if self._dof != n:
            if self._dof is None:
                raise ValueError(f"limits whose lower, upper and periodic hold {len(self.lower)}, {len(self.upper)} "
                                 f"and {len(self.periodic)} joints: expected one range per joint of the arm's {n}")
            raise ValueError(f"limits of {self._dof} joints for an arm of {n}: expected one range per joint")

    def full_turn(self) -> Tensor:
        """(n,) bool: the joints whose range is a full turn or more, whose angles are compared modulo 2 pi."""
        wide = (self.upper - self.lower) >= _TWO_PI - 1e-6
        return wide if self.prismatic is None else wide & ~self.prismatic

    def multi_turn(self) -> Tensor:
        """(n,) bool: the interval joints whose range holds a full turn or more (a UR's +-2 pi): each of their
        angles has copies 2 pi apart within the limits, all the same pose."""
        return ~self.periodic & self.full_turn()

    def nearest_turn(self, theta: Tensor, toward: Tensor) -> Tensor:
        """``theta`` (..., n) in the limits with each multi-turn joint moved by whole turns to the copy nearest
        ``toward`` (broadcast to it: the current joints) that stays within the limits; the pose is the same, the
        other joints unchanged. What a joint move needs: the copy 2 pi away would spin the joint a full turn."""
        toward = torch.as_tensor(toward, dtype=theta.dtype, device=theta.device)
        turns = torch.round((toward - theta) / _TWO_PI)
        lowest = torch.ceil((self.lower - theta) / _TWO_PI - 1e-12)
        highest = torch.floor((self.upper - theta) / _TWO_PI + 1e-12)
        turns = torch.minimum(torch.maximum(turns, lowest), highest)
        # the rounding slack above may put a copy a hair past a bound: the limits hold exactly
        moved = torch.minimum(torch.maximum(theta + _TWO_PI * turns, self.lower), self.upper)
        return torch.where(self.multi_turn(), moved, theta)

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
        start: (B, n) the start the refinement began from, in the limits (the learned angles for
            :func:`graphmatic_pl.solve`; before 0.6 named ``seed``, which still reads it, with a warning).
        method: what solved it: ``"learned"`` (a model's seed, refined), ``"refined"`` (:func:`refine` from given
            starts) or ``"analytic"`` (EAIK, :mod:`graphmatic_pl.ik.analytic`).
    """

    theta: Tensor
    pos_err: Tensor
    rot_err: Tensor
    converged: Tensor
    iterations: Tensor
    start: Tensor
    method: str = "refined"

    def __len__(self) -> int:
        return self.theta.shape[0]

    @property
    def seed(self) -> Tensor:
        """The old name of :attr:`start` (``seed`` is the random seed elsewhere)."""
        warnings.warn("IKSolution.seed is now IKSolution.start", DeprecationWarning, stacklevel=2)
        return self.start


def closeness(pos_err: Tensor, rot_err: Tensor, pos_tol: float, rot_tol: float) -> Tensor:
    """How far from converged: the larger of the two errors in units of its tolerance (<= 1: converged). What
    picks the closest of several attempts at a target."""
    return torch.maximum(pos_err / pos_tol, rot_err / rot_tol)


def _rows(dh: Mapping[str, Tensor], index: Tensor | None) -> dict[str, Tensor]:
    if index is None:
        return dict(dh)
    return {k: v if v.dim() == 1 else v[index] for k, v in dh.items()}


#: The six tolerances of each scalar pair seen (:func:`tolerances`), read-only arrays.
_BALLS: dict[tuple[float, float], np.ndarray] = {}


def tolerances(pos_tol: float | Sequence[float], rot_tol: float | Sequence[float]) -> tuple[np.ndarray, bool]:
    """The six tolerances and whether they are a box: scalars (a ball: ``|p_t - p| <= pos_tol``, geodesic angle
    ``<= rot_tol``) or, where either is a sequence of 3, per axis of the base frame (``|e_k| <= tol_k`` for every
    component of ``[p_t - p, log(R_t R^T)]``, a scalar then standing for all three of its axes); ``inf`` leaves an
    axis free (a tool symmetric about its z axis, a 5-DOF task).

    Raises:
        ValueError: a tolerance that is not positive, or a sequence not of 3.
    """
    if type(pos_tol) in (float, int) and type(rot_tol) in (float, int) and pos_tol > 0 and rot_tol > 0:
        key = (pos_tol, rot_tol)
        known = _BALLS.get(key)
        if known is not None:  # the common case: a solve loop's tolerances, a dictionary lookup
            return known, False
        if math.isinf(pos_tol) or math.isinf(rot_tol):
            raise ValueError("an infinite tolerance frees one axis: give pos_tol or rot_tol per axis (3 values)")
        if len(_BALLS) > 64:
            _BALLS.clear()
        tol = _BALLS[key] = np.array([pos_tol] * 3 + [rot_tol] * 3, dtype=np.float64)
        tol.flags.writeable = False  # shared between calls
        return tol, False
    parts = []
    for name, tol in (("pos_tol", pos_tol), ("rot_tol", rot_tol)):
        value = np.atleast_1d(np.asarray(tol.cpu() if isinstance(tol, Tensor) else tol, dtype=np.float64))
        if value.ndim != 1 or len(value) not in (1, 3) or not (value > 0).all():
            raise ValueError(f"{name} {tol!r}: expected a tolerance > 0, or 3 of them (per axis; inf: free)")
        parts.append(value)
    box = any(len(p) == 3 for p in parts)
    if not box and not all(np.isfinite(p).all() for p in parts):
        raise ValueError("an infinite tolerance frees one axis: give pos_tol or rot_tol per axis (3 values)")
    return np.concatenate([np.broadcast_to(p, 3) for p in parts]), box


def refine(theta: Tensor, target_position: Tensor, target_rotation: Tensor, dh: DHTable | Mapping[str, Tensor],
           limits: JointLimits | None = None, *, max_iterations: int = 30, pos_tol: float | Sequence[float] = 1e-3,
           rot_tol: float | Sequence[float] = 1e-2, damping: float = DAMPING, time_limit: float | None = None,
           backend: str = "auto") -> IKSolution:
    """Refine joint angles by batched damped least squares until both tolerances hold or the steps are done.

    Tensors or NumPy arrays; float64 CPU inputs (and a :class:`DHTable`) are read without a copy, which is what
    makes one target cost a few microseconds (``docs/performance.md``).

    Args:
        theta: (B, n) start angles, radians.
        target_position: (B, 3) target positions, metres, base frame.
        target_rotation: (B, 3, 3) target rotations, base frame.
        dh: the D-H rows: a :class:`DHTable`, or a mapping ``a, d, alpha, theta_off`` (metres, radians), each (n,)
            (one arm) or (B, n) (one arm per target; the fields may mix the two), in ``theta``'s device; computed
            in float64.
        limits: the joint limits (default: ``None``: no limits, angles as they come).
        max_iterations: refinement iterations at most per target (0: evaluate the start only).
        pos_tol: position tolerance, metres (default: 1 mm), or 3 of them, per axis of the base frame
            (:func:`tolerances`).
        rot_tol: rotation tolerance, radians (default: 0.01): the geodesic angle, or per axis of the rotation
            vector.
        damping: the starting damping ``lambda`` (default: :data:`DAMPING`).
        time_limit: seconds: the targets still running then stop where they are, unconverged (default: ``None``:
            no limit). The compiled path checks the clock every :data:`ROUND` iterations, the torch path every one.
        backend: ``"compiled"`` (numba, :mod:`graphmatic_pl.ik.compiled`; CPU tensors), ``"torch"`` (any device),
            or ``"auto"``: compiled on the CPU where numba imports, else torch (default). The two agree to 1e-12 rad
            on the same starts.

    Returns:
        The :class:`IKSolution` (float64), its ``start`` the start projected into the limits.
    """
    if not isinstance(theta, (Tensor, np.ndarray)):
        theta = torch.as_tensor(theta)
    if theta.ndim != 2:
        raise ValueError(f"theta of shape {tuple(theta.shape)}: expected (B, n)")
    kinds = _kinds(dh, limits)
    table = dh if isinstance(dh, DHTable) else None
    given, dh = dh, (None if table is not None else dh_fields(dh))
    if max_iterations < 0:
        raise ValueError(f"max_iterations {max_iterations}: expected >= 0")
    if time_limit is not None and not time_limit > 0:
        raise ValueError(f"time_limit {time_limit!r}: expected seconds > 0, or None")
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    tol, box = tolerances(pos_tol, rot_tol)
    size, n = theta.shape
    if table is not None and table.dof != n:
        raise ValueError(f"dh: a table of {table.dof} joints for angles of {n}: expected one row per joint")
    for k in DH_FIELDS if table is None else ():  # a DHTable's fields are (n,) each by construction
        shape = tuple(getattr(dh[k], "shape", None) or np.shape(dh[k]))
        if shape not in ((n,), (size, n)):
            raise ValueError(f"dh.{k} of shape {shape}: expected ({n},) or ({size}, {n})")
    if limits is not None:
        limits.check(n)
    on_cpu = isinstance(theta, np.ndarray) or theta.device.type == "cpu"
    compiled_ok = on_cpu and _compiled.AVAILABLE
    if backend == "compiled" and not compiled_ok:
        raise ValueError("backend 'compiled' runs on CPU tensors with numba installed: "
                         + ("numba does not import" if not _compiled.AVAILABLE else f"theta is on {theta.device}"))
    run = _refine_compiled if backend == "compiled" or (backend == "auto" and compiled_ok) else _refine_torch
    deadline = None if time_limit is None else time.perf_counter() + time_limit
    if dh is None:  # a DHTable: the compiled kernel takes its cached rows, the torch path its fields
        dh = {} if run is _refine_compiled else dh_fields(given)
    if kinds is not None:
        if len(kinds) != n:
            raise ValueError(f"prismatic flags of {len(kinds)} joints for an arm of {n}: expected one per joint")
        dh["prismatic"] = kinds
    return run(theta, target_position, target_rotation, dh, limits, max_iterations, tol, box, damping, deadline,
               table)


def _kinds(dh, limits: JointLimits | None) -> np.ndarray | None:
    """The sliding joints, from the D-H rows (a :class:`DHTable`'s ``prismatic``, a mapping's ``"prismatic"``) or
    else the limits; refused where the two disagree."""
    kinds = joint_kinds(dh)
    held = None if limits is None or limits.prismatic is None else joint_kinds({"prismatic": limits.prismatic})
    if kinds is not None and held is not None and (kinds.shape != held.shape or (kinds != held).any()):
        raise ValueError("the D-H rows and the limits name different prismatic joints")
    if kinds is None and held is not None and isinstance(dh, DHTable):
        raise ValueError("the limits name prismatic joints and the D-H table none")
    return kinds if kinds is not None else held


#: The refinement's implementations (:func:`refine`'s ``backend``).
BACKENDS = ("auto", "compiled", "torch")
#: Iterations the compiled path runs between two looks at the clock, under a time limit.
ROUND = 4
#: The compiled kernel's settings arrays by tolerances, damping and iterations: a solve of one target in a loop
#: does not build its settings again (1.3 us of ~10).
_SETTINGS: dict[tuple, np.ndarray] = {}


def _refine_compiled(theta: Tensor, target_position: Tensor, target_rotation: Tensor, dh: Mapping[str, Tensor],
                     limits: JointLimits | None, max_iterations: int, tol: np.ndarray, box: bool, damping: float,
                     deadline: float | None, table: DHTable | None = None) -> IKSolution:
    """:func:`refine` by the compiled kernel (:func:`graphmatic_pl.ik.compiled.run`), on NumPy views of the
    tensors: a few microseconds around the kernel for one target."""
    size, n = theta.shape
    seed = _numpy(theta, (size, n))
    position, rotation = _numpy(target_position, (size, 3)), _numpy(target_rotation, (size, 3, 3))
    a, d, alpha, theta_off = (table.kernel_rows if table is not None
                              else (_numpy(dh[k]).reshape(-1, n) for k in DH_FIELDS))
    bounds = _compiled.pack_limits(None, None, None, n) if limits is None else limits.packed
    kinds = dh.get("prismatic")
    if kinds is not None and not np.array_equal(bounds[3] != 0, kinds):  # the rows' sliding joints, not the limits'
        bounds = bounds.copy()
        bounds[3] = kinds
    key = (tol.tobytes(), box, damping, max_iterations)
    settings = _SETTINGS.get(key)
    if settings is None:
        if len(_SETTINGS) > 64:
            _SETTINGS.clear()
        settings = _SETTINGS[key] = _compiled.pack_settings(tol, box, damping, max_iterations)
    start, out, report = np.empty((size, n)), np.empty((size, n)), np.empty((4, size))
    converged, steps = np.empty(size, dtype=np.bool_), np.empty(size, dtype=np.int64)
    kernel = (seed, position, rotation, a, d, alpha, theta_off, bounds, settings, start, out, report, converged, steps)
    if deadline is None:
        _compiled.run(*kernel, True, max_iterations)
    else:
        _compiled.run(*kernel, True, 0)
        for until in range(ROUND, max_iterations + ROUND, ROUND):
            if time.perf_counter() >= deadline or not (report[3] == _compiled.RUNNING).any():
                break
            _compiled.run(*kernel, False, min(until, max_iterations))
    return IKSolution(torch.from_numpy(out), torch.from_numpy(report[0]), torch.from_numpy(report[1]),
                      torch.from_numpy(converged), torch.from_numpy(steps), torch.from_numpy(start))


class RefineResult(NamedTuple):
    """What :class:`Refiner` returns: NumPy arrays, one row per target (a single target's 1-D input gives
    1-D ``theta`` and 0-D others): ``theta`` radians, ``converged``, ``pos_err`` metres, ``rot_err`` radians,
    ``iterations``, as :class:`IKSolution`'s."""

    theta: np.ndarray
    converged: np.ndarray
    pos_err: np.ndarray
    rot_err: np.ndarray
    iterations: np.ndarray


class Refiner:
    """:func:`refine` for one arm, prepared once: the path for one target at a time (a control loop), without the
    per-call work of :func:`refine` (its checks, the tensors in and out); NumPy arrays in and out, the compiled
    kernel only.

    Args:
        dh: the arm's D-H rows: a :class:`DHTable`, or a mapping ``a, d, alpha, theta_off``, each (n,).
        limits: the joint limits (default: ``None``: none).
        max_iterations, pos_tol, rot_tol, damping: as :func:`refine`'s.

    Example::

        solver = Refiner(table, JointLimits.of_family(family))
        out = solver(theta_now, position, rotation)   # (n,), (3,), (3, 3): out.theta (n,), out.converged ()

    Raises:
        ValueError: numba missing (the compiled kernel is this class), or D-H rows not of one arm.
    """

    def __init__(self, dh: DHTable | Mapping[str, Tensor], limits: JointLimits | None = None, *,
                 max_iterations: int = 30, pos_tol: float | Sequence[float] = 1e-3,
                 rot_tol: float | Sequence[float] = 1e-2, damping: float = DAMPING) -> None:
        if not _compiled.AVAILABLE:
            raise ValueError("Refiner runs the compiled kernel: numba does not import (use refine(..., "
                             "backend='torch'))")
        if max_iterations < 0:
            raise ValueError(f"max_iterations {max_iterations}: expected >= 0")
        kinds = _kinds(dh, limits)
        self.fields = [np.ascontiguousarray(v) for v in dh_arrays(dh).values()]
        n = self.fields[0].shape[-1] if self.fields[0].ndim == 1 else 0
        if n == 0 or any(f.shape != (n,) for f in self.fields):
            raise ValueError("Refiner: expected the D-H rows of one arm, each field (n,); for one arm per target "
                             "use refine()")
        self.fields = [f.reshape(1, n) for f in self.fields]
        self.dof = n
        if limits is not None:
            limits.check(n)
        self.bounds = _compiled.pack_limits(None, None, None, n) if limits is None else limits.packed
        if kinds is not None:
            self.bounds = self.bounds.copy()
            self.bounds[3] = kinds
        tol, box = tolerances(pos_tol, rot_tol)
        self.settings = _compiled.pack_settings(tol, box, damping, max_iterations)
        self.max_iterations = max_iterations

    def __call__(self, theta: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> RefineResult:
        """Refine ``theta`` (n,) or (B, n) towards ``position`` (3,) / (B, 3), ``rotation`` (3, 3) / (B, 3, 3)
        (float64 arrays are read without a copy)."""
        one = np.ndim(theta) == 1
        seed = np.ascontiguousarray(theta, dtype=np.float64).reshape(-1, self.dof)
        size = seed.shape[0]
        position = np.ascontiguousarray(position, dtype=np.float64).reshape(size, 3)
        rotation = np.ascontiguousarray(rotation, dtype=np.float64).reshape(size, 3, 3)
        start, out, report = np.empty((size, self.dof)), np.empty((size, self.dof)), np.empty((4, size))
        converged, steps = np.empty(size, dtype=np.bool_), np.empty(size, dtype=np.int64)
        _compiled.run(seed, position, rotation, *self.fields, self.bounds, self.settings, start, out, report,
                      converged, steps, True, self.max_iterations)
        if one:
            return RefineResult(out[0], converged[0], report[0, 0], report[1, 0], steps[0])
        return RefineResult(out, converged, report[0], report[1], steps)


def dh_arrays(dh: DHTable | Mapping[str, Tensor]) -> dict[str, np.ndarray]:
    """The D-H fields as float64 NumPy arrays, each (n,) or (B, n) as it comes."""
    return {k: v.detach().cpu().numpy().astype(np.float64, copy=False) if isinstance(v, Tensor)
            else np.asarray(v, dtype=np.float64) for k, v in dh_fields(dh).items()}


def _numpy(x, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A C-contiguous float64 NumPy array of ``x`` (a view where it already is one), broadcast to ``shape``."""
    try:  # the common case, a float64 array or CPU tensor of the shape, seen without a copy
        view = x if type(x) is np.ndarray else x.numpy()
    except (AttributeError, TypeError, RuntimeError):  # not a tensor, not on the CPU, or requires grad
        view = None
    if view is not None and view.dtype == np.float64 and view.flags.c_contiguous and (
            shape is None or view.shape == shape):
        return view
    x = x.detach() if isinstance(x, Tensor) else torch.as_tensor(x)
    if shape is not None and tuple(x.shape) != shape:
        x = x.expand(shape)
    return np.ascontiguousarray(x.to("cpu", torch.float64).numpy())


def _converged(error: Tensor, angle: Tensor, tol: Tensor, box: bool) -> Tensor:
    """Both tolerances met (:func:`tolerances`): by norm and angle, or per axis."""
    if box:
        return (error.abs() <= tol).all(-1)
    return (error[:, :3].norm(dim=-1) <= tol[0]) & (angle <= tol[3])


def _refine_torch(theta: Tensor, target_position: Tensor, target_rotation: Tensor, dh: Mapping[str, Tensor],
                  limits: JointLimits | None, max_iterations: int, tol_array: np.ndarray, box: bool, damping: float,
                  deadline: float | None, table: DHTable | None = None) -> IKSolution:
    """:func:`refine` by batched tensor operations, on any device: the working set of unfinished targets is
    compacted whenever some finish."""
    theta = torch.as_tensor(theta)
    size, n = theta.shape
    device, dtype = theta.device, torch.float64
    kinds = dh.get("prismatic")
    dh = {k: torch.as_tensor(dh[k], dtype=dtype, device=device) for k in DH_FIELDS}
    if any(v.dim() == 2 for v in dh.values()):  # one arm per target: every field (B, n), as the kernels index them
        dh = {k: v.expand(size, n) for k, v in dh.items()}
    if kinds is not None:  # (n,), shared by every row: _rows leaves it whole
        dh["prismatic"] = torch.as_tensor(kinds, device=device)
    limits = limits.to(dtype, device) if limits is not None else None
    project = limits.project if limits is not None else (lambda t: t)
    target_position = torch.as_tensor(target_position).to(device, dtype).expand(size, 3)
    target_rotation = torch.as_tensor(target_rotation).to(device, dtype).expand(size, 3, 3)
    tol = torch.tensor(tol_array, dtype=dtype, device=device)  # a copy: the array is shared (read-only)
    weight = 1.0 / tol

    seed = project(theta.to(dtype)).clone()  # never the caller's tensor (`to` and no limits return it)
    position, rotation, jacobian = dh_kinematics(seed, **dh)
    error, pos_err, rot_err = pose_error(position, rotation, target_position, target_rotation)
    out_theta, out_pos, out_rot = seed.clone(), pos_err, rot_err
    out_iterations = torch.zeros(size, dtype=torch.long, device=device)
    converged = _converged(error, rot_err, tol, box)

    # The working set: the targets still running, compacted whenever some finish. `error` is the raw pose error of
    # the accepted angles, `jacobian` their weighted Jacobian.
    index = (~converged).nonzero().squeeze(1) if max_iterations > 0 else converged.new_zeros(0, dtype=torch.long)
    work = {"theta": seed[index], "error": error[index], "angle": rot_err[index],
            "jacobian": jacobian[index] * weight[:, None], "pos": target_position[index],
            "rot": target_rotation[index], "lam": torch.full((len(index),), damping, dtype=dtype, device=device)}
    work["cost"] = (work["error"] * weight).square().sum(-1)
    rows = _rows(dh, index)
    eye = torch.eye(n, dtype=dtype, device=device)
    for step in range(1, max_iterations + 1):
        if len(index) == 0:
            break
        jw = work["jacobian"]
        hessian = jw.transpose(1, 2) @ jw
        gradient = (jw.transpose(1, 2) @ (work["error"] * weight)[:, :, None])
        scale = torch.diagonal(hessian, dim1=1, dim2=2) * work["lam"][:, None]
        delta, info = torch.linalg.solve_ex(hessian + scale[:, :, None] * eye, gradient)
        candidate = project(work["theta"] + delta.squeeze(-1))
        position, rotation, jacobian = dh_kinematics(candidate, **rows)
        error, pos_err, rot_err = pose_error(position, rotation, work["pos"], work["rot"])
        cost = (error * weight).square().sum(-1)
        better = (cost < work["cost"]) & (info == 0)
        new = {"theta": candidate, "error": error, "angle": rot_err, "jacobian": jacobian * weight[:, None],
               "cost": cost}
        if bool(better.all()):  # the common case: no row keeps its old state
            work.update(new)
        else:
            for k, v in new.items():
                work[k] = torch.where(better.view(-1, *(1,) * (v.dim() - 1)), v, work[k])
        work["lam"] = torch.where(better, (work["lam"] / _SHRINK).clamp_min(_MIN_DAMPING), work["lam"] * _GROW)
        done = better & _converged(error, rot_err, tol, box)
        out_of_time = deadline is not None and time.perf_counter() >= deadline
        finished = done | (work["lam"] > MAX_DAMPING) | (step == max_iterations) | out_of_time
        if not bool(finished.any()):
            continue
        # Write back the finished targets, with the errors of their accepted angles, and keep the rest.
        ids = index[finished]
        out_theta[ids] = work["theta"][finished]
        out_pos[ids] = work["error"][finished, :3].norm(dim=-1)
        out_rot[ids] = work["angle"][finished]
        out_iterations[ids] = step
        converged[ids] = done[finished]
        keep = ~finished
        index = index[keep]
        work = {k: v[keep] for k, v in work.items()}
        rows = _rows(dh, index)
    return IKSolution(out_theta, out_pos, out_rot, converged, out_iterations, seed)
