"""``python -m graphmatic_pl solve``: joint angles for a Parquet file of target poses (:mod:`graphmatic_pl.ik`).

``--ckpt_path`` is a checkpoint file or a fit's run folder (its best checkpoint); left out, the best checkpoint
of the most recent fit under ``--runs`` (``runs/``), as ``test`` finds it. The input's columns are those of
:mod:`graphmatic_pl.ik.table`; the output is written only when every row is solved, and never into the part of a
fit's folder that holds what the fit wrote (:func:`graphmatic_pl.run_folder.fit_owning`).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from pathlib import Path

from graphmatic_pl.cli._parser import OneLineParser
from graphmatic_pl.errors import UserInputError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="python -m graphmatic_pl solve",
        description="Solve IK for a Parquet file of target poses: the model's angles, refined by batched damped "
                    "least squares until both tolerances hold.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--ckpt_path", "--ckpt-path", dest="ckpt_path", default=None,
                        help="a checkpoint, or a fit's run folder (its best checkpoint); default: the best checkpoint "
                             "of the most recent fit under --runs")
    parser.add_argument("--input", required=True, type=Path,
                        help="Parquet file: a_i, d_i, alpha_i, theta_off_i, x, y, z, roll, pitch, yaw or qw, qx, qy, "
                             "qz, and theta_ref_i for an RG model")
    parser.add_argument("--output", required=True, type=Path, help="Parquet file to write")
    parser.add_argument("--iterations", "--refine", dest="iterations", type=int, default=30,
                        help="refinement iterations at most per attempt (0: the model alone; --refine is its old "
                             "name); an RG model's targets the learned seed misses are refined from theta_ref too")
    parser.add_argument("--restarts", type=int, default=0, help="refinements from random starts for the targets the "
                        "learned seed does not solve")
    parser.add_argument("--solutions", type=int, default=None, metavar="K",
                        help="every solution of each target from K learned candidates: the output is long, one row "
                             "per distinct solution (target, solution, theta_i, pos_err_mm, rot_err_rad, converged); "
                             "default: one answer per target")
    parser.add_argument("--draws", type=int, default=None, metavar="M",
                        help="with --solutions K, the candidates drawn per target, of which the K farthest apart in "
                             "joint space are refined (default: 4 K for a flow model, K otherwise)")
    parser.add_argument("--near-columns", "--near_columns", dest="near_columns", action="store_true",
                        help="read each target's current joints from its columns near_1 .. near_n (radians): "
                             "every answer's multi-turn joints (a range of more than a turn, as a UR's +-2 pi) take "
                             "the turn nearest them and, with --solutions or --method analytic, each target's "
                             "solutions are ordered by joint distance to them instead of by error")
    parser.add_argument("--plot", type=Path, default=None, metavar="PNG",
                        help="with --solutions, draw the arm in each distinct solution of one target (--plot-target) "
                             "in 3-D, to this PNG file")
    parser.add_argument("--plot-target", "--plot_target", dest="plot_target", type=int, default=0,
                        help="the input row --plot draws")
    parser.add_argument("--method", choices=("learned", "analytic", "auto"), default="learned",
                        help="learned: the model's seed, refined; analytic: every exact solution by EAIK (the "
                             "'analytic' extra; no checkpoint needed; the long output of --solutions) on arms it "
                             "decomposes (UR5, UR10, PUMA 560, IRB 120); auto: analytic where EAIK decomposes every "
                             "arm of the input, else learned")
    parser.add_argument("--family", default=None, metavar="NAME|YAML",
                        help="the arms' family where no checkpoint gives it (--method analytic): its joint limits "
                             "and, with --frame robot, its base and tool; default: the checkpoint's, else a full "
                             "periodic turn per joint")
    parser.add_argument("--check-collision", "--check_collision", dest="check_collision", nargs="?",
                        const="flag", choices=("flag", "drop"), default=None,
                        help="check every answer for self-collision and for links below the ground, by the family's "
                             "collision model (the robot's own shapes where it has them): flag adds the column "
                             "collision (free, ground, self); drop leaves the colliding rows out")
    parser.add_argument("--pos-tol", type=float, default=1e-3, help="position tolerance, metres")
    parser.add_argument("--rot-tol", type=float, default=1e-2, help="rotation tolerance (geodesic), radians")
    parser.add_argument("--batch-size", type=int, default=10_000, help="targets solved at once")
    parser.add_argument("--device", default="cpu", help="where the model and the refinement run: cpu, cuda, cuda:1")
    parser.add_argument("--frame", choices=("chain", "robot"), default="chain",
                        help="the targets' frames: chain (a dataset file's: D-H frame n in frame 0) or robot (the "
                             "family's tool in its base frame, a URDF's tip in its base link; the errors are then "
                             "the tool's)")
    parser.add_argument("--runs", type=Path, default=Path("runs"), help="where to look for the most recent fit")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and summary")
    return parser


def _checkpoint(given: str | None, runs: Path) -> Path:
    """The checkpoint to use: the file given, a run folder's best, or the most recent fit's best."""
    from graphmatic_pl.run_folder import best_checkpoint, checkpoints, most_recent_fit, why_most_recent

    if given is not None:
        path = Path(given)
        if path.is_dir():
            if not checkpoints(path):
                raise UserInputError(f"--ckpt_path '{given}': a folder without checkpoints/*.ckpt")
            return best_checkpoint(path)
        if not path.is_file():
            raise UserInputError(f"--ckpt_path '{given}' does not exist")
        return path
    folders = {c.parent for c in runs.rglob("checkpoints") if c.is_dir()} if runs.is_dir() else set()
    run = most_recent_fit(sorted(folders))
    if run is None:
        raise UserInputError(f"solve: no --ckpt_path and no checkpoint under '{runs}' (looked for "
                             f"{runs}/**/checkpoints/*.ckpt); run 'fit' first or pass --ckpt_path")
    ckpt = best_checkpoint(run)
    print(f"solve: using checkpoint {ckpt} ({why_most_recent(run)})", flush=True)
    return ckpt


def _read(path: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.is_file():
        raise UserInputError(f"--input '{path}' does not exist")
    try:
        return pq.read_table(path)
    except (pa.ArrowException, OSError) as err:
        raise UserInputError(f"--input '{path}' is not a readable Parquet file ({' '.join(str(err).split())})") \
            from None


def main(argv: Sequence[str]) -> int:
    """Run ``solve``; ``argv`` is the command line from the subcommand on (``["solve", "--input", ...]``)."""
    parser = _parser()
    args = parser.parse_args(list(argv[1:]))
    if args.iterations < 0 or args.restarts < 0 or args.batch_size < 1:
        parser.error("--iterations and --restarts must be >= 0 and --batch-size >= 1")
    if not (args.pos_tol > 0 and args.rot_tol > 0 and math.isfinite(args.pos_tol) and math.isfinite(args.rot_tol)):
        parser.error("--pos-tol and --rot-tol must be finite numbers > 0")
    if args.solutions is not None and args.solutions < 1:
        parser.error(f"--solutions {args.solutions}: expected a number of candidates per target >= 1")
    if args.draws is not None and (args.solutions is None or args.draws < args.solutions):
        parser.error(f"--draws {args.draws}: expected --solutions K too and at least K draws")
    if args.plot is not None and args.solutions is None and args.method == "learned":
        parser.error("--plot draws the solutions of --solutions K (or --method analytic): pass "
                     "--solutions too")
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        parser.error(f"--plot '{args.plot}': expected a .png file")
    if args.plot is not None and not args.plot.parent.is_dir():
        raise UserInputError(f"--plot '{args.plot}': folder '{args.plot.parent}' does not exist")
    from graphmatic_pl.models.kernels import keep_freed_memory

    # every batch allocates the same large activations: kept in the heap, they are not page-faulted in again (the
    # forward pass of 10,000 dof6 targets 40-42 ms against 56-59 on one core; docs/performance.md)
    keep_freed_memory()
    if args.output.resolve() == args.input.resolve():
        raise UserInputError(f"--output '{args.output}' is the input file; name another")
    if not args.output.parent.is_dir():
        raise UserInputError(f"--output '{args.output}': folder '{args.output.parent}' does not exist")
    from graphmatic_pl.run_folder import EVALUATIONS, fit_owning

    owner = fit_owning(args.output)
    if owner is not None:  # what a fit wrote is the fit's alone (graphmatic_pl.run_folder)
        raise UserInputError(f"--output '{args.output}' is in the folder of the fit '{owner}', which holds only what "
                             f"the fit wrote; name a file outside it (or under its {EVALUATIONS}/)")
    import torch

    try:
        device = torch.device(args.device)
    except RuntimeError:
        raise UserInputError(f"--device '{args.device}': expected cpu, cuda or cuda:K") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UserInputError(f"--device '{args.device}': no CUDA device is available")
    from tqdm import tqdm

    from graphmatic_pl.data.storage import write_parquet
    from graphmatic_pl.ik.solver import LearnedIK
    from graphmatic_pl.ik.table import check_table, solve_table, table_dof, table_method
    from graphmatic_pl.kinematics.family import load_family

    source = f"--input '{args.input}'"
    table = _read(args.input)
    family = None if args.family is None else load_family(args.family)
    model = None
    if args.ckpt_path is not None or args.method == "learned":
        model = LearnedIK.from_checkpoint(_checkpoint(args.ckpt_path, args.runs), map_location=device)
        family = model.family if family is None else family
    dof = family.dof if family is not None else table_dof(table)
    method, why = table_method(args.method, table, dof, source, family)
    if method == "learned" and model is None:  # auto, on arms EAIK does not decompose
        if args.ckpt_path is None and not (args.runs.is_dir() and any(args.runs.rglob("*.ckpt"))):
            raise UserInputError(f"--method auto: the learned solver is needed ({why}), and there is no checkpoint: "
                                 "pass --ckpt_path or run 'fit' first")
        model = LearnedIK.from_checkpoint(_checkpoint(args.ckpt_path, args.runs), map_location=device)
        family = model.family if family is None else family
    if args.method == "auto" and not args.quiet:
        print(f"solve: --method auto took {method} ({why})", flush=True)
    if model is not None and model.family is not family and family.dof != model.dof:
        raise UserInputError(f"--family '{args.family}' has {family.dof} joints; the checkpoint's family "
                             f"'{model.family.name}' has {model.dof}")
    if args.check_collision is not None and family is None:
        raise UserInputError("--check-collision needs the arms' family (its collision shapes or link radii, its "
                             "base): pass --family, or a checkpoint")
    check_table(table, dof, model.mode if model is not None and method == "learned" else "de",
                family.name if family is not None else "of the input", source, near=args.near_columns)
    if args.plot is not None and not 0 <= args.plot_target < table.num_rows:
        raise UserInputError(f"--plot-target {args.plot_target}: expected an input row, 0 .. {table.num_rows - 1}")
    started = time.perf_counter()
    with tqdm(total=table.num_rows, unit="target", disable=args.quiet, desc="solve") as bar:
        out = solve_table(model, table, iterations=args.iterations, pos_tol=args.pos_tol, rot_tol=args.rot_tol,
                          restarts=args.restarts, batch_size=args.batch_size, source=source, progress=bar.update,
                          frame=args.frame, solutions=args.solutions, near=args.near_columns, method=method,
                          family=family, draws=args.draws)
    every_solution = args.solutions is not None or method == "analytic"
    outcome, solved = None, out  # the summary counts every answer, the dropped ones too
    if args.check_collision is not None:
        from graphmatic_pl.ik.table import check_collisions

        out, outcome = check_collisions(out, family, dof, drop=args.check_collision == "drop")
    seconds = time.perf_counter() - started
    write_parquet(out, args.output)
    if args.plot is not None:
        from graphmatic_pl.ik.plot import plot_solutions

        plot_solutions(out, table, dof, args.plot_target, args.plot, frame=args.frame, family=family)
    if not args.quiet:
        if outcome is not None:
            import numpy as np

            counts = np.bincount(outcome, minlength=3)
            print(f"collision: {int(counts[1:].sum())} of {len(outcome)} answers collide ({int(counts[1])} below the "
                  f"ground, {int(counts[2])} with themselves), "
                  + ("dropped" if args.check_collision == "drop" else "flagged in column 'collision'")
                  + (" (the robot's own shapes)" if family.shapes else " (capsules around the D-H segments)"))
        (_summary_solutions if every_solution else _summary)(solved, table.num_rows, seconds, args, method)
    return 0


def _summary_solutions(out, targets: int, seconds: float, args: argparse.Namespace, method: str) -> None:
    import numpy as np

    converged = out.column("converged").to_numpy(zero_copy_only=False)
    target = out.column("target").to_numpy()
    solved = np.unique(target[converged])
    if targets:
        print(f"{targets} targets in {seconds:.2f} s ({targets / max(seconds, 1e-9):,.0f} per second): "
              f"{len(solved) / targets:.2%} with at least one solution within {args.pos_tol * 1000:g} mm and "
              f"{args.rot_tol:g} rad; {converged.sum() / targets:.2f} distinct solutions per target on average "
              + (f"(from {args.solutions} candidates each)" if method == "learned" else "(EAIK's exact sets)"))
    if args.plot is not None:
        print(f"the solutions of target {args.plot_target} drawn in {args.plot}")
    print(f"written to {args.output}")


def _summary(out, targets: int, seconds: float, args: argparse.Namespace, method: str) -> None:
    import numpy as np

    rows = out.num_rows
    converged = out.column("converged").to_numpy(zero_copy_only=False)
    pos = out.column("pos_err_mm").to_numpy()
    rot = out.column("rot_err_rad").to_numpy()
    iterations = out.column("iterations").to_numpy()
    if rows:
        print(f"{rows} targets in {seconds:.2f} s ({rows / max(seconds, 1e-9):,.0f} per second): "
              f"{converged.mean():.2%} within {args.pos_tol * 1000:g} mm and {args.rot_tol:g} rad; "
              f"median error {np.median(pos):.3g} mm, {np.median(rot):.3g} rad; {iterations.mean():.2f} iterations "
              f"on average")
    print(f"written to {args.output}")
