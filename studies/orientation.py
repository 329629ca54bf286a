"""The paper's open question: are its 3-DOF orientation outliers an Euler-angle artefact?

Trains RG-N-3-2-32 with each orientation input of the nodes (``data.orientation``: ``rpy`` as the paper,
``quaternion``, ``matrix``), the same data and seeds otherwise, tests the best checkpoint on the
extrapolation split, runs ``analyze`` on it, and compares the Euler and the geodesic error of the same
predictions, overall and split by the distance of theta_2 + theta_3 to the nearest multiple of 180 deg
(where the paper found its outliers). Prints a markdown table.

    python studies/orientation.py --samples 100000 --epochs 40
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

try:
    from studies._runs import add_scale_arguments, fit_and_test, scale_overrides
except ImportError:  # run as a script
    from _runs import add_scale_arguments, fit_and_test, scale_overrides

from graphmatic_pl.analyze import analyze
from graphmatic_pl.run_folder import evaluation_folder


def near_n_pi_deg(frame: pd.DataFrame) -> np.ndarray:
    total = np.degrees(frame["theta_true_2"].to_numpy() + frame["theta_true_3"].to_numpy())
    r = np.mod(total, 180.0)
    return np.minimum(r, 180.0 - r)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_scale_arguments(parser, samples=100_000, epochs=40)
    parser.add_argument("--inputs", nargs="+", default=["rpy", "quaternion", "matrix"])
    parser.add_argument("--band", type=float, default=5.0, help="'near n pi': within this many degrees")
    args = parser.parse_args(argv)
    rows = []
    for orientation in args.inputs:
        overrides = [f"--data.orientation={orientation}", *scale_overrides(args.samples, args.epochs)]
        result = fit_and_test("orientation", f"rg-n-3-2-32-{orientation}", "rg-n-3-2-32", overrides,
                              ("extrapolation",))
        folder = evaluation_folder(Path("runs/studies/orientation") / f"rg-n-3-2-32-{orientation}" / "version_0",
                                   "test", "extrapolation")
        summary = analyze(folder)
        frame = pd.read_parquet(folder / "predictions.parquet")
        near = near_n_pi_deg(frame) < args.band
        rows.append((orientation, result, frame, near, summary))
        print(f"{orientation}: done", file=sys.stderr, flush=True)
    print(f"| orientation input | epochs | R² | position (cm) | Euler error mean / p95 / max (deg) "
          f"| geodesic mean / p95 / max (deg) | Euler, theta_2 + theta_3 within {args.band:g} deg of n 180 "
          "| geodesic there | Euler elsewhere | geodesic elsewhere |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for orientation, r, frame, near, _ in rows:
        m = r["extrapolation"]
        e, g = frame["orn_err_deg"].to_numpy(), frame["geo_err_deg"].to_numpy()
        print(f"| `{orientation}` | {r['epochs']} | {m['r2']:.5f} | {m['pos_err_cm_mean']:.2f} "
              f"| {m['orn_err_deg_mean']:.2f} / {m['orn_err_deg_p95']:.1f} / {m['orn_err_deg_max']:.1f} "
              f"| {m['geo_err_deg_mean']:.2f} / {m['geo_err_deg_p95']:.1f} / {m['geo_err_deg_max']:.1f} "
              f"| {e[near].mean():.1f} ({near.sum():,} samples) | {g[near].mean():.2f} | {e[~near].mean():.2f} "
              f"| {g[~near].mean():.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
