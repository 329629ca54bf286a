"""Is the paper's 6-DOF model too small, or can its representation not express the answer? RG-6 and DE-6 against
hidden size and depth at a fixed budget.

Every run: the row's config (``rg-n-6-4-35``, ``de-n-6-4-35``) on the same ``dof6`` data (10 configurations x
``--samples``), the same seeds, one-cycle over ``--epochs``, phi_e in float32; only ``model.hidden_units`` and
``model.hidden_layers`` differ (``--sizes UNITSxLAYERS ...``; the paper's is 35x4). Prints a Markdown table of the
early-stop and extrapolation loss against the baseline's (RG: theta = theta_ref; DE: the best constant), the
parameters and the fit's time, and writes ``--out`` (JSON). Resumes when rerun (``runs/studies/capacity``).

    python studies/capacity.py --samples 10000 --epochs 20
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

try:
    from studies._runs import add_scale_arguments, fit_and_test, scale_overrides
except ImportError:  # run as a script
    from _runs import add_scale_arguments, fit_and_test, scale_overrides

ROWS = ("rg-n-6-4-35", "de-n-6-4-35")
SIZES = ("17x4", "35x4", "70x4", "35x2", "35x8")
SPLITS = ("extrapolation",)


def parameters(units: int, layers: int, node: int, edge: int = 4, message: int = 6, out: int = 1) -> int:
    """Weights and biases of phi_e and phi_v (ReLU MLPs ``in -> units x layers -> out``)."""
    def mlp(inputs: int, outputs: int) -> int:
        sizes = [inputs] + [units] * layers + [outputs]
        return sum((a + 1) * b for a, b in zip(sizes, sizes[1:]))
    return mlp(2 * node + edge, message) + mlp(node + message, out)


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_scale_arguments(parser, samples=10_000, epochs=20)
    parser.add_argument("--rows", nargs="+", default=list(ROWS))
    parser.add_argument("--sizes", nargs="+", default=list(SIZES), help="UNITSxLAYERS")
    parser.add_argument("--runs", type=Path, default=Path("runs/studies"))
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    args = parser.parse_args(argv)
    results = []
    for row in args.rows:
        for size in args.sizes:
            units, layers = (int(v) for v in size.split("x"))
            name = f"{row}-{units}x{layers}-s{args.samples}-e{args.epochs}"
            r = fit_and_test("capacity", name, row, [*scale_overrides(args.samples, args.epochs),
                                                     "--model.message_precision=32", f"--model.hidden_units={units}",
                                                     f"--model.hidden_layers={layers}"], SPLITS, runs=args.runs)
            node = 8 if row.startswith("rg") else 7
            results.append({"row": row, "units": units, "layers": layers, "parameters": parameters(units, layers, node),
                            **r})
            print(f"{name}: {r['best_early_stop_loss']:.5f}", file=sys.stderr, flush=True)
    lines = ["| row | units x layers | parameters | early-stop loss | extrapolation loss / baseline's "
             "| extrapolation cm (baseline) | best epoch | fit s |", "|---|---|---|---|---|---|---|---|"]
    for r in results:
        m = r["extrapolation"]
        lines.append(f"| {r['row'].upper()} | {r['units']} x {r['layers']} | {r['parameters']:,} "
                     f"| {r['best_early_stop_loss']:.5f} | {m['loss'] / m['baseline_loss']:.3f} "
                     f"| {m['pos_err_cm_mean']:.2f} ({m['baseline_pos_err_cm_mean']:.2f}) | {r['best_epoch']} "
                     f"| {r['fit_seconds']:.0f} |")
    out = "\n".join(lines)
    if args.out:
        args.out.write_text(json.dumps({"command": "python studies/capacity.py " + " ".join(argv or []),
                                        "runs": results}, indent=1) + "\n")
    print(out)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
