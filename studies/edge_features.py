"""Which edge features: DE-N-3-2-32 and RG-N-3-2-32 trained briefly under each design of ``data.edge_features``.

Every run: ``dof3`` (the default link-length reading), 10 configurations x ``--samples`` samples,
10,000 validation samples, batch 1000, one-cycle over ``--epochs`` epochs (early stopping as in
``configs/defaults.yaml``), seeds fixed; tested on the validation and the extrapolation split. Prints a
markdown table of R² (early-stop, validation, extrapolation) and position errors.

    python studies/edge_features.py --samples 50000 --epochs 60
"""

from __future__ import annotations

import argparse
import sys

try:
    from studies._runs import add_scale_arguments, fit_and_test, scale_overrides
except ImportError:  # run as a script
    from _runs import add_scale_arguments, fit_and_test, scale_overrides

from graphmatic_pl.data.graphs import EDGE_FEATURES


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_scale_arguments(parser, samples=50_000, epochs=60)
    parser.add_argument("--designs", nargs="+", default=list(EDGE_FEATURES))
    parser.add_argument("--variants", nargs="+", default=["de-n-3-2-32", "rg-n-3-2-32"])
    args = parser.parse_args(argv)
    rows = []
    for variant in args.variants:
        for design in args.designs:
            overrides = [f"--data.edge_features={design}", "--data.batch_size=1000",
                         *scale_overrides(args.samples, args.epochs)]
            result = fit_and_test("edge_features", f"{variant}-{design}", variant, overrides,
                                  ("validation", "extrapolation"))
            rows.append((variant, design, result))
            print(f"{variant} {design}: R2 val {result['validation']['r2']:.4f}", file=sys.stderr, flush=True)
    print("| variant | edge features | epochs | early-stop loss | R² validation | R² extrapolation "
          "| position error validation (cm) | extrapolation (cm) | fit time (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for variant, design, r in rows:
        print(f"| {variant.upper()} | `{design}` | {r['epochs_run']} | {r['best_early_stop_loss']:.5f} "
              f"| {r['validation']['r2']:.4f} | {r['extrapolation']['r2']:.4f} "
              f"| {r['validation']['pos_err_cm_mean']:.2f} | {r['extrapolation']['pos_err_cm_mean']:.2f} "
              f"| {r['fit_seconds']:.0f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
