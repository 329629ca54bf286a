"""``python -m graphmatic_pl analyze FOLDER``: figures of an evaluation's worst samples, into its ``analysis/``
(:mod:`graphmatic_pl.analyze`)."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path

from graphmatic_pl.cli._parser import OneLineParser

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m graphmatic_pl analyze",
                           description="Figures of the 5 % worst samples of an evaluation (from its "
                                       "predictions.parquet), written into its analysis/.",
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("run_folder", type=Path,
                        help="an evaluation's folder with predictions.parquet (written by 'test' into "
                             "<fit>/eval/<command>-<split>/), or a fit's folder with one such evaluation")
    parser.add_argument("--every", type=int, default=1,
                        help="plot every this many of the worst samples' positions (1: all; the paper: 100)")
    parser.add_argument("--share", type=float, default=0.05, help="share of the worst samples")
    return parser


def main(argv: Sequence[str]) -> int:
    """Run ``analyze``; ``argv`` is the command line from the subcommand on (``["analyze", RUN_FOLDER, ...]``)."""
    parser = _parser()
    args = parser.parse_args(list(argv[1:]))
    if args.every < 1 or not 0 < args.share <= 1 or math.isnan(args.share):
        parser.error("--every must be >= 1 and --share in (0, 1]")
    from graphmatic_pl.analyze import analyze
    from graphmatic_pl.run_folder import predictions_folder

    source = predictions_folder(args.run_folder)
    if source != args.run_folder:
        print(f"analyze: the predictions of {source}", flush=True)
    summary = analyze(source, every=args.every, share=args.share)
    folder = summary.pop("folder")
    print(json.dumps(summary, indent=2))
    print(f"figures written to {folder}: {', '.join(summary['figures'])}")
    return 0
