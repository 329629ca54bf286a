"""What the learned seed is worth: the solver against numerical IK on the same targets, in one run.

For each model (``--models LABEL=CHECKPOINT``, e.g. ``dof6=runs/.../best.ckpt``) the targets are ``--targets``
samples of its dataset's extrapolation configuration (random collision-free joint angles, held out from
training), and every method solves all of them:

* ``learned``: the model alone (one forward pass);
* ``refined``: the model's angles refined by :func:`graphmatic_pl.ik.refine` (:func:`graphmatic_pl.solve`);
* ``dls_reference`` (RG models): the same refinement from theta_ref, the seed an RG user already has (the data's
  theta_ref is the true angles within +-10 degrees: "the current joints within 10 degrees", the tracking case);
* ``dls_reference_30``, ``dls_reference_60`` (RG models): the same refinement from the true angles with uniform
  noise of +-30 and +-60 degrees per joint, a reference further off;
* ``dls_random``: the same refinement from random starts, restarting the unconverged targets from new random
  starts until the wall time of ``refined`` is spent, each round held to what is left of it (one round at least);
* ``dls_random_999``: the same, restarting until 99.9 % of the targets are solved (at most :data:`MAX_ROUNDS`
  rounds): no model and no reference, the time it takes is the measurement;
* ``pk_pinv``: pytorch-kinematics' ``PseudoInverseIK`` with 10 random restarts per target
  (``num_retries=10, early_stopping_any_converged=True``), at its defaults otherwise (``max_iterations=50,
  lr=1.0``; its README's example has ``lr=0.2, max_iterations=30``, which solves far fewer targets: ``--pk-lr``,
  ``--pk-iterations``), on the configuration's D-H chain in float64 with the family's joint limits, built once
  outside the timed region and run in chunks of ``--pk-batch`` targets (:class:`PkSolver`);
* ``pk_pinv_reference`` (RG models): the same, each target's first retry at theta_ref.

Every method's angles are scored by one independent evaluation: the package's serial D-H product
(:func:`graphmatic_pl.kinematics.dh_frames`, not the solver's Jacobian code) and the geodesic angle between
quaternions. Success is within ``--pos-tol`` and ``--rot-tol`` (1 mm, 0.01 rad). Keys, per ``<label>`` and
``<method>``: ``_success``, ``_solves_per_s``, ``_seconds``, ``_pos_err_mm_median``, ``_pos_err_mm_p95``,
``_rot_err_rad_median``, ``_rot_err_rad_p95``, ``_iterations_mean`` and, for a single target at a time,
``_latency_ms_median`` and ``_latency_ms_p95`` (time to the first solution; ``refined``, ``dls_reference``,
``pk_pinv``). ``kinematics_*`` keys time the chain evaluation of one refinement step by its two code paths,
``gemm_fp64_gflops`` the machine's float64 product peak for the share of it that step reaches. ``<label>_learned_*``
keys weigh the forward pass against the float32 product peak, ``<label>_refinement_us_per_target`` the refinement
after it (:func:`forward_floor`).

Usage::

    python benchmarks/ik.py --models dof3=A.ckpt dof6=B.ckpt dof6_de=C.ckpt --json ik.json
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import context, open_split, set_threads, timed, write_json  # noqa: E402
from benchmarks._solutions import bench_solutions, compare_models, markdown_solutions  # noqa: E402
from graphmatic_pl.ik import LearnedIK, refine, solve, target_frames  # noqa: E402
from graphmatic_pl.ik.refine import JointLimits, closeness  # noqa: E402
from graphmatic_pl.kinematics import DHTable, dh_chain, dh_frames, matrix_to_quat  # noqa: E402
from graphmatic_pl.kinematics.jacobian import _kinematics_entrywise, _kinematics_matrices  # noqa: E402
from graphmatic_pl.metrics.pose_errors import geodesic_error_deg  # noqa: E402
from graphmatic_pl.models.kernels import keep_freed_memory  # noqa: E402

METHODS = ("learned", "refined", "dls_reference", "dls_reference_30", "dls_reference_60", "dls_random",
           "dls_random_999", "pk_pinv", "pk_pinv_reference")
#: The start noise of ``dls_reference_<deg>``: the true angles plus uniform noise of +-deg on every joint (the data's
#: theta_ref is the true angles within +-10 degrees: the current joints of a robot tracking its target).
REFERENCE_NOISE_DEG = (30, 60)
#: Rounds at most of ``dls_random_999`` (an unreachable target would restart forever).
MAX_ROUNDS = 100
#: PseudoInverseIK's settings besides its defaults (max_iterations 50, lr 1.0, lm_damping 0.1): 10 random restarts,
#: a problem done when one of them converges.
PK_SETTINGS = {"num_retries": 10, "early_stopping_any_converged": True}



def load_targets(ckpt: Path, count: int, seed: int, root: str | None) -> dict[str, Any]:
    """``count`` samples of the extrapolation configuration of a checkpoint's dataset (generated if missing)."""
    graphs = open_split(ckpt, "extrapolation", root)
    store, tables = graphs.store, graphs.chain_tables()
    pick = torch.randperm(len(store["theta"]), generator=torch.Generator().manual_seed(seed))[:count]
    table = DHTable(**{k: tables[k][0].numpy() for k in ("a", "d", "alpha", "theta_off")})
    return {"pose": store["pose"][pick].double(), "theta": store["theta"][pick].double(),
            "theta_ref": store["theta_ref"][pick].double() if "theta_ref" in store else None,
            "table": table, "dh": {k: torch.as_tensor(getattr(table, k)) for k in ("a", "d", "alpha", "theta_off")},
            "folder": str(graphs.root), "config_id": int(tables["config_ids"][0])}


def score(theta: torch.Tensor, table: DHTable, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Position (m) and geodesic rotation (rad) errors of ``theta`` by the serial D-H product, quaternions."""
    frames = dh_frames(theta.double(), table)[:, -1]
    pos_err = (frames[:, :3, 3] - pose[:, :3]).norm(dim=-1)
    rot_err = torch.deg2rad(geodesic_error_deg(matrix_to_quat(frames[:, :3, :3]), pose[:, 6:10]))
    return pos_err, rot_err


def summarize(theta: torch.Tensor, iterations: torch.Tensor | float, seconds: float, targets: dict[str, Any],
              pos_tol: float, rot_tol: float) -> dict[str, float]:
    pos_err, rot_err = score(theta, targets["table"], targets["pose"])
    pos_mm = pos_err * 1000
    count = len(theta)
    return {"success": float(((pos_err <= pos_tol) & (rot_err <= rot_tol)).double().mean()),
            "solves_per_s": count / seconds, "seconds": seconds,
            "pos_err_mm_median": float(pos_mm.median()), "pos_err_mm_p95": float(pos_mm.quantile(0.95)),
            "rot_err_rad_median": float(rot_err.median()), "rot_err_rad_p95": float(rot_err.quantile(0.95)),
            "iterations_mean": float(torch.as_tensor(iterations, dtype=torch.float64).mean())}


def dls_random(targets: dict[str, Any], limits: JointLimits, budget: float, refine_steps: int, pos_tol: float,
               rot_tol: float, seed: int, until: float | None = None) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Refinement from random starts; the unconverged restart until ``budget`` seconds are spent: each round is held
    to what is left of it (``refine``'s ``time_limit``), so the method takes the time it claims, one round at least
    begun. With ``until`` (a share, 0.999) and ``budget=inf``: restarts until that share of the targets converged
    (the time it takes is the measurement)."""
    generator = torch.Generator().manual_seed(seed)
    position, rotation = target_frames(targets["pose"])
    size = len(position)
    theta = torch.zeros(size, len(limits.lower), dtype=torch.float64)
    iterations = torch.zeros(size, dtype=torch.long)
    best = torch.full((size,), math.inf, dtype=torch.float64)
    todo = torch.arange(size)
    started, rounds = time.perf_counter(), 0
    while len(todo) and (rounds == 0 or time.perf_counter() - started < budget):
        if until is not None and (len(todo) <= (1 - until) * size or rounds >= MAX_ROUNDS):
            break
        left = max(budget - (time.perf_counter() - started), 1e-6) if math.isfinite(budget) else None
        sol = refine(limits.sample(len(todo), generator), position[todo], rotation[todo], targets["dh"], limits,
                     max_iterations=refine_steps, pos_tol=pos_tol, rot_tol=rot_tol, time_limit=left)
        rounds += 1
        iterations[todo] += sol.iterations
        # keep the closest attempt of a target that never converges (errors in tolerance units)
        distance = closeness(sol.pos_err, sol.rot_err, pos_tol, rot_tol)
        better = distance < best[todo]
        theta[todo[better]] = sol.theta[better]
        best[todo[better]] = distance[better]
        todo = todo[~sol.converged]
    return theta, iterations, rounds


class PkSolver:
    """pytorch-kinematics' ``PseudoInverseIK`` on one arm, built once (outside any timing): its chain with the
    joint limits, the solver with them, ``num_retries`` starts per target (each target its own: pk shares one set
    of starts among all the problems of a ``solve`` unless given them per problem), solved in chunks so that a
    chunk waits only for its own slowest target.

    Per target it returns the first converged retry where one converged, else the retry closest to the target
    (errors in tolerance units): that pick is the benchmark's, not pk's, and it is why pk's converged answers
    stop at its tolerances (1 mm, 0.01 rad) rather than below them.
    """

    def __init__(self, table: DHTable, limits: JointLimits, pos_tol: float, rot_tol: float, lr: float = 1.0,
                 max_iterations: int = 50, chunk: int = 100, seed: int = 0) -> None:
        import pytorch_kinematics as pk

        self.pk, self.limits, self.chunk = pk, limits, chunk
        self.pos_tol, self.rot_tol = pos_tol, rot_tol
        self.retries = PK_SETTINGS["num_retries"]
        chain = dh_chain(table, dtype=torch.float64, limits=(limits.lower, limits.upper))
        self.ik = pk.PseudoInverseIK(chain, pos_tolerance=pos_tol, rot_tolerance=rot_tol,
                                     joint_limits=torch.stack([limits.lower, limits.upper], dim=1), lr=lr,
                                     max_iterations=max_iterations, **PK_SETTINGS)
        self.generator = torch.Generator().manual_seed(seed)

    def solve(self, pose: torch.Tensor, reference: torch.Tensor | None = None) -> tuple[torch.Tensor, float]:
        """Angles per target (B, n) and the mean iterations; with ``reference`` (B, n), each target's first retry
        starts there (an RG user's theta_ref), the others at random."""
        position, rotation = target_frames(pose)
        size, n = len(position), len(self.limits.lower)
        theta = torch.empty(size, n, dtype=torch.float64)
        iterations = []
        for start in range(0, size, self.chunk):
            part = slice(start, min(start + self.chunk, size))
            count = part.stop - part.start
            starts = self.limits.sample(count * self.retries, self.generator).reshape(count, self.retries, n)
            if reference is not None:
                starts[:, 0] = reference[part]
            self.ik.initial_config = starts.reshape(count * self.retries, n)
            matrix = torch.eye(4, dtype=torch.float64).repeat(count, 1, 1)
            matrix[:, :3, :3], matrix[:, :3, 3] = rotation[part], position[part]
            sol = self.ik.solve(self.pk.Transform3d(matrix=matrix, dtype=torch.float64))
            distance = closeness(sol.err_pos, sol.err_rot, self.pos_tol, self.rot_tol)
            distance = torch.where(sol.converged, distance - 1e9, distance)  # a converged retry first
            theta[part] = sol.solutions[torch.arange(count), distance.argmin(dim=1)]
            iterations.append(float(sol.iterations) * count)
        return theta, sum(iterations) / max(size, 1)


def latency(run_one: Callable[[int], Any], count: int) -> dict[str, float]:
    """Median and 95th percentile of the time to solve one target, over ``count`` targets (after 3 warm-ups)."""
    for k in range(3):
        run_one(k)
    times = []
    for k in range(count):
        started = time.perf_counter()
        run_one(k)
        times.append((time.perf_counter() - started) * 1000)
    return {"latency_ms_median": float(np.median(times)), "latency_ms_p95": float(np.quantile(times, 0.95))}


def bench_model(label: str, ckpt: Path, args: argparse.Namespace) -> dict[str, Any]:
    model = LearnedIK.from_checkpoint(ckpt)
    targets = load_targets(ckpt, args.targets, args.seed, args.root)
    limits = model.limits()
    position, rotation = target_frames(targets["pose"])
    tol = {"pos_tol": args.pos_tol, "rot_tol": args.rot_tol}
    reference = targets["theta_ref"] if model.mode == "rg" else None
    dh = targets["dh"]
    out: dict[str, Any] = {}

    def put(method: str, values: dict[str, float]) -> None:
        out.update({f"{label}_{method}_{k}": v for k, v in values.items()})

    seed, seconds = timed(lambda: model.predict(targets["pose"], dh, reference), args.repeats)
    put("learned", summarize(limits.project(seed), 0.0, seconds, targets, **tol))
    sol, refined_seconds = timed(lambda: solve(model, targets["pose"], dh, reference, iterations=args.refine, **tol),
                                 args.repeats)
    put("refined", summarize(sol.theta, sol.iterations, refined_seconds, targets, **tol))
    if reference is not None:
        sol, seconds = timed(lambda: refine(reference, position, rotation, dh, limits, max_iterations=args.refine,
                                            **tol), args.repeats)
        put("dls_reference", summarize(sol.theta, sol.iterations, seconds, targets, **tol))
        noise = torch.rand(targets["theta"].shape, generator=torch.Generator().manual_seed(args.seed),
                           dtype=torch.float64) * 2 - 1
        for degrees in REFERENCE_NOISE_DEG:
            start = targets["theta"] + torch.deg2rad(torch.tensor(float(degrees))) * noise
            sol, seconds = timed(lambda start=start: refine(start, position, rotation, dh, limits,
                                                            max_iterations=args.refine, **tol), args.repeats)
            put(f"dls_reference_{degrees}", summarize(sol.theta, sol.iterations, seconds, targets, **tol))
    (theta, iterations, rounds), seconds = timed(
        lambda: dls_random(targets, limits, refined_seconds, args.refine, seed=args.seed, **tol), args.repeats)
    put("dls_random", {**summarize(theta, iterations, seconds, targets, **tol), "rounds": rounds})
    # no reference, no model: random restarts until 99.9 % of the targets are solved (the no-reference bar)
    (theta, iterations, rounds), seconds = timed(
        lambda: dls_random(targets, limits, math.inf, args.refine, seed=args.seed, until=0.999, **tol), args.repeats)
    put("dls_random_999", {**summarize(theta, iterations, seconds, targets, **tol), "rounds": rounds})
    pk = {"lr": args.pk_lr, "max_iterations": args.pk_iterations}
    solver = PkSolver(targets["table"], limits, chunk=args.pk_batch, seed=args.seed, **tol, **pk)
    (theta, pk_iterations), seconds = timed(lambda: solver.solve(targets["pose"]), args.pk_repeats)
    put("pk_pinv", summarize(theta, pk_iterations, seconds, targets, **tol))
    if reference is not None:
        (theta, pk_iterations), seconds = timed(lambda: solver.solve(targets["pose"], reference), args.pk_repeats)
        put("pk_pinv_reference", summarize(theta, pk_iterations, seconds, targets, **tol))
    # where the time of `refined` goes: the forward pass (the `learned` row) against the refinement after it
    out[f"{label}_refined_forward_share"] = out[f"{label}_learned_seconds"] / refined_seconds
    # the refinement `refined` runs after the forward pass, on its own: from the learned seed
    _, refine_seconds = timed(lambda: refine(seed, position, rotation, dh, limits, max_iterations=args.refine, **tol),
                              args.repeats)
    out.update({f"{label}_{k}": v for k, v in forward_floor(model, targets, reference, refine_seconds,
                                                            repeats=args.repeats).items()})

    if args.latency > 0:
        pose, ref = targets["pose"], reference
        put("refined", latency(lambda k: solve(model, pose[k:k + 1], dh, None if ref is None else ref[k:k + 1],
                                               iterations=args.refine, **tol), args.latency))
        put("learned", latency(lambda k: model.predict(pose[k:k + 1], dh, None if ref is None else ref[k:k + 1]),
                               args.latency))
        if ref is not None:
            put("dls_reference", latency(lambda k: refine(ref[k:k + 1], position[k:k + 1], rotation[k:k + 1], dh,
                                                          limits, max_iterations=args.refine, **tol), args.latency))
        one = PkSolver(targets["table"], limits, chunk=1, seed=args.seed, **tol, **pk)
        put("pk_pinv", latency(lambda k: one.solve(pose[k:k + 1]), max(1, args.latency // 5)))
    out[f"{label}_settings"] = {"checkpoint": _tail(ckpt), "family": model.family.name, "mode": model.mode,
                                "targets": len(targets["pose"]), "dataset": Path(targets["folder"]).name,
                                "extrapolation_config_id": targets["config_id"], "refine": args.refine,
                                "pk_pinv": {**PK_SETTINGS, **pk},
                                "message_precision": "bf16" if model.module.conv.message_dtype == torch.bfloat16
                                else "32", **tol}
    return out


def _tail(path: Path, parts: int = 4) -> str:
    """The last ``parts`` parts of a path (``<run>/version_k/checkpoints/<file>``): what names a run, without the
    machine's folders above it."""
    return "/".join(Path(path).parts[-parts:])


def kinematics_rates(sizes: Sequence[int], dof: int = 6, repeats: int = 20) -> dict[str, float]:
    """Microseconds per call and per row of one chain evaluation (pose and Jacobian), by both code paths."""
    out = {}
    generator = torch.Generator().manual_seed(0)
    dh = {k: torch.rand(dof, dtype=torch.float64, generator=generator) for k in ("a", "d", "alpha", "theta_off")}
    for size in sizes:
        theta = torch.rand(size, dof, dtype=torch.float64, generator=generator)
        for name, fn in (("matrices", _kinematics_matrices), ("entrywise", _kinematics_entrywise)):
            calls = max(3, repeats * 1000 // max(size, 1000))
            _, seconds = timed(lambda fn=fn, theta=theta, calls=calls: [fn(theta, **dh) for _ in range(calls)], 3)
            out[f"kinematics_{name}_us_per_call_{size}"] = seconds / calls * 1e6
    return out


def gemm_gflops(dtype: torch.dtype = torch.float64, size: int = 2048) -> float:
    """The machine's product peak: GFLOP/s of one ``size`` x ``size`` matrix product in ``dtype`` (median of 5;
    keyed ``gemm_fp64_gflops`` and ``<label>_gemm_fp32_2048_gflops`` here; ``benchmarks/train.py``'s
    ``gemm_fp32_gflops`` is the best of three sizes, a longer measurement the training benchmark can afford)."""
    a = torch.rand(size, size, dtype=dtype)
    b = torch.rand(size, size, dtype=dtype)
    _, seconds = timed(lambda: a @ b, 5)
    return 2 * size**3 / seconds / 1e9


def forward_floor(model: LearnedIK, targets: dict[str, Any], reference: torch.Tensor | None, refine_seconds: float,
                  rows: int = 1000, repeats: int = 7) -> dict[str, float]:
    """The forward pass's products against the machine's: its matrix-product FLOPs per target (counted by
    ``torch.utils.flop_counter`` on ``rows`` targets: what ATen's mm/addmm/bmm/conv ran, whatever path the layer
    took); its time on every target as inference runs it (the MLPs over blocks of rows on the CPU) and with the MLPs
    over whole tensors (``learned_unblocked_us_per_target``: ``chunk_rows`` off) and with phi_e's first layer split
    per node (``learned_split_first_us_per_target``: ``first_layer = "split"``, the layer's default before a later
    session of issue 21), each warmed up, then the three in turn ``repeats`` times (medians: the first calls of a
    process pay its heap's growth, whichever runs first); the rate of the first and its share of the float32
    product peak (measured here); the time a target's products would take at that peak (the floor no implementation
    of this model goes below); and the refinement's time per target (``refine_seconds``: the refinement from the
    learned seed, timed on its own)."""
    from torch.utils.flop_counter import FlopCounterMode

    count = min(rows, len(targets["pose"]))
    ref = None if reference is None else reference[:count]
    with FlopCounterMode(display=False) as counter:
        model.predict(targets["pose"][:count], targets["dh"], ref)
    flops = counter.get_total_flops() / count
    convs = [c for c in model.module.modules() if hasattr(c, "chunk_rows")]
    kept = [(c.chunk_rows, c.first_layer) for c in convs]

    def forward(setting: str) -> float:
        for c, (rows_kept, first_kept) in zip(convs, kept):
            c.chunk_rows = None if setting == "whole" else rows_kept
            c.first_layer = "split" if setting == "split" else first_kept
        started = time.perf_counter()
        model.predict(targets["pose"], targets["dh"], reference)
        return time.perf_counter() - started

    settings = ("blocks", "whole", "split")
    times: dict[str, list[float]] = {s: [] for s in settings}
    try:
        for setting in settings:
            forward(setting)
        for _ in range(max(1, repeats)):
            for setting in settings:
                times[setting].append(forward(setting))
    finally:
        for c, (rows_kept, first_kept) in zip(convs, kept):
            c.chunk_rows, c.first_layer = rows_kept, first_kept
    size = len(targets["pose"])
    blocked, whole, split = (float(np.median(times[s])) for s in settings)
    peak = gemm_gflops(torch.float32)
    rate = flops * size / blocked / 1e9
    return {"learned_flops_per_target": flops, "learned_gflops": rate, "gemm_fp32_2048_gflops": peak,
            "learned_peak_share": rate / peak, "learned_floor_us_per_target": flops / (peak * 1e9) * 1e6,
            "learned_us_per_target": blocked / size * 1e6, "learned_unblocked_us_per_target": whole / size * 1e6,
            "learned_split_first_us_per_target": split / size * 1e6,
            "refinement_us_per_target": refine_seconds / size * 1e6}


#: Floating-point operations of one entrywise chain evaluation per row and joint: 36 for the rotation product,
#: 12 for the origin, 12 for the lever and cross product, 2 for sin and cos (counted as one each).
KINEMATICS_FLOPS_PER_JOINT = 62


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--table", nargs="+", type=Path, default=None, metavar="JSON",
                        help="only print the every-solution table of these results (merged), at --solutions K")
    parser.add_argument("--compare", type=int, default=None, metavar="K",
                        help="with --table: one row per model and split at this K, learned against random starts")
    parser.add_argument("--models", nargs="+", default=None, metavar="LABEL=CHECKPOINT",
                        help="the models; LABEL prefixes their keys (dof6, dof6_de, ...)")
    parser.add_argument("--targets", type=int, default=10_000, help="targets per model")
    parser.add_argument("--refine", type=int, default=30, help="refinement iterations at most per round")
    parser.add_argument("--pos-tol", type=float, default=1e-3, help="success: position error within, metres")
    parser.add_argument("--rot-tol", type=float, default=1e-2, help="success: rotation error within, radians")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each batched method (median time)")
    parser.add_argument("--pk-repeats", type=int, default=1, help="runs of pk_pinv (the slowest)")
    parser.add_argument("--pk-lr", type=float, default=1.0, help="PseudoInverseIK's lr (its README's example: 0.2)")
    parser.add_argument("--pk-iterations", type=int, default=50,
                        help="PseudoInverseIK's max_iterations (its README's example: 30)")
    parser.add_argument("--pk-batch", type=int, default=100, help="targets per PseudoInverseIK solve (chunks)")
    parser.add_argument("--latency", type=int, default=200, help="single targets timed per method (0: none)")
    parser.add_argument("--kinematics-sizes", type=int, nargs="*", default=[1, 16, 64, 256, 1024, 10_000],
                        help="batch sizes of the chain-evaluation timing (none: skip it)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the target draw and the random starts")
    parser.add_argument("--root", default=None, help="data root (default: the checkpoint's)")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    speed = parser.add_argument_group("speed beside analytic IK (benchmarks/_speed.py; no model needed)")
    speed.add_argument("--speed", action="store_true", help="time the compiled refinement, the torch one, EAIK, "
                       "analytic and auto on dof6 and UR5 arms (instead of --models)")
    speed.add_argument("--speed-rows", type=int, default=10_000, help="dof6 targets of the throughput")
    speed.add_argument("--speed-noise", type=float, default=20.0, help="their starts: truth +- this many degrees")
    speed.add_argument("--speed-poses", type=int, default=2000, help="UR5 poses")
    speed.add_argument("--speed-near", type=float, default=5.0, help="the near seed: truth +- this many degrees")
    speed.add_argument("--speed-torch-compile", action="store_true",
                       help="also time one LM step of the torch path eager and by torch.compile (compiles: minutes)")
    every = parser.add_argument_group("every solution of a pose (benchmarks/_solutions.py)")
    every.add_argument("--solutions", type=int, nargs="*", default=None, metavar="K",
                       help="benchmark every solution of a pose at these K (for example 8 16 32 64) instead of one "
                            "answer per target")
    every.add_argument("--splits", nargs="+", default=["extrapolation", "validation"],
                       choices=["extrapolation", "validation"], help="the splits the poses are drawn from")
    every.add_argument("--solution-targets", type=int, default=500, help="poses per split")
    every.add_argument("--oracle-starts", type=int, default=1000,
                       help="random-start refinements per pose of the oracle where EAIK does not apply")
    every.add_argument("--oracle-cache", default=None, help="folder of the cached oracles (default: benchmarks/oracle)")
    every.add_argument("--tenfold", type=int, default=32, help="the K at which dls_random also runs 10 K starts")
    every.add_argument("--pk-targets", type=int, default=50, help="poses pk_pinv solves (the slowest; 0: none)")
    every.add_argument("--pk-chunk", type=int, default=25, help="poses per PseudoInverseIK call")
    every.add_argument("--latency-targets", type=int, default=30, help="single poses timed per method and K")
    every.add_argument("--draws-per-solution", type=int, default=None, metavar="M",
                       help="candidates a sampling head draws per refined one, M x K (default: solve's, "
                            "graphmatic_pl.ik.solver.DRAWS_PER_SOLUTION)")
    return parser


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.draws_per_solution is not None and args.draws_per_solution < 1:
        parser.error(f"--draws-per-solution {args.draws_per_solution}: expected a number >= 1 of candidates drawn "
                     "per refined one")
    if args.table:
        import json

        merged: dict[str, Any] = {}
        for path in args.table:
            merged.update(json.loads(path.read_text()))
        labels = sorted({k[:-len("_solutions_settings")] for k in merged if k.endswith("_solutions_settings")})
        table = (compare_models(merged, labels, args.splits, args.compare) if args.compare
                 else markdown_solutions(merged, labels, args.splits, args.solutions or [8, 16, 32, 64]))
        print(table)
        return {"table": table}
    if args.threads is not None:
        set_threads(args.threads)
    # as `fit` and `solve` do: the forward passes allocate the same large activations on every call, and a freed
    # block returned to the system is page-faulted in again on the next (the first of several timings paid it)
    keep_freed_memory()
    if args.speed:
        from benchmarks._speed import bench_speed, markdown_speed

        result = {"context": context(), "command": " ".join(["python", "benchmarks/ik.py",
                                                               *(argv if argv is not None else sys.argv[1:])]),
                  "gemm_fp64_gflops": gemm_gflops(), **bench_speed(args)}
        table = markdown_speed(result)
        print(table)
        result["table"] = table
        if args.json is not None:
            write_json(args.json, result)
        return result
    if not args.models:
        parser.error("--models LABEL=CHECKPOINT ... is required (or --table JSON ..., or --speed)")
    models = {}
    for spec in args.models:
        label, sep, path = spec.partition("=")
        if not sep or not label or not Path(path).is_file():
            raise SystemExit(f"--models {spec}: expected LABEL=CHECKPOINT with an existing checkpoint file")
        models[label] = Path(path)
    given = list(argv if argv is not None else sys.argv[1:])
    shown = [f"{a.partition('=')[0]}={_tail(Path(a.partition('=')[2]))}" if a in args.models else a for a in given]
    result: dict[str, Any] = {"context": context(), "command": " ".join(["python", "benchmarks/ik.py", *shown])}
    if args.kinematics_sizes:
        result.update(kinematics_rates(args.kinematics_sizes))
        result["gemm_fp64_gflops"] = gemm_gflops()
        largest = max(args.kinematics_sizes)
        best = min(result[f"kinematics_{p}_us_per_call_{largest}"] for p in ("matrices", "entrywise"))
        gflops = KINEMATICS_FLOPS_PER_JOINT * 6 * largest / (best * 1e-6) / 1e9
        result["kinematics_gflops"] = gflops
        result["kinematics_peak_share"] = gflops / result["gemm_fp64_gflops"]
    if args.solutions:
        for label, ckpt in models.items():
            result.update(bench_solutions(label, ckpt, args))
        print(markdown_solutions(result, list(models), args.splits, args.solutions))
        if args.json is not None:
            write_json(args.json, result)
        return result
    for label, ckpt in models.items():
        result.update(bench_model(label, ckpt, args))
    _print(result, models)
    if args.json is not None:
        write_json(args.json, result)
    return result


def markdown(result: dict[str, Any], labels: Sequence[str]) -> str:
    """The results as the Markdown table of ``docs/performance.md``."""
    lines = ["| model | method | success | solves/s | pos. error mm, median / p95 | rot. error rad, median / p95 "
             "| iterations, mean | latency ms, median / p95 |", "|---|---|---|---|---|---|---|---|"]
    for label in labels:
        settings = result[f"{label}_settings"]
        name = f"{label} ({settings['mode'].upper()})"
        for method in METHODS:
            key = f"{label}_{method}"
            if f"{key}_success" not in result:
                continue
            latency = (f"{result[f'{key}_latency_ms_median']:.2f} / {result[f'{key}_latency_ms_p95']:.2f}"
                       if f"{key}_latency_ms_median" in result else "")
            lines.append(f"| {name} | `{method}` | {result[f'{key}_success']:.2%} "
                         f"| {result[f'{key}_solves_per_s']:,.0f} "
                         f"| {result[f'{key}_pos_err_mm_median']:.3g} / {result[f'{key}_pos_err_mm_p95']:.3g} "
                         f"| {result[f'{key}_rot_err_rad_median']:.2g} / {result[f'{key}_rot_err_rad_p95']:.2g} "
                         f"| {result[f'{key}_iterations_mean']:.2f} | {latency} |")
    return "\n".join(lines)


def _unblocked(result: dict[str, Any], label: str) -> str:
    key, split = f"{label}_learned_unblocked_us_per_target", f"{label}_learned_split_first_us_per_target"
    text = f"; over whole tensors instead of blocks of rows {result[key]:.2f} us per target" if key in result else ""
    if split in result:
        text += f"; with phi_e's first layer split per node {result[split]:.2f} us per target"
    return text


def _print(result: dict[str, Any], models: dict[str, Path]) -> None:
    print(markdown(result, list(models)))
    for label in models:
        r = {k: result[f"{label}_{k}"] for k in ("learned_flops_per_target", "learned_gflops", "gemm_fp32_2048_gflops",
                                                  "learned_peak_share", "learned_floor_us_per_target",
                                                  "learned_us_per_target", "refinement_us_per_target")}
        print(f"{label}: forward pass {r['learned_flops_per_target'] / 1e3:,.1f} kFLOP of products per target, "
              f"{r['learned_us_per_target']:.2f} us per target at {r['learned_gflops']:.1f} GFLOP/s = "
              f"{r['learned_peak_share']:.1%} of the float32 product peak ({r['gemm_fp32_2048_gflops']:.0f} GFLOP/s), "
              f"{r['learned_floor_us_per_target']:.2f} us at that peak; the refinement after it "
              f"{r['refinement_us_per_target']:.2f} us per target" + _unblocked(result, label))
    if "kinematics_gflops" in result:
        print(f"chain evaluation (pose + Jacobian, 6 joints): {result['kinematics_gflops']:.2f} GFLOP/s, "
              f"{result['kinematics_peak_share']:.1%} of the float64 product peak "
              f"({result['gemm_fp64_gflops']:.1f} GFLOP/s)")


if __name__ == "__main__":
    main()
