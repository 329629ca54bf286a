"""``python -m graphmatic_pl distill RUN_FOLDER``: symbolic expressions of a trained layer's phi_e and phi_v
(:mod:`graphmatic_pl.symbolic.distill`), written into ``RUN_FOLDER/distilled/``; ``test --distilled
RUN_FOLDER/distilled/distilled.json`` then tests them."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

from graphmatic_pl.cli._parser import OneLineParser

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m graphmatic_pl distill",
                           description="Fit symbolic expressions to a trained layer's edge model phi_e (the message "
                                       "components of largest variance, per edge type) and node model phi_v (per "
                                       "joint); write distilled.json and distilled.md into the run folder's "
                                       "distilled/.",
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("run_folder", type=Path, help="a fit's run folder (checkpoints/, config.yaml)")
    parser.add_argument("--library", default="operon", help="symbolic regression library: operon or gplearn")
    parser.add_argument("--components", type=int, default=None,
                        help="message components to fit, those of largest variance (default: all)")
    parser.add_argument("--time-limit", type=float, default=10.0, help="seconds of search per expression")
    parser.add_argument("--samples", type=int, default=2000, help="graphs recorded per split")
    parser.add_argument("--rows", type=int, default=4000, help="rows each search fits on")
    parser.add_argument("--select", default="knee", choices=("knee", "accurate"),
                        help="knee: the largest drop of log error per unit of complexity among the expressions "
                             "reaching --r2-floor (Cranmer et al.); accurate: the most accurate of the front")
    parser.add_argument("--r2-floor", type=float, default=0.99, help="R² an expression must reach to be a knee")
    parser.add_argument("--seed", type=int, default=0, help="seed of the recorded samples and the searches")
    return parser


def main(argv: Sequence[str]) -> int:
    """Run ``distill``; ``argv`` is the command line from the subcommand on (``["distill", RUN_FOLDER, ...]``)."""
    parser = _parser()
    args = parser.parse_args(list(argv[1:]))
    if not (args.time_limit > 0 and args.samples >= 1 and args.rows >= 10 and math.isfinite(args.time_limit)):
        parser.error("--time-limit must be > 0, --samples >= 1 and --rows >= 10")
    from graphmatic_pl.symbolic.distill import REPORT, distill, write

    result = distill(args.run_folder, library=args.library, components=args.components, time_limit=args.time_limit,
                     samples=args.samples, rows=args.rows, seed=args.seed, rule=args.select, r2_floor=args.r2_floor)
    path = write(result, args.run_folder)
    print((path.parent / REPORT).read_text())
    print(f"distill: wrote {path} and {path.parent / REPORT} ({result['seconds']:.0f} s)")
    return 0
