"""Symbolic distillation of trained GraphMatic layers (issue 13): how faithful are the expressions, and does the
distilled model still solve IK?

For each row: fit it (``studies/_runs.py``, resumable) or take an existing run folder (``--run NAME=FOLDER``),
``distill`` it (``python -m graphmatic_pl distill``, skipped when its ``distilled.json`` holds the same options),
then ``test --distilled`` on the validation and extrapolation splits. Prints and writes (``--out``) the tables of
``docs/symbolic.md``: per row the formulas' R² against their MLPs (how many reach 0.99, the lowest, the median
complexity), the whole distilled layer's R², and the position and geodesic errors of the distilled model beside
the MLP model and the baseline.

The analytic control this study once ran (theta_1 = atan2(y, x) from the position) is replaced by the ground-truth
benchmark ``benchmarks/symbolic_ik.py`` (issue 23): direct regression of every joint's IK from the graph's node
inputs, and the composed expressions of a distilled DE layer, each checked against the arm's kinematics.

    python studies/symbolic.py --samples 20000 --epochs 60 --rows rg-n-3-l1 rg-f-3 de-f-3 --time-limit 10
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

try:
    from studies._runs import add_scale_arguments, fit_and_test, scale_overrides
except ImportError:  # run as a script
    from _runs import add_scale_arguments, fit_and_test, scale_overrides

ROWS = {
    "rg-n-3": "rg-n-3-2-32", "rg-f-3": "rg-f-3-2-32", "de-f-3": "de-f-3-2-32",
    "rg-n-3-l1": "ours-rg-n-3-l1", "rg-f-3-l1": "ours-rg-f-3-l1", "de-f-3-l1": "ours-de-f-3-l1",
    "rg-n-3-fb3": "ours-rg-n-3-fb3", "rg-n-6": "rg-n-6-4-35", "rg-n-6-fb3": "ours-rg-n-6-fb3",
}
SPLITS = ("validation", "extrapolation")


def _python() -> list[str]:
    return [sys.executable, "-m", "graphmatic_pl"]


def distillation(run: Path) -> Path:
    """The run's ``distilled.json``: in its ``distilled/``, or, distilled before that, in the run folder itself."""
    from graphmatic_pl.symbolic.distill import DISTILLED, output_folder

    path = output_folder(run) / DISTILLED
    return run / DISTILLED if not path.is_file() and (run / DISTILLED).is_file() else path


def distilled(run: Path, options: dict) -> dict:
    """The run's distillation with ``options``, made if missing or made with other options."""
    path = distillation(run)
    if path.is_file():
        held = json.loads(path.read_text())
        from graphmatic_pl.symbolic.distill import CANDIDATES

        wanted = {**options, "candidates": CANDIDATES, "components": held["options"]["components"]
                  if options["components"] is None else options["components"]}
        if {k: held["options"].get(k) for k in wanted} == wanted:
            return held
    args = [*_python(), "distill", str(run), "--library", options["library"], "--time-limit",
            str(options["time_limit"]), "--rows", str(options["rows"]), "--samples", str(options["samples"])]
    if options["components"] is not None:
        args += ["--components", str(options["components"])]
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL)
    return json.loads(distillation(run).read_text())


def distilled_test(run: Path, split: str) -> dict:
    """``test --distilled`` of the run on ``split``: its metrics (run only when missing, or older than the
    distillation), from the fit's ``eval/test-<split>-distilled/``."""
    from graphmatic_pl.run_folder import evaluation_folder

    path = distillation(run)
    metrics = evaluation_folder(run, "test", split, distilled=True) / "metrics.json"
    if not metrics.is_file() or metrics.stat().st_mtime <= path.stat().st_mtime:  # none, or of an earlier one
        args = [*_python(), "test", "--distilled", str(path), "--split", split, "--trainer.enable_progress_bar=false"]
        subprocess.run(args, check=True, stdout=subprocess.DEVNULL)
    return json.loads(metrics.read_text())[split]


def formulas(result: dict) -> list[dict]:
    """Every fitted formula of a distillation: what it replaces, its complexity, its R² on each split, its text."""
    out = []
    for edge in result["edges"]:
        for c in edge["components"]:
            if not c.get("held_constant"):
                out.append({"function": f"phi_e {edge['sender']}->{edge['receiver']}", "output": f"m{c['component']}",
                            **{k: c[k] for k in c if k.startswith("r2_") or k in ("complexity", "expression")}})
    for node in result["nodes"]:
        for o in node["outputs"]:
            out.append({"function": f"phi_v {node['joint']}", "output": f"out{o['channel']}",
                        **{k: o[k] for k in o if k.startswith("r2_") or k in ("complexity", "expression")}})
    return out


def formula_table(row: dict) -> str:
    """The formulas of one row: R² against the MLP per split and complexity (the texts are in the JSON)."""
    lines = ["| function | output | complexity | R² fit | R² validation | R² extrapolation |",
             "|---|---|---|---|---|---|"]
    for f in row["formula_list"]:
        lines.append(f"| {f['function']} | {f['output']} | {f['complexity']} | {f['r2_fit']:.4f} | "
                     f"{f.get('r2_validation', float('nan')):.4f} | {f.get('r2_extrapolation', float('nan')):.4f} |")
    return "\n".join(lines)


def formula_summary(result: dict) -> dict:
    """How the formulas of a distillation score against their MLPs."""
    formulas = [c for e in result["edges"] for c in e["components"] if not c.get("held_constant")]
    formulas += [o for n in result["nodes"] for o in n["outputs"]]
    held = [f"r2_{s}" for s in SPLITS if f"r2_{s}" in formulas[0]]
    scores = [min(f[k] for k in held) for f in formulas]
    complexity = sorted(f["complexity"] for f in formulas)
    phi_v = [min(o[k] for k in held) for n in result["nodes"] for o in n["outputs"]]
    return {"formulas": len(formulas), "reach_0.99": sum(s >= 0.99 for s in scores), "lowest_r2": min(scores),
            "phi_v_lowest_r2": min(phi_v), "median_complexity": complexity[len(complexity) // 2],
            "layer_r2": result["layer_r2"], "fitted_components": result["fitted_components"],
            "seconds": result["seconds"]}


def table(results: list[dict]) -> str:
    lines = ["| row | formulas | R² >= 0.99 | lowest R² | lowest phi_v R² | median complexity | layer R² (val., extr.) "
             "| split | joint R²: MLP / distilled / baseline | position cm: MLP / distilled / baseline "
             "| geodesic deg: MLP / distilled / baseline |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        s = r["formulas"]
        for split in SPLITS:
            mlp, sym = r["mlp"][split], r["distilled"][split]
            lines.append(
                f"| {r['name']} | {s['formulas']} | {s['reach_0.99']} | {s['lowest_r2']:.3f} | "
                f"{s['phi_v_lowest_r2']:.3f} | {s['median_complexity']} | "
                + ", ".join(f"{v:.4f}" for v in s["layer_r2"].values())
                + f" | {split} | {mlp['r2']:.4f} / {sym['r2']:.4f} / {mlp['baseline_r2']:.4f} "
                f"| {mlp['pos_err_cm_mean']:.2f} / {sym['pos_err_cm_mean']:.2f} / "
                f"{mlp['baseline_pos_err_cm_mean']:.2f} | {mlp['geo_err_deg_mean']:.2f} / "
                f"{sym['geo_err_deg_mean']:.2f} / {mlp['baseline_geo_err_deg_mean']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_scale_arguments(parser, samples=20_000, epochs=60)
    parser.add_argument("--batch-size", type=int, default=1000, help="graphs per training batch")
    parser.add_argument("--rows", nargs="*", default=["rg-n-3", "rg-f-3", "de-f-3"], choices=list(ROWS))
    parser.add_argument("--run", nargs="*", default=[], metavar="NAME=FOLDER",
                        help="existing fits to distil as well (a run folder with checkpoints/ and config.yaml)")
    parser.add_argument("--library", default="operon")
    parser.add_argument("--time-limit", type=float, default=10.0)
    parser.add_argument("--components", type=int, default=None)
    parser.add_argument("--distill-samples", type=int, default=2000)
    parser.add_argument("--distill-rows", type=int, default=4000)
    parser.add_argument("--runs", type=Path, default=Path("runs/studies"))
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/symbolic.json"))
    args = parser.parse_args(argv)
    options = {"library": args.library, "time_limit": args.time_limit, "rows": args.distill_rows,
               "samples": args.distill_samples, "components": args.components}
    results = json.loads(args.out.read_text()) if args.out.is_file() else {"rows": {}}
    runs = {}
    for name in args.rows:
        record = fit_and_test("symbolic", f"{name}-s{args.samples}-e{args.epochs}", ROWS[name],
                              [*scale_overrides(args.samples, args.epochs), f"--data.batch_size={args.batch_size}",
                               "--model.message_precision=32"],
                              SPLITS, runs=args.runs)
        runs[f"{name}-s{args.samples}-e{args.epochs}"] = (args.runs / "symbolic" / record["name"] / "version_0",
                                                          {s: record[s] for s in SPLITS})
    from graphmatic_pl.run_folder import evaluation_file

    for spec in args.run:
        name, _, folder = spec.partition("=")
        folder = Path(folder)
        mlp = {}
        for split in SPLITS:  # the MLP's own figures: the fit's tests (eval/test-<split>/, or the runner's earlier
            # test_<split>/ beside the fit)
            found = [evaluation_file(folder, "metrics.json", split)]
            found = [f for f in found if f.is_file()] or sorted(folder.parent.glob(f"test_{split}/**/metrics.json"))
            if found and split in (held := json.loads(found[-1].read_text())):
                mlp[split] = held[split]
        runs[name] = (folder, mlp)
    for name, (folder, mlp) in runs.items():
        result = distilled(folder, options)
        row = {"name": name, "run": str(folder), "options": result["options"], "formulas": formula_summary(result),
               "formula_list": formulas(result),
               "mlp": mlp, "distilled": {split: distilled_test(folder, split) for split in SPLITS}}
        results["rows"][name] = row
        print(table([row]), file=sys.stderr, flush=True)
    from graphmatic_pl.experiments.runner import environment

    results["environment"] = environment()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.out.is_file():  # another invocation may have written rows meanwhile: keep them
        held = json.loads(args.out.read_text())
        results["rows"] = {**held["rows"], **results["rows"]}
        results.pop("control", None)  # the old analytic control: benchmarks/symbolic_ik.py replaces it
    args.out.write_text(json.dumps(results, indent=1))
    print(table([r for r in results["rows"].values() if all(s in r["mlp"] for s in SPLITS)]))
    return results


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    main(sys.argv[1:])
