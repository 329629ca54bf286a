"""Does bfloat16 in phi_e change what the model learns? The same runs in float32 and with
``model.message_precision=bf16``, the same seeds.

Every run: 10 configurations x ``--samples`` samples of its family, the paper's batch 5000, the default
schedule over ``--epochs`` epochs, early stopping as in the defaults; the best checkpoint tested on the
validation split. Prints a markdown table: best early-stop loss, epochs, fit wall time, R², position and
geodesic error.

    python studies/precision.py --samples 50000 --epochs 40
"""

from __future__ import annotations

import argparse
import sys

try:
    from studies._runs import add_scale_arguments, fit_and_test, scale_overrides
except ImportError:  # run as a script
    from _runs import add_scale_arguments, fit_and_test, scale_overrides


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_scale_arguments(parser, samples=50_000, epochs=40)
    parser.add_argument("--variants", nargs="+", default=["rg-n-3-2-32", "de-f-3-2-32", "rg-f-6-4-35"])
    args = parser.parse_args(argv)
    rows = []
    for variant in args.variants:
        for precision in ("32", "bf16"):
            overrides = [f"--model.message_precision={precision}", *scale_overrides(args.samples, args.epochs)]
            result = fit_and_test("precision", f"{variant}-{precision}", variant, overrides, ("validation",))
            rows.append((variant, precision, result))
            print(f"{variant} {precision}: loss {result['best_early_stop_loss']:.5f}", file=sys.stderr, flush=True)
    print("| variant | phi_e precision | best early-stop loss (rad²) | epochs | fit time (s) | R² validation "
          "| position error validation (cm) | geodesic error validation (deg) |")
    print("|---|---|---|---|---|---|---|---|")
    for variant, precision, r in rows:
        v = r["validation"]
        print(f"| {variant.upper()} | {'float32' if precision == '32' else 'bfloat16'} "
              f"| {r['best_early_stop_loss']:.5f} | {r['epochs_run']} | {r['fit_seconds']:.0f} | {v['r2']:.5f} "
              f"| {v['pos_err_cm_mean']:.2f} | {v['geo_err_deg_mean']:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
