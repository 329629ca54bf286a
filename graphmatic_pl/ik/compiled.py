"""The refinement compiled: FK, Jacobian and the Levenberg-Marquardt step fused per target, in a parallel loop.

The same algorithm as :func:`graphmatic_pl.ik.refine.refine`'s torch path (``backend="torch"``), step for step
(the tests hold the two to 1e-12 rad on the same starts), written as one loop per target and compiled by numba
(``@njit(parallel=True)``): a 6-joint iteration is about a thousand floating-point operations, and in torch each of
its ~60 small tensor operations costs more than the arithmetic. Here a target never waits for another (each leaves
its loop when it converges), every number stays in registers or a few scratch arrays of its own, and the batch is
split over the cores by ``prange``. ``docs/performance.md`` measures it against the torch path and EAIK, and says
why numba and not ``torch.compile``.

The kernels are compiled on first use and cached on disk (``cache=True``: next to this file, or in
``NUMBA_CACHE_DIR``); the first call of a fresh install pays the compile (measured in ``docs/performance.md``).

A batch's state between two calls (what a time limit's next round continues from) is ``theta`` (B, n), the
accepted angles, ``report`` (4, B): their position and rotation errors, the damping and the state (0 running,
1 converged, 2 stopped: iterations spent or no progress), and ``steps`` (B,), the iterations taken.
"""

from __future__ import annotations

import math
import types

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; the torch path stands in where it cannot install
    numba = None

__all__ = ["AVAILABLE", "RUNNING", "CONVERGED", "STOPPED", "run", "pack_limits", "pack_settings"]

#: Whether the compiled path can run (numba imports).
AVAILABLE = numba is not None
RUNNING, CONVERGED, STOPPED = 0, 1, 2

# The damping rule of graphmatic_pl.ik.refine (kept in one place there; repeated here as compile-time constants).
_SHRINK, _GROW, _MIN_DAMPING, _MAX_DAMPING = 3.0, 10.0, 1e-9, 1e8
_TWO_PI = 2.0 * math.pi


def _kinematics(theta, a, d, ct_sa, n, pos, rot, axes, origins):
    """O_n (pos, 3) and R_0^n (rot, 9, row-major) of one chain, with each joint's axis z_(i-1) and origin O_(i-1)
    (axes, origins: (n, 3)): the entrywise formula of :func:`graphmatic_pl.kinematics.jacobian.dh_kinematics`.
    ``a``, ``d`` (n,) its D-H lengths, ``ct_sa`` (4, n) its ``theta_off``, ``cos alpha``, ``sin alpha`` and
    prismatic (0/1: the joint's variable is added to ``d``, its angle is ``theta_off``)."""
    for k in range(9):
        rot[k] = 0.0
    rot[0] = rot[4] = rot[8] = 1.0
    pos[0] = pos[1] = pos[2] = 0.0
    for i in range(n):
        slide = ct_sa[3, i] != 0.0
        t = ct_sa[0, i] if slide else theta[i] + ct_sa[0, i]
        di = d[i] + theta[i] if slide else d[i]
        ct, st, ca, sa = math.cos(t), math.sin(t), ct_sa[1, i], ct_sa[2, i]
        axes[i, 0], axes[i, 1], axes[i, 2] = rot[2], rot[5], rot[8]
        origins[i, 0], origins[i, 1], origins[i, 2] = pos[0], pos[1], pos[2]
        for r in range(3):
            r0, r1, r2 = rot[3 * r], rot[3 * r + 1], rot[3 * r + 2]
            u = r0 * ct + r1 * st
            w = r1 * ct - r0 * st
            rot[3 * r] = u
            rot[3 * r + 1] = w * ca + r2 * sa
            rot[3 * r + 2] = r2 * ca - w * sa
            pos[r] = pos[r] + u * a[i] + r2 * di


def _jacobian(pos, axes, origins, weight, n, out, ct_sa):
    """The weighted geometric Jacobian (6, n) into ``out``: rows z x (O_n - O_(i-1)) and z, times ``weight`` (a
    prismatic joint's, ``ct_sa[3]``: z and 0)."""
    for i in range(n):
        zx, zy, zz = axes[i, 0], axes[i, 1], axes[i, 2]
        if ct_sa[3, i] != 0.0:
            out[0, i], out[1, i], out[2, i] = zx * weight[0], zy * weight[1], zz * weight[2]
            out[3, i] = out[4, i] = out[5, i] = 0.0
            continue
        lx, ly, lz = pos[0] - origins[i, 0], pos[1] - origins[i, 1], pos[2] - origins[i, 2]
        out[0, i] = (zy * lz - zz * ly) * weight[0]
        out[1, i] = (zz * lx - zx * lz) * weight[1]
        out[2, i] = (zx * ly - zy * lx) * weight[2]
        out[3, i] = zx * weight[3]
        out[4, i] = zy * weight[4]
        out[5, i] = zz * weight[5]


def _pose_error(pos, rot, target_pos, target_rot, out, m):
    """``[p_t - p, log(R_t R^T)]`` into ``out`` (6,), returning the geodesic angle; ``target_pos`` (3,),
    ``target_rot`` (3, 3), ``m`` (9,) scratch. :func:`graphmatic_pl.kinematics.jacobian.rotation_log`, number for
    number."""
    out[0], out[1], out[2] = target_pos[0] - pos[0], target_pos[1] - pos[1], target_pos[2] - pos[2]
    for i in range(3):
        for j in range(3):
            m[3 * i + j] = (target_rot[i, 0] * rot[3 * j] + target_rot[i, 1] * rot[3 * j + 1]
                            + target_rot[i, 2] * rot[3 * j + 2])
    vx, vy, vz = 0.5 * (m[7] - m[5]), 0.5 * (m[2] - m[6]), 0.5 * (m[3] - m[1])
    cos = 0.5 * (m[0] + m[4] + m[8] - 1.0)
    sin = math.sqrt(vx * vx + vy * vy + vz * vz)
    angle = math.atan2(sin, cos)
    ratio = angle / sin if sin > 1e-300 else 1.0
    out[3], out[4], out[5] = vx * ratio, vy * ratio, vz * ratio
    if cos < -0.9:
        # the axis from the symmetric part's largest diagonal entry's column (the first of equal ones, as argmax)
        k = 0
        best = m[0] - cos
        for j in (1, 2):
            if m[4 * j] - cos > best:
                best, k = m[4 * j] - cos, j
        c0 = 0.5 * (m[k] + m[3 * k]) - (cos if k == 0 else 0.0)
        c1 = 0.5 * (m[3 + k] + m[3 * k + 1]) - (cos if k == 1 else 0.0)
        c2 = 0.5 * (m[6 + k] + m[3 * k + 2]) - (cos if k == 2 else 0.0)
        norm = max(math.sqrt(c0 * c0 + c1 * c1 + c2 * c2), 1e-300)
        sign = -1.0 if (c0 * vx + c1 * vy + c2 * vz) / norm < 0 else 1.0
        out[3], out[4], out[5] = c0 / norm * sign * angle, c1 / norm * sign * angle, c2 / norm * sign * angle
    return angle


def _project(theta, limits, n):
    """Wrap the periodic joints into [lower, lower + 2 pi), clamp the others (``limits`` (3, n): lower, upper,
    periodic as 0/1), in place: :meth:`graphmatic_pl.ik.refine.JointLimits.project`."""
    for i in range(n):
        lower = limits[0, i]
        if limits[2, i] != 0.0:
            theta[i] = lower + _turn_mod(theta[i] - lower)
        else:
            theta[i] = min(max(theta[i], lower), limits[1, i])


def _turn_mod(x):
    """``x % (2 pi)`` as Python's ``%`` gives it, bit for bit, without its ``fmod`` (~20 ns a call here) for ``x`` in
    [-2 pi, 4 pi): unchanged in [0, 2 pi), ``x - 2 pi`` above (exact: Sterbenz's lemma) and ``x + 2 pi`` below (the
    one rounding Python's ``%`` makes there too)."""
    if 0.0 <= x < _TWO_PI:
        return x + 0.0  # -0.0 as +0.0, as Python's % gives it (exact for every other x)
    if _TWO_PI <= x < 2.0 * _TWO_PI:
        return x - _TWO_PI
    if -_TWO_PI <= x < 0.0:
        return x + _TWO_PI
    return x % _TWO_PI


def _converged(err, angle, tol, box):
    """Both tolerances met: ``|p_t - p| <= tol[0]`` and ``angle <= tol[3]``, or per axis ``|e_k| <= tol[k]``."""
    if box:
        for k in range(6):
            if not abs(err[k]) <= tol[k]:
                return False
        return True
    return math.sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2]) <= tol[0] and angle <= tol[3]


def _cost(err, weight):
    s = 0.0
    for k in range(6):
        e = err[k] * weight[k]
        s += e * e
    return s


def _solve(m, rhs, n):
    """``m x = rhs`` (n x n) by Gaussian elimination with partial pivoting, ``rhs`` overwritten by ``x``, ``m`` by
    its factors (LAPACK's getrf and getrs, as torch.linalg.solve_ex); False where a pivot is exactly zero."""
    for c in range(n):
        p, big = c, abs(m[c, c])
        for r in range(c + 1, n):
            if abs(m[r, c]) > big:
                p, big = r, abs(m[r, c])
        if big == 0.0:
            return False
        if p != c:
            for j in range(n):
                m[c, j], m[p, j] = m[p, j], m[c, j]
            rhs[c], rhs[p] = rhs[p], rhs[c]
        for r in range(c + 1, n):
            f = m[r, c] / m[c, c]
            for j in range(c + 1, n):
                m[r, j] -= f * m[c, j]
            rhs[r] -= f * rhs[c]
    for c in range(n - 1, -1, -1):
        s = rhs[c]
        for j in range(c + 1, n):
            s -= m[c, j] * rhs[j]
        rhs[c] = s / m[c, c]
    return True


def _refine(seed, position, rotation, a, d, alpha, theta_off, limits, settings, start, theta, report, converged, steps,
            fresh, until, chunks):
    """Refine every row of ``seed`` (B, n) towards its target (``position`` (B, 3), ``rotation`` (B, 3, 3)) into
    ``theta`` (B, n), until it converges, stops, or has taken ``until`` iterations in all.

    ``a, d, alpha, theta_off``: (1 or B, n) each (one arm for all, or one per row; each field on its own);
    ``limits`` (4, n), ``settings`` (15,): see :func:`pack_limits`, :func:`pack_settings`. ``start`` (B, n): the
    seeds projected into the limits (written where ``fresh``). ``report`` (4, B): position error, rotation error,
    damping, state; ``converged`` (B,) bool, ``steps`` (B,) int64 iterations. ``fresh``: start from ``seed``
    projected into the limits; else continue from ``theta`` and ``report`` (a time limit's next round; the pose
    and Jacobian of ``theta`` are evaluated again, to the same numbers). ``chunks``: parts the rows are split into,
    each with its scratch arrays (1 serial; a few per thread in parallel, so that a slow part does not hold the rest).
    """
    size = seed.shape[0]
    # the rows in ``chunks`` parts (a few per thread), each with its own scratch arrays, allocated once per part
    for c in numba.prange(chunks):
        _refine_rows(c * size // chunks, (c + 1) * size // chunks, seed, position, rotation, a, d, alpha, theta_off,
                     limits, settings, start, theta, report, converged, steps, fresh, until)


def _refine_rows(lo, hi, seed, position, rotation, a, d, alpha, theta_off, limits, settings, start, theta, report,
                 converged, steps, fresh, until):
    """The rows ``lo .. hi - 1`` of :func:`_refine`, with scratch arrays of their own: one part of the batch.
    Compiled once and called by both kernels, the serial one and the parallel one, which are then a loop each over
    the parts (numba's parallel pass compiles a loop body of its own: with the whole loop inlined there the two
    kernels compiled in 5.6 + 6-8 s on a fresh install, docs/performance.md)."""
    n = seed.shape[1]
    weight, tol = settings[0:6], settings[6:12]
    box, damping, max_iterations = settings[12] != 0.0, settings[13], int(settings[14])
    strides = np.array([0 if f.shape[0] == 1 else 1 for f in (a, d, alpha, theta_off)], dtype=np.int64)
    pos, rot, scratch = np.empty(3), np.empty(9), np.empty(9)
    axes, origins, ct_sa = np.empty((n, 3)), np.empty((n, 3)), np.empty((4, n))
    for i in range(n):
        ct_sa[3, i] = limits[3, i]
    lengths_a, lengths_d = np.empty(n), np.empty(n)
    m, delta, candidate = np.empty((n, n)), np.empty(n), np.empty(n)
    err, trial_err, werr, jw = np.empty(6), np.empty(6), np.empty(6), np.empty((6, n))
    for b in range(lo, hi):
        if not fresh and report[3, b] != RUNNING:
            continue
        for i in range(n):
            lengths_a[i], lengths_d[i] = a[b * strides[0], i], d[b * strides[1], i]
            ct_sa[0, i] = theta_off[b * strides[3], i]
            ct_sa[1, i], ct_sa[2, i] = math.cos(alpha[b * strides[2], i]), math.sin(alpha[b * strides[2], i])
        if fresh:
            for i in range(n):
                start[b, i] = seed[b, i]
            _project(start[b], limits, n)
            for i in range(n):
                theta[b, i] = start[b, i]
        _kinematics(theta[b], lengths_a, lengths_d, ct_sa, n, pos, rot, axes, origins)
        _jacobian(pos, axes, origins, weight, n, jw, ct_sa)
        angle = _pose_error(pos, rot, position[b], rotation[b], err, scratch)
        if fresh:
            taken, lam = 0, damping
            state = (CONVERGED if _converged(err, angle, tol, box) else
                     RUNNING if max_iterations > 0 else STOPPED)
        else:
            taken, lam, state = steps[b], report[2, b], RUNNING
        cost = _cost(err, weight)
        while state == RUNNING and taken < until:
            taken += 1
            for k in range(6):
                werr[k] = err[k] * weight[k]
            for i in range(n):
                g = 0.0
                for k in range(6):
                    g += jw[k, i] * werr[k]
                delta[i] = g
                for j in range(i, n):
                    h = 0.0
                    for k in range(6):
                        h += jw[k, i] * jw[k, j]
                    m[i, j] = h
                    m[j, i] = h
            for i in range(n):
                m[i, i] = m[i, i] + m[i, i] * lam
            better = False
            if _solve(m, delta, n):
                for i in range(n):
                    candidate[i] = theta[b, i] + delta[i]
                _project(candidate, limits, n)
                _kinematics(candidate, lengths_a, lengths_d, ct_sa, n, pos, rot, axes, origins)
                trial_angle = _pose_error(pos, rot, position[b], rotation[b], trial_err, scratch)
                trial_cost = _cost(trial_err, weight)
                better = trial_cost < cost
            if better:
                _jacobian(pos, axes, origins, weight, n, jw, ct_sa)
                for i in range(n):
                    theta[b, i] = candidate[i]
                for k in range(6):
                    err[k] = trial_err[k]
                cost, angle = trial_cost, trial_angle
                lam = max(lam / _SHRINK, _MIN_DAMPING)
                if _converged(err, angle, tol, box):
                    state = CONVERGED
                    break
            else:
                lam = lam * _GROW
            if lam > _MAX_DAMPING or taken >= max_iterations:
                state = STOPPED
        report[0, b] = math.sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2])
        report[1, b] = angle
        report[2, b], report[3, b] = lam, state
        converged[b], steps[b] = state == CONVERGED, taken


def pack_limits(lower, upper, periodic, n: int, prismatic=None) -> np.ndarray:
    """(4, n) float64: lower, upper, periodic (0/1), prismatic (0/1, default all 0); no limits is (-inf, inf, 0),
    which projection leaves alone."""
    kinds = np.zeros(n) if prismatic is None else np.asarray(prismatic, np.float64).reshape(n)
    if lower is None:
        return np.stack([np.full(n, -np.inf), np.full(n, np.inf), np.zeros(n), kinds])
    return np.ascontiguousarray(np.stack([np.asarray(lower, np.float64), np.asarray(upper, np.float64),
                                          np.asarray(periodic, np.float64), kinds]))


def pack_settings(tol: np.ndarray, box: bool, damping: float, max_iterations: int) -> np.ndarray:
    """(15,) float64: the weights 1 / tol (6,; 0 for a free axis, tol = inf), the tolerances (6,), box (0/1),
    damping, max_iterations."""
    settings = np.empty(15)
    np.divide(1.0, tol, out=settings[0:6])
    settings[6:12] = tol
    settings[12], settings[13], settings[14] = box, damping, max_iterations
    return settings


def _renamed(function, name: str):
    """A copy of ``function`` under another name (and qualified name)."""
    code = function.__code__.replace(co_name=name)
    if hasattr(code, "co_qualname"):  # Python 3.11+
        code = code.replace(co_qualname=name)
    copy = types.FunctionType(code, function.__globals__, name, function.__defaults__, function.__closure__)
    copy.__qualname__, copy.__doc__ = name, function.__doc__
    return copy


if AVAILABLE:
    _jit = numba.njit(cache=True, fastmath=False, nogil=True)
    _kinematics, _jacobian, _pose_error = _jit(_kinematics), _jit(_jacobian), _jit(_pose_error)
    _turn_mod = _jit(_turn_mod)
    _project, _converged, _cost, _solve = _jit(_project), _jit(_converged), _jit(_cost), _jit(_solve)
    _refine_rows = _jit(_refine_rows)
    #: The kernel serial (one or a few targets: no thread start-up) and parallel (a batch over the cores), compiled
    #: from two copies of the function under their own names: numba's disk cache files are named by the function's
    #: qualified name and line and its entries keyed by signature, target and bytecode, not by the options
    #: (numba/core/caching.py, ``_index_key``), so one function compiled both ways loaded the parallel code for the
    #: serial kernel (4.8 us against 1.7 for one target, measured by hand).
    refine_serial = _jit(_renamed(_refine, "_refine_serial"))
    refine_parallel = numba.njit(cache=True, fastmath=False, nogil=True, parallel=True)(
        _renamed(_refine, "_refine_parallel"))

#: From this many targets on, the parallel kernel (waking the threads costs a few microseconds).
PARALLEL_MIN_ROWS = 16


def run(seed, position, rotation, a, d, alpha, theta_off, limits, settings, start, theta, report, converged, steps,
        fresh, until):
    """:func:`_refine` by the serial or parallel kernel, by batch size."""
    size = seed.shape[0]
    if size >= PARALLEL_MIN_ROWS:
        refine_parallel(seed, position, rotation, a, d, alpha, theta_off, limits, settings, start, theta, report,
                        converged, steps, fresh, until, min(size, 4 * numba.get_num_threads()))
    else:
        refine_serial(seed, position, rotation, a, d, alpha, theta_off, limits, settings, start, theta, report,
                      converged, steps, fresh, until, 1)
