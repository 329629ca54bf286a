"""The solver's speed beside analytic IK (``benchmarks/ik.py --speed``): the compiled refinement, the torch one, EAIK
and ``analytic`` / ``auto`` in one run, on arms built from the bundled families (no model needed).

* ``refine_dof6_*``: throughput of :func:`graphmatic_pl.ik.refine` on the paper's dof6 (one arm, ``--speed-rows``
  targets from the true angles plus uniform noise of +-``--speed-noise`` degrees, tolerances 1e-6 so that each
  target takes several iterations): row-iterations per second (``iterations`` summed over the rows, a rejected step
  counted, over the wall time) for ``compiled`` and ``torch``; and the share of the machine's float64 peak the
  compiled one reaches, at :data:`FLOPS_PER_ITERATION` per row-iteration.
* ``ur5_*``: a UR5 (the bundled ``ur5`` family's nominal arm), ``--speed-poses`` poses at random angles:
  EAIK's ``IK_batched`` (1 thread; 2 threads) and ``IK`` per pose; ``analytic`` and ``auto``
  (:func:`graphmatic_pl.solve`, every solution, in this package's form) per pose, batched and one pose a call,
  and :class:`~graphmatic_pl.ik.analytic.AnalyticIK` one pose a call;
  the refinement of one target from a near seed (the true angles plus +-``--speed-near`` degrees) in a batch
  and one target a call (``refine`` on float64 tensors; on NumPy arrays with a ``DHTable``; :class:`Refiner`).
* ``lm_step_*`` (``--speed-torch-compile``): one Levenberg-Marquardt step of the torch path for every row (no row
  leaving), eager and compiled by ``torch.compile``: the other candidate tool for the compiled refinement.
* ``compile_seconds_*``: the first call of a fresh install (an empty numba cache: compiling the kernels), and
  the first call of a later process (loading them from the cache), each in a new Python process.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks._common import timed
from graphmatic_pl.ik import JointLimits, Refiner, refine, solve
from graphmatic_pl.ik.analytic import AnalyticIK
from graphmatic_pl.kinematics import DHTable, load_family
from graphmatic_pl.kinematics.jacobian import dh_pose

__all__ = ["bench_speed", "FLOPS_PER_ITERATION", "markdown_speed"]

#: Floating-point operations of one 6-joint row-iteration of the compiled kernel, counted from its loops: the
#: normal equations (21 entries x 6 products and sums, the gradient 6 x 6 x 2: 324), the damped 6 x 6 LU solve
#: (2 n^3 / 3 + 2 n^2: 216), the chain (per joint 3 x 14 for the rotation and origin, sin and cos counted as one
#: each: 264), the pose error (the 3 x 3 product 45, the log 20: 65), the Jacobian (6 x 9: 54) and the cost and
#: step (30): 953.
FLOPS_PER_ITERATION = 953
FIELDS = ("a", "d", "alpha", "theta_off")


def _arm(name: str, nominal: bool):
    """A family's arm: its nominal D-H rows (a UR5 as UR publishes it) or one drawn by its length rule."""
    family = load_family(name)
    if nominal:
        table = DHTable(a=np.array([j.a[0] for j in family.joints]), d=np.array([j.d[0] for j in family.joints]),
                        alpha=np.array([j.alpha for j in family.joints]),
                        theta_off=np.array([j.theta_off for j in family.joints]))
    else:
        table = family.dh_table(family.sample_link_lengths(np.random.default_rng(0)))
    return family, table, {k: torch.tensor(getattr(table, k)) for k in FIELDS}


def _time(run, repeats: int) -> float:
    """The median wall time of ``repeats`` runs (:func:`benchmarks._common.timed`), after one warm-up."""
    run()
    return timed(run, repeats)[1]


def _per_call(run, calls: int) -> float:
    """Median seconds of one call over ``calls`` (in 10 timed groups), after warm-ups."""
    for _ in range(min(calls, 20)):
        run()
    group = max(1, calls // 10)
    times = []
    for _ in range(10):
        started = time.perf_counter()
        for _ in range(group):
            run()
        times.append((time.perf_counter() - started) / group)
    return float(np.median(times))


def _noisy(theta: torch.Tensor, degrees: float, seed: int) -> torch.Tensor:
    noise = torch.rand(theta.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(seed)) * 2 - 1
    return theta + noise * math.radians(degrees)


def _lm_step(theta, lam, cost, error, jacobian, position, rotation, a, d, alpha, theta_off, weight, eye):
    """One Levenberg-Marquardt iteration of the torch path for every row, no row leaving (what ``torch.compile``
    can take whole: the torch path's compaction is data-dependent): the candidate, its pose error, the accepted
    state."""
    from graphmatic_pl.kinematics.jacobian import dh_kinematics, pose_error

    jw = jacobian * weight[:, None]
    hessian = jw.transpose(1, 2) @ jw
    gradient = jw.transpose(1, 2) @ (error * weight)[:, :, None]
    scale = torch.diagonal(hessian, dim1=1, dim2=2) * lam[:, None]
    delta = torch.linalg.solve(hessian + scale[:, :, None] * eye, gradient).squeeze(-1)
    candidate = theta + delta
    p, r, j = dh_kinematics(candidate, a, d, alpha, theta_off)
    e, _, _ = pose_error(p, r, position, rotation)
    c = (e * weight).square().sum(-1)
    better = c < cost
    return (torch.where(better[:, None], candidate, theta), torch.where(better, lam / 3, lam * 10),
            torch.where(better, c, cost), torch.where(better[:, None], e, error),
            torch.where(better[:, None, None], j, jacobian))


def _torch_compile_rates(dh: dict, position: torch.Tensor, rotation: torch.Tensor, start: torch.Tensor,
                         steps: int = 10) -> dict[str, float]:
    """Row-iterations per second of :func:`_lm_step`, eager and ``torch.compile``-d (inductor, CPU), on the same
    rows; and the compile's first call."""
    from graphmatic_pl.kinematics.jacobian import dh_kinematics, pose_error

    weight = torch.tensor([1e3] * 3 + [1e2] * 3, dtype=torch.float64)
    eye = torch.eye(start.shape[1], dtype=torch.float64)
    p, r, j = dh_kinematics(start, **dh)
    e, _, _ = pose_error(p, r, position, rotation)
    state0 = (start, torch.full((len(start),), 1e-3, dtype=torch.float64), (e * weight).square().sum(-1), e, j)
    out = {}
    fields = [dh[k] for k in FIELDS]
    compiled = torch.compile(_lm_step, dynamic=False)
    for name, step in (("eager", _lm_step), ("torch_compile", compiled)):
        began = time.perf_counter()
        step(*state0, position, rotation, *fields, weight, eye)
        first = time.perf_counter() - began

        def run(step=step):
            state = state0
            for _ in range(steps):
                state = step(*state, position, rotation, *fields, weight, eye)
            return state
        seconds = _time(run, 3)
        out[f"lm_step_{name}_row_iterations_per_s"] = steps * len(start) / seconds
        if name == "torch_compile":
            out["lm_step_torch_compile_first_call_s"] = first
    return out


def _compile_seconds() -> dict[str, float]:
    """The first refine of a new process with an empty numba cache, then with the cache it wrote."""
    code = ("import time, torch; t = time.perf_counter(); from graphmatic_pl.ik import refine; "
            "th = torch.zeros(1, 6, dtype=torch.float64); dh = {k: torch.ones(6, dtype=torch.float64) for k in "
            "('a', 'd', 'alpha', 'theta_off')}; i = time.perf_counter(); "
            "refine(th, torch.zeros(1, 3, dtype=torch.float64), torch.eye(3, dtype=torch.float64)[None], dh); "
            "refine(th.repeat(32, 1), torch.zeros(32, 3, dtype=torch.float64), "
            "torch.eye(3, dtype=torch.float64).repeat(32, 1, 1), dh); print(time.perf_counter() - i)")
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for name in ("compile_seconds_fresh", "compile_seconds_cached"):
            done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                                  cwd=Path(__file__).resolve().parents[1])
            out[name] = float(done.stdout.strip().splitlines()[-1])
    return out


def bench_speed(args) -> dict[str, Any]:
    from eaik.IK_DH import DhRobot

    out: dict[str, Any] = {}
    # The refinement's throughput on dof6.
    family, table, dh = _arm("dof6", nominal=False)
    limits = JointLimits.of_family(family)
    truth = limits.sample(args.speed_rows, torch.Generator().manual_seed(args.seed))
    position, rotation = dh_pose(truth, **dh)
    start = _noisy(truth, args.speed_noise, args.seed + 1)
    tight = {"pos_tol": 1e-6, "rot_tol": 1e-6, "max_iterations": 30}
    for backend in ("compiled", "torch"):
        sol = refine(start, position, rotation, dh, limits, backend=backend, **tight)
        seconds = _time(lambda b=backend: refine(start, position, rotation, dh, limits, backend=b, **tight),
                        args.repeats if backend == "compiled" else 1)
        rows = int(sol.iterations.sum())
        out[f"refine_dof6_{backend}_row_iterations_per_s"] = rows / seconds
        out[f"refine_dof6_{backend}_seconds"] = seconds
        out[f"refine_dof6_{backend}_iterations_mean"] = rows / len(start)
        out[f"refine_dof6_{backend}_success"] = float(sol.converged.double().mean())
    out["refine_dof6_gflops"] = out["refine_dof6_compiled_row_iterations_per_s"] * FLOPS_PER_ITERATION / 1e9
    # the same algorithm, one step for every row, eager and by torch.compile: the tool choice (docs/performance.md)
    if args.speed_torch_compile:
        out.update(_torch_compile_rates(dh, position, rotation, start))

    # A UR5: EAIK, analytic, auto, and the refinement from a near seed.
    family, table, dh = _arm("ur5", nominal=True)
    limits = JointLimits.of_family(family)
    truth = limits.sample(args.speed_poses, torch.Generator().manual_seed(args.seed + 2))
    position, rotation = dh_pose(truth, **dh)
    poses = np.zeros((len(truth), 4, 4))
    poses[:, :3, :3], poses[:, :3, 3], poses[:, 3, 3] = rotation.numpy(), position.numpy(), 1.0
    robot = DhRobot(table.alpha, table.a, table.d)
    size = len(poses)
    for threads in (1, 2):
        seconds = _time(lambda t=threads: robot.IK_batched(poses, t), args.repeats)
        out[f"ur5_eaik_batched_{threads}t_us_per_pose"] = seconds / size * 1e6
    one_pose = poses[0]
    out["ur5_eaik_single_us"] = _per_call(lambda: robot.IK(one_pose), 2000) * 1e6
    solutions = np.mean([sum(1 for ls in r.is_LS if not ls) for r in robot.IK_batched(poses, 1)])
    out["ur5_eaik_solutions_mean"] = float(solutions)
    target = torch.from_numpy(poses)
    for method in ("analytic", "auto"):
        seconds = _time(lambda m=method: solve(None, target, dh, method=m, family=family,
                                               solutions=1 if m == "auto" else None), args.repeats)
        out[f"ur5_{method}_batched_us_per_pose"] = seconds / size * 1e6
        out[f"ur5_{method}_single_us"] = _per_call(
            lambda m=method: solve(None, target[:1], dh, method=m, family=family,
                                   solutions=1 if m == "auto" else None), 200) * 1e6
    every = solve(None, target, dh, method="analytic", family=family)
    out["ur5_analytic_solutions_mean"] = float(every.count.double().mean())
    prepared = AnalyticIK(table, limits)
    pose_p, pose_r = position[0].numpy(), rotation[0].numpy()
    out["ur5_analytic_prepared_single_us"] = _per_call(lambda: prepared(pose_p, pose_r), 2000) * 1e6
    out["ur5_analytic_prepared_matrix_us"] = _per_call(lambda: prepared(one_pose), 2000) * 1e6
    near = _noisy(truth, args.speed_near, args.seed + 3)
    sol = refine(near, position, rotation, dh, limits)
    out["ur5_refine_near_success"] = float(sol.converged.double().mean())
    out["ur5_refine_near_iterations_mean"] = float(sol.iterations.double().mean())
    out["ur5_refine_near_batched_us_per_target"] = _time(
        lambda: refine(near, position, rotation, dh, limits), args.repeats) / size * 1e6
    one = (near[:1], position[:1], rotation[:1])
    out["ur5_refine_single_us"] = _per_call(lambda: refine(*one, dh, limits), 2000) * 1e6
    arrays = tuple(x.numpy() for x in one)
    out["ur5_refine_single_numpy_us"] = _per_call(lambda: refine(*arrays, table, limits), 2000) * 1e6
    refiner = Refiner(table, limits)
    vectors = (near[0].numpy(), position[0].numpy(), rotation[0].numpy())
    out["ur5_refiner_single_us"] = _per_call(lambda: refiner(*vectors), 2000) * 1e6
    out["ur5_refine_single_torch_us"] = _per_call(lambda: refine(*one, dh, limits, backend="torch"), 50) * 1e6
    out.update(_compile_seconds())
    out["speed_settings"] = {"rows": args.speed_rows, "noise_deg": args.speed_noise, "poses": args.speed_poses,
                             "near_deg": args.speed_near, "numba_threads": _numba_threads()}
    return out


def _numba_threads() -> int:
    import numba

    return numba.get_num_threads()


def markdown_speed(r: dict[str, Any]) -> str:
    """The speed table (``docs/performance.md``)."""
    eaik1, eaik2 = r["ur5_eaik_batched_1t_us_per_pose"], r["ur5_eaik_batched_2t_us_per_pose"]
    single = r["ur5_eaik_single_us"]
    peak = r.get("gemm_fp64_gflops")
    rows = [
        ("refine, compiled, dof6 (row-iterations/s)", f"{r['refine_dof6_compiled_row_iterations_per_s'] / 1e6:.2f} M",
         f"torch path {r['refine_dof6_torch_row_iterations_per_s'] / 1e6:.3f} M "
         f"({r['refine_dof6_compiled_row_iterations_per_s'] / r['refine_dof6_torch_row_iterations_per_s']:.1f}x)"
         + (f"; {r['refine_dof6_gflops']:.2f} GFLOP/s = {r['refine_dof6_gflops'] / peak:.1%} of the fp64 product "
            f"peak ({peak:.0f} GFLOP/s)" if peak else "")),
        ("refine from a near seed, batched (us per target)", f"{r['ur5_refine_near_batched_us_per_target']:.2f}",
         f"EAIK batched {eaik1:.2f} us per pose (1 thread), {eaik2:.2f} (2 threads)"),
        ("refine, one target, tensors (us)", f"{r['ur5_refine_single_us']:.1f}",
         f"EAIK one pose {single:.2f} us ({r['ur5_refine_single_us'] / single:.1f}x); torch path "
         f"{r['ur5_refine_single_torch_us']:.0f} us"),
        ("refine, one target, NumPy + DHTable (us)", f"{r['ur5_refine_single_numpy_us']:.1f}",
         f"{r['ur5_refine_single_numpy_us'] / single:.1f}x EAIK's one pose"),
        ("Refiner, one target, NumPy (us)", f"{r['ur5_refiner_single_us']:.1f}",
         f"{r['ur5_refiner_single_us'] / single:.1f}x EAIK's one pose"),
        ("analytic, every solution, batched (us per pose)", f"{r['ur5_analytic_batched_us_per_pose']:.1f}",
         f"{r['ur5_analytic_batched_us_per_pose'] / eaik1:.1f}x EAIK batched (1 thread)"),
        ("analytic, one pose (us)", f"{r['ur5_analytic_single_us']:.0f}",
         f"{r['ur5_analytic_single_us'] / single:.0f}x EAIK's one pose"),
        ("AnalyticIK, one pose, NumPy (us)", f"{r['ur5_analytic_prepared_single_us']:.1f}",
         f"{r['ur5_analytic_prepared_single_us'] / single:.1f}x EAIK's one pose"),
        *([("AnalyticIK, one pose, its 4 x 4 transform (us)", f"{r['ur5_analytic_prepared_matrix_us']:.1f}",
            f"{r['ur5_analytic_prepared_matrix_us'] / single:.1f}x EAIK's one pose (the same transform)")]
          if "ur5_analytic_prepared_matrix_us" in r else []),
        ("auto, batched (us per pose)", f"{r['ur5_auto_batched_us_per_pose']:.1f}",
         f"{r['ur5_auto_batched_us_per_pose'] / eaik1:.1f}x EAIK batched (1 thread)"),
        ("auto, one pose (us)", f"{r['ur5_auto_single_us']:.0f}", f"{r['ur5_auto_single_us'] / single:.0f}x EAIK"),
        *([("one LM step for every row, torch.compile (row-iterations/s)",
            f"{r['lm_step_torch_compile_row_iterations_per_s'] / 1e6:.3f} M",
            f"eager {r['lm_step_eager_row_iterations_per_s'] / 1e6:.3f} M; compiling took "
            f"{r['lm_step_torch_compile_first_call_s']:.0f} s")] if "lm_step_eager_row_iterations_per_s" in r else []),
        ("first call, fresh install (s)", f"{r['compile_seconds_fresh']:.1f}",
         f"later processes: {r['compile_seconds_cached']:.2f} s (numba's cache)"),
    ]
    lines = ["| what | ours | beside it, same run |", "|---|---:|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)
