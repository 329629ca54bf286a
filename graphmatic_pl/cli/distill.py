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
    parser.add_argument("--components", default=None,
                        help="message components to fit, those of largest variance (default: all); auto: the fewest "
                             "holding 99%% of the message variance")
    parser.add_argument("--time-limit", type=float, default=10.0, help="seconds of search per expression")
    parser.add_argument("--samples", type=int, default=2000, help="graphs recorded per split")
    parser.add_argument("--rows", type=int, default=4000, help="rows each search fits on")
    parser.add_argument("--select", default="knee", choices=("knee", "front", "accurate"),
                        help="knee: the largest drop of log error per unit of complexity among the expressions "
                             "reaching --r2-floor; front: the same over the whole front (Cranmer et al.); "
                             "accurate: the most accurate of the front")
    parser.add_argument("--shared-edges", action="store_true",
                        help="one phi_e expression per component for every edge (alpha_s, U_s, alpha_r, U_r as "
                             "variables), as the layer shares phi_e, instead of one per edge type")
    parser.add_argument("--compose", action="store_true",
                        help="print the IK expression of every joint (phi_e substituted into phi_v, simplified by "
                             "sympy) as text and LaTeX; an existing distilled.json of the run is composed without "
                             "distilling again")
    parser.add_argument("--node-target", default="teacher", choices=("teacher", "truth"),
                        help="what phi_v's expressions fit: teacher, the MLP's outputs (Cranmer et al.); truth, the "
                             "true joint angles in the model's target, with the MLP's messages as inputs (ours)")
    parser.add_argument("--symbols", default=None,
                        help="Operon's primitives, comma-separated (default: add,sub,mul,div,square,sin,cos,atan,"
                             "constant,variable)")
    parser.add_argument("--max-length", type=int, default=40, help="the largest expression tree a search builds")
    parser.add_argument("--restarts", type=int, default=1,
                        help="searches per expression, each with the next seed, until one fits to round-off")
    parser.add_argument("--r2-floor", type=float, default=0.99, help="R² an expression must reach to be a knee")
    parser.add_argument("--seed", type=int, default=0, help="seed of the recorded samples and the searches")
    return parser


def main(argv: Sequence[str]) -> int:
    """Run ``distill``; ``argv`` is the command line from the subcommand on (``["distill", RUN_FOLDER, ...]``)."""
    parser = _parser()
    args = parser.parse_args(list(argv[1:]))
    if not (args.time_limit > 0 and args.samples >= 1 and args.rows >= 10 and math.isfinite(args.time_limit)
            and args.restarts >= 1 and args.max_length >= 2):
        parser.error("--time-limit must be > 0, --samples >= 1, --rows >= 10, --restarts >= 1 and --max-length >= 2")
    if args.symbols is not None:
        if args.library != "operon":
            parser.error(f"--symbols: Operon's primitives; --library {args.library} keeps its own")
        args.symbols = _symbols(args.symbols)
    from graphmatic_pl.symbolic.distill import DISTILLED, REPORT, distill, load_distilled, output_folder, write

    if args.components not in (None, "auto"):
        try:
            args.components = int(args.components)
        except ValueError:
            parser.error(f"--components {args.components}: expected a number or auto")
    existing = output_folder(args.run_folder) / DISTILLED
    if args.compose and existing.is_file():
        result, _ = load_distilled(existing)
        _same_options(argv, result, existing)
        print(f"distill: composing {existing} (remove it to distil again)")
    else:
        result = distill(args.run_folder, library=args.library, components=args.components,
                         time_limit=args.time_limit, samples=args.samples, rows=args.rows, seed=args.seed,
                         rule=args.select, r2_floor=args.r2_floor, shared_edges=args.shared_edges,
                         compose=args.compose, node_target=args.node_target, symbols=args.symbols,
                         max_length=args.max_length, restarts=args.restarts)
        path = write(result, args.run_folder)
        print((path.parent / REPORT).read_text())
        print(f"distill: wrote {path} and {path.parent / REPORT} ({result['seconds']:.0f} s)")
    if args.compose:
        _print_composed(result, args.run_folder)
    return 0


def _symbols(text: str) -> str:
    """``--symbols`` as recorded: the primitives without the spaces around them."""
    return ",".join(s.strip() for s in text.split(","))


#: what a distillation written before an option existed ran with (its "options" lack the key)
_EARLIER = {"node_target": "teacher", "symbols": None, "max_length": 40, "restarts": 1}
#: command-line option -> the key of distilled.json's "options"
_OPTIONS = {"--library": "library", "--time-limit": "time_limit", "--rows": "rows", "--samples": "samples",
            "--select": "rule", "--r2-floor": "r2_floor", "--seed": "seed", "--shared-edges": "shared_edges",
            "--components": "components", "--node-target": "node_target", "--symbols": "symbols",
            "--max-length": "max_length", "--restarts": "restarts"}


def _same_options(argv: Sequence[str], result: dict, path: Path) -> None:
    """Refuse a ``--compose`` of an existing distillation whose options differ from those given on the command
    line (it would compose the old formulas under the new options' name)."""
    from graphmatic_pl.errors import UserInputError

    given = {a.split("=", 1)[0] for a in argv if a.startswith("--")}
    parser = _parser()
    args = parser.parse_args(list(argv[1:]))
    differ = []
    for option, key in _OPTIONS.items():
        held_options = result.get("options", {})
        if option not in given or (key not in held_options and key not in _EARLIER):
            continue
        value = getattr(args, option[2:].replace("-", "_"))
        if option == "--symbols" and value is not None:
            value = _symbols(value)
        held = held_options.get(key, _EARLIER.get(key))
        if option == "--components":
            if value == "auto" or held is None:
                continue  # auto resolves to a count on the records: not comparable from here
            value = int(value)
        if value != held:
            differ.append(f"{option} {value} (it has {held})")
    if differ:
        raise UserInputError(f"distill --compose: {path} was distilled with other options: {'; '.join(differ)}; "
                             "remove it to distil again, or give --compose alone to compose it as it is")


def _print_composed(result: dict, run_folder: Path) -> None:
    """The composed IK expressions of a distillation, as text and LaTeX (added to its distilled.json if missing)."""
    from graphmatic_pl.errors import UserInputError
    from graphmatic_pl.symbolic.distill import write
    from graphmatic_pl.symbolic.exact import compose

    if "ik" not in result:
        if "ik_error" in result:
            raise UserInputError(f"distill --compose {run_folder}: {result['ik_error']}")
        try:
            result["ik"] = compose(result)
        except (ValueError, KeyError) as err:
            raise UserInputError(f"distill --compose {run_folder}: {err}") from None
        write(result, run_folder)
    for joint, entry in result["ik"].items():
        print(f"{joint} = {entry['expression']}")
        print(f"  LaTeX: \\theta_{{{joint.split('_')[1]}}} = {entry['latex']}")
        print(f"  complexity {entry['complexity']}")
        if "sin" in entry and "cos" in entry:  # the form the exactness judge reads (docs/symbolic.md)
            import sympy

            from graphmatic_pl.symbolic import expressions
            from graphmatic_pl.symbolic.exact import rounded_sides

            rounded = sympy.atan2(*rounded_sides(sympy.sympify(entry["sin"]), sympy.sympify(entry["cos"])))
            print(f"  constants rounded: {rounded} (complexity {expressions.complexity(rounded)})")
