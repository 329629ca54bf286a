"""Command line: ``python -m graphmatic_pl {generate,fit,validate,test,predict,reproduce,analyze} ...``.

``generate`` writes a dataset (see :mod:`graphmatic_pl.data.generate`); ``reproduce`` runs the paper's grid
(:mod:`graphmatic_pl.reproduce`); ``analyze`` plots a run's worst samples (:mod:`graphmatic_pl.analyze`);
the other subcommands are LightningCLI's. Errors a user can cause print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.family import LENGTH_SAMPLINGS

__all__ = ["main", "generate_main"]


class _OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse prints the whole usage block; one line is enough
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _generate_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="python -m graphmatic_pl generate",
        description="Generate a collision-free, 1-degree-distinct dataset of a manipulator family.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--family", required=True, help="dof3, dof5, dof6 or the path of a family YAML file")
    parser.add_argument("--root", default="data", help="data root; the dataset gets a folder named by its arguments")
    parser.add_argument("--samples-per-config", type=int, required=True, help="accepted samples per configuration")
    parser.add_argument("--configs", type=int, default=10, help="configurations: 1 extrapolation, the rest training")
    parser.add_argument("--validation-samples", type=int, default=10_000, help="samples of the validation set")
    parser.add_argument("--validation-configs", type=int, default=10,
                        help="configurations the validation samples are spread over")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument("--length-sampling", choices=LENGTH_SAMPLINGS, default=None,
                        help="reading of the link-length rule (default: the family file's; docs/data.md)")
    parser.add_argument("--collision", choices=("vectorized", "fcl"), default="vectorized",
                        help="collision backend: batched torch (fast) or python-fcl (reference)")
    parser.add_argument("--workers", type=int, default=1, help="processes; the files do not depend on it")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and summary")
    return parser


def generate_main(argv: Sequence[str]) -> int:
    """Run ``generate`` with command-line arguments ``argv``; returns the exit code."""
    args = _generate_parser().parse_args(list(argv))
    from graphmatic_pl.data.generate import GenerationSpec, generate_dataset
    from graphmatic_pl.kinematics.family import load_family

    spec = GenerationSpec(
        family=load_family(args.family).with_length_sampling(args.length_sampling),
        samples_per_config=args.samples_per_config,
        configs=args.configs,
        validation_samples=args.validation_samples,
        validation_configs=args.validation_configs,
        seed=args.seed,
        collision=args.collision,
    )
    folder = generate_dataset(spec, args.root, workers=args.workers, progress=not args.quiet)
    if args.quiet:
        print(folder)
    return 0


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point of ``python -m graphmatic_pl``."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        if args and args[0] == "generate":
            code = generate_main(args[1:])
        elif args and args[0] == "reproduce":
            from graphmatic_pl.models.kernels import keep_freed_memory
            from graphmatic_pl.reproduce import reproduce_main

            keep_freed_memory()
            code = reproduce_main(args[1:])
        elif args and args[0] == "analyze":
            from graphmatic_pl.analyze import analyze_main

            code = analyze_main(args[1:])
        else:
            from graphmatic_pl.models.kernels import keep_freed_memory
            from graphmatic_pl.trainer_cli import cli_main

            keep_freed_memory()  # training allocates the same large activations every step
            cli_main(None if argv is None else args)
            code = 0
    except UserInputError as err:
        print(f"error: {err}", file=sys.stderr)
        code = 2
    except Exception as err:
        # Parse errors (jsonargparse's ArgumentError) and Lightning's verdicts on a config that cannot run
        # (MisconfigurationException) are the user's to fix: one line. Anything else is a bug: traceback.
        if type(err).__name__ not in ("ArgumentError", "MisconfigurationException"):
            raise
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        print("interrupted: rerun the same command to resume", file=sys.stderr)
        code = 130
    sys.exit(code)
