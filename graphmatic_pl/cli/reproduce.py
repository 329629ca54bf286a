"""``python -m graphmatic_pl reproduce``: train and test rows of the paper's Table I, then rebuild the report.

Running rows (:mod:`graphmatic_pl.experiments.grid`) and writing the report
(:mod:`graphmatic_pl.experiments.report`) are separate: the report is built from the committed row records in
``docs/results/`` alone, so ``--only ROW`` replaces that row's record and leaves the others as they are, and
``--report-only`` rebuilds the report on any machine without running anything.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path

from graphmatic_pl.cli._parser import OneLineParser

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    from graphmatic_pl.experiments.grid import SCALES

    parser = OneLineParser(prog="python -m graphmatic_pl reproduce",
                           description="Train and test rows of the paper's Table I; rebuild docs/results.md from "
                                       "the row records.",
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--scale", choices=list(SCALES), default="cpu",
                        help="; ".join(f"{k}: {v['about']}" for k, v in SCALES.items()))
    parser.add_argument("--only", nargs="+", default=None, metavar="ROW", help="rows to run, e.g. RG-N-3-2-32")
    parser.add_argument("--runs", type=Path, default=Path("runs/reproduce"), help="where the rows' runs go")
    parser.add_argument("--records", type=Path, default=Path("docs/results"),
                        help="where the rows' records go (committed; the report is built from them)")
    parser.add_argument("--results", type=Path, default=Path("docs/results.md"), help="the report to write")
    parser.add_argument("--data-root", default="data", help="data root of --rescore-baselines")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--dry-run", action="store_true", help="print the rows' commands, run nothing")
    group.add_argument("--report-only", action="store_true", help="rebuild the report from the records, run nothing")
    group.add_argument("--rescore-baselines", action="store_true",
                       help="recompute the baseline figures of the rows' records from the data (no model, no fit)")
    return parser


def main(argv: Sequence[str]) -> int:
    """Run ``reproduce`` with ``argv`` (``["reproduce", ...]``); returns the exit code."""
    from graphmatic_pl.data.storage import write_json
    from graphmatic_pl.experiments import grid
    from graphmatic_pl.experiments.report import write_results
    from graphmatic_pl.experiments.runner import command_line

    args = _parser().parse_args(list(argv[1:]))
    from graphmatic_pl.models.kernels import keep_freed_memory

    keep_freed_memory()  # the rows' fits run in subprocesses; the report and the rescoring allocate large arrays
    picked = grid.resolve_rows(args.only)
    if args.dry_run:
        for row in picked:
            experiment = grid.row_experiment(row, args.scale)
            print(f"{row}: python -m graphmatic_pl fit {' '.join(experiment.config_arguments(recorded=True))}")
        return 0
    if args.rescore_baselines:
        for row in picked:
            path = grid.record_path(args.records, args.scale, row)
            if not path.is_file():
                print(f"{row}: no record at {path}; skipped", flush=True)
                continue
            record = grid.read_records_file(path)
            write_json(grid.rescore_baselines(record, root=args.data_root), path)
            print(f"{row}: baselines rescored in {path}", flush=True)
    elif not args.report_only:
        for k, row in enumerate(picked, 1):
            start = time.perf_counter()
            print(f"[{k}/{len(picked)}] {row} ({args.scale})", flush=True)
            record = grid.run_row(row, args.scale, args.runs, args.records, command=command_line(list(argv)))
            if row in grid.FIGURE_ROWS:
                grid.export_figures(row, args.scale, args.runs, args.results)
            write_results(args.records, args.results)
            t = record["splits"]["extrapolation"]
            print(f"[{k}/{len(picked)}] {row}: {record['fit']['epochs_run']} epochs, extrapolation R² {t['r2']:.4f}, "
                  f"position {t['pos_err_cm_mean']:.2f} cm ({time.perf_counter() - start:.0f} s)", flush=True)
    write_results(args.records, args.results)
    print(f"results written to {args.results}")
    return 0
