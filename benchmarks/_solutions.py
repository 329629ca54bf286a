"""Every solution of a pose, without a reference: the learned candidates against numerical and analytic IK.

Used by ``benchmarks/ik.py --solutions K ...``. Per model and split (``extrapolation``: the held-out configuration;
``validation``: its configurations), on ``--solution-targets`` poses, each method gives K attempts per pose, and
its converged attempts are merged into distinct solutions (:mod:`graphmatic_pl.ik.solutions`):

* ``learned_multi``: the model's K candidates (``LearnedIK.spread_candidates``: for the flow the K most spread of
  4 K draws), refined in one batch (``graphmatic_pl.solve(..., solutions=K)``);
* ``dls_random``: the same refinement from K random starts in the joint limits, and at 10 times the largest K;
* ``pk_pinv``: pytorch-kinematics' ``PseudoInverseIK`` from K random starts (``num_retries=K``, every retry kept,
  a problem done when none of its retries improves: ``early_stopping_no_improvement="all"``),
  built once per chain outside the timed region, run in chunks of ``--pk-chunk`` targets so that a chunk is not
  held to the slowest target of the batch, with the chain's joint limits; its converged retries are polished by
  the package's refinement (untimed) before the merge, as every method's are;
* ``analytic``: EAIK's exact solution set, where the arm decomposes (a UR5, not the paper's dof6), timed per pose.

The oracle of coverage is EAIK's set where it exists; elsewhere the union of the converged solutions of
``--oracle-starts`` random-start refinements per pose, computed once and cached under ``benchmarks/oracle/``.
Every returned solution is scored by an FK written apart from the solver (the batched D-H matrices' product and
the quaternion geodesic). Keys: ``<label>_<split>_<method>_k<K>_<figure>``, the figures ``success`` (at least one
solution within the tolerances), ``coverage`` (of the oracle's solutions, pooled over the poses),
``distinct_mean``, ``unmatched_mean`` (distinct solutions that match none of the oracle's), ``eaik_fk_ok`` (where
EAIK applies: the share of the returned solutions within the tolerances by EAIK's own forward kinematics),
``best_pos_cm_mean`` and ``best_geo_deg_mean`` (best of the K starts before refinement, by the larger error in
tolerance units), ``solves_per_s`` (poses, all solutions each, batched) and ``latency_ms_median`` (all solutions of
one pose at a time).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks._common import open_split
from graphmatic_pl.ik import LearnedIK, solve, target_frames
from graphmatic_pl.ik.refine import JointLimits, closeness
from graphmatic_pl.ik.solutions import (
    MultiSolution,
    collect,
    coverage,
    distinct,
    full_turn,
    polish,
    refine_all,
    same_configuration,
)
from graphmatic_pl.kinematics import DHTable, dh_chain, matrix_to_quat
from graphmatic_pl.kinematics.dh import dh_matrices
from graphmatic_pl.metrics.pose_errors import geodesic_error_deg

__all__ = ["bench_solutions", "markdown_solutions", "compare_models", "SOLUTION_METHODS", "FIGURES"]

SOLUTION_METHODS = ("learned_multi", "dls_random", "pk_pinv", "analytic")
FIGURES = ("success", "coverage", "distinct_mean", "best_pos_cm_mean", "best_geo_deg_mean", "solves_per_s",
           "latency_ms_median")
ORACLE_FOLDER = Path(__file__).resolve().parent / "oracle"
#: Joint agreement, radians, at which the oracle's union merges and a found solution matches an oracle's: looser
#: than the solver's 1e-3 (graphmatic_pl.ik.solutions.SAME_ATOL), because near a singular pose attempts at one
#: solution stay up to a few 1e-3 rad apart after polishing (docs/solver.md), which would split an oracle solution
#: into copies that a found one matches only one of; distinct solutions of these arms lie far further apart.
ORACLE_ATOL = 1e-2


def load_split(ckpt: Path, split: str, count: int, seed: int, root: str | None) -> dict[str, Any]:
    """``count`` samples of a split of a checkpoint's dataset, each with its own D-H rows."""
    graphs = open_split(ckpt, split, root)
    store, tables = graphs.store, graphs.chain_tables()
    pick = torch.randperm(len(store["theta"]), generator=torch.Generator().manual_seed(seed))[:count]
    rows = store["config_row"][pick]
    return {"pose": store["pose"][pick].double(), "theta": store["theta"][pick].double(),
            "dh": {k: tables[k][rows].double() for k in ("a", "d", "alpha", "theta_off")},
            "folder": Path(graphs.root), "split": split, "rows": rows}


def independent_errors(theta: torch.Tensor, dh: dict[str, torch.Tensor], pose: torch.Tensor):
    """(B, K) position (m) and geodesic (rad) errors of ``theta`` (B, K, n) on per-target rows ``dh`` (B, n): the
    product of the D-H matrices (not the solver's Jacobian code), against the quaternion of ``pose`` (B, 10)."""
    size, count, n = theta.shape
    rows = {k: v[:, None, :].expand(size, count, n) for k, v in dh.items()}
    frames = dh_matrices(theta, rows["a"], rows["d"], rows["alpha"], rows["theta_off"])
    end = frames[:, :, 0]
    for i in range(1, n):
        end = end @ frames[:, :, i]
    pos = (end[..., :3, 3] - pose[:, None, :3]).norm(dim=-1)
    quat = matrix_to_quat(end[..., :3, :3].reshape(-1, 3, 3))
    target = pose[:, None, 6:10].expand(size, count, 4).reshape(-1, 4)
    return pos, torch.deg2rad(geodesic_error_deg(quat, target)).reshape(size, count)


def verified(ms: MultiSolution, targets: dict[str, Any], pos_tol: float, rot_tol: float) -> torch.Tensor:
    """(B, K) the distinct rows that the independent FK confirms within the tolerances."""
    pos, rot = independent_errors(ms.theta, targets["dh"], targets["pose"])
    return ms.distinct & (pos <= pos_tol * (1 + 1e-6)) & (rot <= rot_tol * (1 + 1e-6))


def best_before(starts: torch.Tensor, targets: dict[str, Any], pos_tol: float, rot_tol: float) -> dict[str, float]:
    """Best of K starts (B, K, n) before refinement, by the larger error in tolerance units: mean cm and degrees."""
    pos, rot = independent_errors(starts, targets["dh"], targets["pose"])
    pick = closeness(pos, rot, pos_tol, rot_tol).argmin(-1)
    index = torch.arange(len(pick))
    return {"best_pos_cm_mean": float(pos[index, pick].mean() * 100),
            "best_geo_deg_mean": float(torch.rad2deg(rot[index, pick]).mean())}


def oracle_random(targets: dict[str, Any], limits: JointLimits, starts: int, refine_steps: int, pos_tol: float,
                  rot_tol: float, seed: int, chunk: int = 100) -> tuple[torch.Tensor, torch.Tensor]:
    """The union of the converged solutions of ``starts`` random-start refinements per pose: (B, M, n), (B, M)."""
    position, rotation = target_frames(targets["pose"])
    size, n = len(position), len(limits.lower)
    generator = torch.Generator().manual_seed(seed)
    turn = full_turn(limits)
    found = torch.zeros(size, 0, n, dtype=torch.float64)
    mask = torch.zeros(size, 0, dtype=torch.bool)
    for _ in range(0, starts, chunk):
        ms = refine_all(limits.sample(size * chunk, generator).reshape(size, chunk, n), position, rotation,
                        targets["dh"], limits, max_iterations=refine_steps, pos_tol=pos_tol, rot_tol=rot_tol)
        every = torch.cat([found, ms.theta], dim=1)
        ok = torch.cat([mask, ms.distinct], dim=1)
        keep = distinct(every, ok, torch.arange(every.shape[1], dtype=torch.float64).expand(size, -1), turn,
                        ORACLE_ATOL)
        width = int(keep.sum(-1).max())
        order = (~keep).to(torch.int8).argsort(dim=-1, stable=True)[:, :width]
        found = every.gather(1, order[:, :, None].expand(-1, -1, n))
        mask = keep.gather(1, order)
    return found, mask


def oracle_eaik(targets: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor, float] | None:
    """EAIK's exact solution sets (least-squares ones dropped), or ``None`` where an arm does not decompose, has not
    6 joints, or EAIK is not installed; with the mean seconds per pose."""
    try:
        from eaik.IK_DH import DhRobot
    except ImportError:
        return None
    position, rotation = target_frames(targets["pose"])
    dh = {k: v.numpy() for k, v in targets["dh"].items()}
    if dh["a"].shape[1] != 6:  # EAIK's 6-DOF decompositions solve the whole pose; fewer joints reach a part of it
        return None
    robots: dict[bytes, Any] = {}
    sets, seconds = [], 0.0
    for b in range(len(position)):
        key = np.stack([dh[k][b] for k in ("a", "d", "alpha", "theta_off")]).tobytes()
        if key not in robots:
            robots[key] = DhRobot(dh["alpha"][b], dh["a"][b], dh["d"][b])
            if not robots[key].hasKnownDecomposition():
                return None
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rotation[b].numpy(), position[b].numpy()
        started = time.perf_counter()
        result = robots[key].IK(pose)
        seconds += time.perf_counter() - started
        q = np.array([s for s, ls in zip(result.Q, result.is_LS) if not ls]).reshape(-1, 6)
        sets.append(q - dh["theta_off"][b])  # EAIK's angles include the D-H offsets
    width = max(1, max(len(s) for s in sets))
    theta = torch.zeros(len(sets), width, 6, dtype=torch.float64)
    mask = torch.zeros(len(sets), width, dtype=torch.bool)
    for b, s in enumerate(sets):
        theta[b, :len(s)], mask[b, :len(s)] = torch.from_numpy(s), True
    return theta, mask, seconds / len(sets)


def cached_oracle(targets: dict[str, Any], limits: JointLimits,
                  args) -> tuple[torch.Tensor, torch.Tensor, str, float | None]:
    """EAIK's sets where the arms decompose, else the cached (or computed, then cached) random-start union; with
    EAIK's mean seconds per pose (``None`` for the union)."""
    exact = oracle_eaik(targets)
    if exact is not None:
        return exact[0], exact[1], "eaik", exact[2]
    name = f"{Path(targets['folder']).name}-{targets['split']}-n{len(targets['pose'])}-seed{args.seed}-" \
           f"starts{args.oracle_starts}-atol{ORACLE_ATOL:g}.pt"
    folder = Path(args.oracle_cache) if args.oracle_cache is not None else ORACLE_FOLDER
    path = folder / name
    if path.is_file():
        saved = torch.load(path, weights_only=True)
        return saved["theta"], saved["mask"], f"random-union ({args.oracle_starts} starts, cached)", None
    started = time.perf_counter()
    theta, mask = oracle_random(targets, limits, args.oracle_starts, 100, args.pos_tol, args.rot_tol, args.seed + 1)
    folder.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(".partial")
    torch.save({"theta": theta, "mask": mask, "seconds": time.perf_counter() - started}, partial)
    partial.replace(path)
    return theta, mask, f"random-union ({args.oracle_starts} starts)", None


def pk_multi(targets: dict[str, Any], limits: JointLimits, count: int, pos_tol: float, rot_tol: float, chunk: int,
             seed: int) -> tuple[MultiSolution, float]:
    """PseudoInverseIK from ``count`` random starts per target, every retry kept; (merged solutions, seconds)."""
    import pytorch_kinematics as pk

    position, rotation = target_frames(targets["pose"])
    size, n = len(position), len(limits.lower)
    theta = torch.zeros(size, count, n, dtype=torch.float64)
    pos_err = torch.zeros(size, count, dtype=torch.float64)
    rot_err = torch.zeros(size, count, dtype=torch.float64)
    seconds = 0.0
    groups = targets["rows"].unique()
    for row in groups:
        members = (targets["rows"] == row).nonzero().squeeze(1)
        table = DHTable(**{k: v[members[0]].numpy() for k, v in targets["dh"].items()})
        chain = dh_chain(table, dtype=torch.float64)
        torch.manual_seed(seed)  # PseudoInverseIK draws its starts from the global generator
        ik = pk.PseudoInverseIK(chain, pos_tolerance=pos_tol, rot_tolerance=rot_tol, num_retries=count,
                                joint_limits=torch.stack([limits.lower, limits.upper], dim=1),
                                early_stopping_any_converged=False, early_stopping_no_improvement="all")
        for start in range(0, len(members), chunk):
            part = members[start:start + chunk]
            matrix = torch.eye(4, dtype=torch.float64).repeat(len(part), 1, 1)
            matrix[:, :3, :3], matrix[:, :3, 3] = rotation[part], position[part]
            began = time.perf_counter()
            sol = ik.solve(pk.Transform3d(matrix=matrix, dtype=torch.float64))
            seconds += time.perf_counter() - began
            theta[part], pos_err[part], rot_err[part] = sol.solutions, sol.err_pos, sol.err_rot
    from graphmatic_pl.ik.refine import IKSolution

    flat = theta.reshape(size * count, n)
    converged = (pos_err <= pos_tol) & (rot_err <= rot_tol)
    sol = IKSolution(limits.project(flat), pos_err.reshape(-1).clone(), rot_err.reshape(-1).clone(),
                     converged.reshape(-1), torch.zeros(size * count, dtype=torch.long), flat.clone())
    rows = {k: v.repeat_interleave(count, 0) for k, v in targets["dh"].items()}
    polish(sol, position.repeat_interleave(count, 0), rotation.repeat_interleave(count, 0), rows, limits, pos_tol,
           rot_tol)
    return collect(sol, size, count, limits, pos_tol, rot_tol), seconds


def eaik_fk_share(ms: MultiSolution, targets: dict[str, Any], pos_tol: float, rot_tol: float) -> float:
    """The share of the distinct solutions within the tolerances by EAIK's own forward kinematics (``fwdKin``)."""
    from eaik.IK_DH import DhRobot

    position, rotation = target_frames(targets["pose"])
    dh = {k: v.numpy() for k, v in targets["dh"].items()}
    good = total = 0
    for b in range(len(ms)):
        robot = DhRobot(dh["alpha"][b], dh["a"][b], dh["d"][b])
        for q in ms.theta[b, :int(ms.count[b])].numpy():
            pose = robot.fwdKin(q + dh["theta_off"][b])
            rot = np.arccos(np.clip((np.trace(pose[:3, :3].T @ rotation[b].numpy()) - 1) / 2, -1, 1))
            good += np.linalg.norm(pose[:3, 3] - position[b].numpy()) <= pos_tol * (1 + 1e-6) and \
                rot <= rot_tol * (1 + 1e-6)
            total += 1
    return good / max(total, 1)


def figures(ms: MultiSolution, seconds: float, targets: dict[str, Any], oracle, turn: torch.Tensor, pos_tol: float,
            rot_tol: float, starts: torch.Tensor | None) -> dict[str, float]:
    ok = verified(ms, targets, pos_tol, rot_tol)
    hit, total = coverage(ms.theta, ok, oracle[0], oracle[1], turn, ORACLE_ATOL)
    # found solutions that are none of the oracle's: within the tolerances but not an exact solution (near a
    # singularity a whole stretch of configurations is within 1 mm and 0.01 rad), or one the oracle missed
    known = same_configuration(ms.theta[:, :, None, :], oracle[0][:, None, :, :], turn, ORACLE_ATOL) \
        & oracle[1][:, None, :]
    extra = ok & ~known.any(-1)
    out = {"success": float((ok.sum(-1) > 0).double().mean()),
           "coverage": float(hit.sum() / total.sum().clamp_min(1)),
           "distinct_mean": float(ok.sum(-1).double().mean()),
           "unmatched_mean": float(extra.sum(-1).double().mean()),
           "solves_per_s": len(ms) / seconds}
    if starts is not None:
        out.update(best_before(starts, targets, pos_tol, rot_tol))
    return out


def _latency(run_one, count: int) -> float:
    for k in range(2):
        run_one(k)
    times = []
    for k in range(count):
        started = time.perf_counter()
        run_one(k)
        times.append((time.perf_counter() - started) * 1000)
    return float(np.median(times))


def bench_solutions(label: str, ckpt: Path, args) -> dict[str, Any]:
    """Every method at every K of ``args.solutions`` on each split of ``args.splits``."""
    model = LearnedIK.from_checkpoint(ckpt)
    limits = model.limits()
    turn = full_turn(limits)
    tol = {"pos_tol": args.pos_tol, "rot_tol": args.rot_tol}
    out: dict[str, Any] = {}
    for split in args.splits:
        targets = load_split(ckpt, split, args.solution_targets, args.seed, args.root)
        key = f"{label}_{split}"
        oracle = cached_oracle(targets, limits, args)
        out[f"{key}_oracle"] = {"kind": oracle[2], "solutions_mean": float(oracle[1].sum(-1).double().mean()),
                                "targets": len(targets["pose"]), "dataset": Path(targets["folder"]).name}
        position, rotation = target_frames(targets["pose"])
        pose, dh = targets["pose"], targets["dh"]

        def put(method: str, k: int, values: dict[str, float], key: str = key) -> None:
            out.update({f"{key}_{method}_k{k}_{name}": v for name, v in values.items()})

        for k in args.solutions:
            generator = torch.Generator().manual_seed(args.seed)
            draws = _draws(model, k, args)
            # the starts solve refines: the k most spread of the model's draws (LearnedIK.spread_candidates)
            starts = model.spread_candidates(pose, dh, k, draws, generator=torch.Generator().manual_seed(args.seed))
            started = time.perf_counter()
            ms = solve(model, pose, dh, solutions=k, iterations=args.refine, seed=args.seed, draws=draws, **tol)
            seconds = time.perf_counter() - started
            put("learned_multi", k, figures(ms, seconds, targets, oracle, turn, **tol, starts=starts))
            if oracle[2] == "eaik":
                put("learned_multi", k, {"eaik_fk_ok": eaik_fk_share(ms, targets, **tol)})
            def one(b: int, pose=pose, dh=dh, k=k, draws=draws) -> MultiSolution:
                return solve(model, pose[b:b + 1], {n: v[b:b + 1] for n, v in dh.items()}, solutions=k,
                             iterations=args.refine, seed=args.seed, draws=draws, **tol)

            put("learned_multi", k, {"latency_ms_median": _latency(one, args.latency_targets)})

            for count in (k, *((10 * k,) if k == args.tenfold else ())):
                starts = limits.sample(len(pose) * count, generator).reshape(len(pose), count, -1)
                started = time.perf_counter()
                ms = refine_all(starts, position, rotation, dh, limits, max_iterations=args.refine, **tol)
                seconds = time.perf_counter() - started
                put("dls_random", count, figures(ms, seconds, targets, oracle, turn, **tol, starts=starts))
                if count == k:
                    def random(b: int, starts=starts, position=position, rotation=rotation, dh=dh) -> MultiSolution:
                        return refine_all(starts[b:b + 1], position[b:b + 1], rotation[b:b + 1],
                                          {n: v[b:b + 1] for n, v in dh.items()}, limits, max_iterations=args.refine,
                                          **tol)

                    put("dls_random", count, {"latency_ms_median": _latency(random, args.latency_targets)})
            if args.pk_targets:
                sub = {**targets, "pose": pose[:args.pk_targets], "rows": targets["rows"][:args.pk_targets],
                       "dh": {n: v[:args.pk_targets] for n, v in dh.items()}}
                sub_oracle = (oracle[0][:args.pk_targets], oracle[1][:args.pk_targets])
                ms, seconds = pk_multi(sub, limits, k, chunk=args.pk_chunk, seed=args.seed, **tol)
                put("pk_pinv", k, figures(ms, seconds, sub, sub_oracle, turn, **tol, starts=None))
                singles = []  # one pose per call: PseudoInverseIK's own solve time (built outside, as above)
                for b in range(min(args.latency_targets, args.pk_targets)):
                    one = {**targets, "pose": pose[b:b + 1], "rows": targets["rows"][b:b + 1],
                           "dh": {n: v[b:b + 1] for n, v in dh.items()}}
                    singles.append(pk_multi(one, limits, k, chunk=1, seed=args.seed, **tol)[1] * 1000)
                put("pk_pinv", k, {"latency_ms_median": float(np.median(singles))})
        if oracle[3] is not None:  # EAIK's own time, taken while it gave the oracle
            out[f"{key}_analytic_solves_per_s"] = 1.0 / oracle[3]
            out[f"{key}_analytic_latency_ms_median"] = oracle[3] * 1000
    out[f"{label}_solutions_settings"] = {"family": model.family.name, "mode": model.mode,
                                          "head": model.module.hparams.get("head", "single"),
                                          "hypotheses": model.hypotheses, "refine": args.refine,
                                          "draws_per_solution": getattr(args, "draws_per_solution", None),
                                          "oracle_starts": args.oracle_starts, "pk_targets": args.pk_targets,
                                          "pk_chunk": args.pk_chunk, **tol}
    return out


def _draws(model: LearnedIK, k: int, args: argparse.Namespace) -> int | None:
    """The candidates ``solve`` draws for ``k`` solutions: ``--draws-per-solution`` times ``k`` for a sampling head
    where given, else ``None`` (solve's own rule)."""
    head = model.module.head
    per = getattr(args, "draws_per_solution", None)
    if per is None or head is None or not head.draws:
        return None
    return per * k


def markdown_solutions(result: dict[str, Any], labels, splits, ks) -> str:
    """The table of ``docs/performance.md``: one row per model, split, method and K."""
    lines = ["| model | split | method | K | success | coverage | distinct / pose (not the oracle's) "
             "| best of K before, cm / deg | solves/s | latency ms |", "|---|---|---|---|---|---|---|---|---|---|"]
    for label in labels:
        for split in splits:
            key = f"{label}_{split}"
            if f"{key}_oracle" not in result:
                continue
            oracle = result[f"{key}_oracle"]
            lines.append(f"| {label} | {split} | oracle: {oracle['kind']} | | | | {oracle['solutions_mean']:.2f} "
                         "| | | |")
            for method in SOLUTION_METHODS:
                for k in sorted({*ks, *(10 * k for k in ks)}):
                    f = f"{key}_{method}_k{k}_"
                    if f + "success" not in result:
                        continue

                    def get(name: str, spec: str, f: str = f) -> str:
                        value = result.get(f + name)
                        return "–" if value is None else format(value, spec)

                    before = (f"{get('best_pos_cm_mean', '.2f')} / {get('best_geo_deg_mean', '.1f')}"
                              if f + "best_pos_cm_mean" in result else "–")
                    lines.append(f"| {label} | {split} | `{method}` | {k} | {get('success', '.1%')} "
                                 f"| {get('coverage', '.1%')} | {get('distinct_mean', '.2f')} "
                                 f"({get('unmatched_mean', '.2f')}) | {before} "
                                 f"| {get('solves_per_s', ',.0f')} | {get('latency_ms_median', '.1f')} |")
            if f"{key}_analytic_solves_per_s" in result:
                lines.append(f"| {label} | {split} | `analytic` (EAIK) | all | 100% | 100% "
                             f"| {oracle['solutions_mean']:.2f} | – | {result[f'{key}_analytic_solves_per_s']:,.0f} "
                             f"| {result[f'{key}_analytic_latency_ms_median']:.3f} |")
    return "\n".join(lines)


def compare_models(result: dict[str, Any], labels, splits, k: int) -> str:
    """One row per model and split at K: the learned candidates against random starts at K and at 10 K."""
    lines = [f"| model | split | coverage, learned K={k} | random K={k} | random K={10 * k} | distinct / pose, learned "
             f"(oracle) | best of {k} before, cm / deg | latency ms, learned / random |",
             "|---|---|---|---|---|---|---|---|"]
    for label in labels:
        for split in splits:
            key = f"{label}_{split}"
            learned, random = f"{key}_learned_multi_k{k}_", f"{key}_dls_random_k{k}_"
            if learned + "coverage" not in result:
                continue
            tenfold = result.get(f"{key}_dls_random_k{10 * k}_coverage")
            oracle = result[f"{key}_oracle"]["solutions_mean"]
            got = {name: result[learned + name] for name in ("coverage", "distinct_mean", "best_pos_cm_mean",
                                                              "best_geo_deg_mean", "latency_ms_median")}
            lines.append(f"| {label} | {split} | {got['coverage']:.1%} | {result[random + 'coverage']:.1%} "
                         f"| {'–' if tenfold is None else format(tenfold, '.1%')} "
                         f"| {got['distinct_mean']:.2f} ({oracle:.2f}) "
                         f"| {got['best_pos_cm_mean']:.1f} / {got['best_geo_deg_mean']:.1f} "
                         f"| {got['latency_ms_median']:.1f} / {result[random + 'latency_ms_median']:.1f} |")
    return "\n".join(lines)
