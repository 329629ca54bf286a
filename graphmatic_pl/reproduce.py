"""``python -m graphmatic_pl reproduce``: train and test every row of the paper's Table I, write the results.

Every row is the bundled config of its name (``configs/rg-n-3-2-32.yaml`` ...) plus the overrides of the
chosen scale (:data:`SCALES`). A row is a ``fit`` into ``<runs>/<scale>/<row>/version_0`` followed by a
``test`` of its best checkpoint on the early-stop, validation and extrapolation splits (into
``test_<split>/`` beside it, each with its ``metrics.json`` and ``predictions.parquet``), all as
subprocesses of the ordinary command line. What is done is recorded in ``row.json``; a rerun skips
finished rows, resumes a fit that was killed from its ``last.ckpt``, and runs only the tests still missing.
After every row the results are collected into a markdown report (``docs/results.md``): Table I and II
beside the paper's numbers, the baselines, and per row its command, scale, epochs and wall time.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from graphmatic_pl.data.storage import write_json
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.paper import table1, table2

__all__ = ["SCALES", "reproduce_main", "row_overrides", "write_results"]

#: Rows whose extrapolation analysis (``analyze``) is copied next to the report and shown in it.
FIGURE_ROWS = ("RG-N-3-2-32", "RG-N-6-4-35", "DE-N-6-4-35")
#: Figures of each such row, as ``analyze`` names them.
FIGURES = ("worst_position_hist", "worst_orientation_hist", "worst_positions", "worst_orientation_theta23",
           "euler_vs_geodesic")
#: Splits every row is tested on: the early-stop split stands in for the paper's "training" columns.
SPLITS = ("early_stop", "validation", "extrapolation")
#: Scales by name: per family, the command-line overrides of the bundled config, and what they mean.
SCALES: dict[str, dict[str, Any]] = {
    "paper": {
        "about": "the paper's settings: every row's bundled config as it is (0.5 M / 1 M / 2 M samples per "
                 "configuration for 3 / 5 / 6 DOF, batch 5000, up to 1000 epochs)",
        "dof3": [], "dof5": [], "dof6": [],
    },
    "cpu": {
        "about": "3-DOF rows at the paper's data size (500,000 samples per configuration) with the one-cycle "
                 "schedule over 20 epochs (14,400 steps, the step count of the schedule study's best horizon); "
                 "5- and 6-DOF rows at 100,000 samples per configuration (1/10 and 1/20 of the paper's) over 30 "
                 "epochs; phi_e in float32 (the default when the committed grid ran; `auto` would pick bfloat16 "
                 "on CPUs with native bfloat16); everything else as the bundled configs, so that the grid runs "
                 "in under 3 hours on 2 CPU cores",
        "dof3": ["--model.schedule_epochs=20", "--trainer.max_epochs=20", "--model.message_precision=32"],
        "dof5": ["--data.samples_per_config=100000", "--model.schedule_epochs=30", "--trainer.max_epochs=30",
                 "--model.message_precision=32"],
        "dof6": ["--data.samples_per_config=100000", "--model.schedule_epochs=30", "--trainer.max_epochs=30",
                 "--model.message_precision=32"],
    },
}


def rows() -> list[str]:
    """The 20 rows of the paper's Table I, in its order (DE before RG, as printed)."""
    return list(table1())


def row_overrides(row: str, scale: str) -> list[str]:
    """The command-line overrides a scale applies to a row's bundled config."""
    family = f"dof{row.split('-')[2]}"
    return list(SCALES[scale][family])


def _resolve_rows(only: Sequence[str] | None) -> list[str]:
    known = {r.lower(): r for r in rows()}
    if not only:
        return rows()
    picked = []
    for name in only:
        key = name.lower().removesuffix(".yaml")
        if key not in known:
            raise UserInputError(f"--only {name}: unknown row; expected Table I names such as RG-N-3-2-32 "
                                 f"({', '.join(rows())})")
        picked.append(known[key])
    return picked


def _command(args: list[str]) -> str:
    return "python -m graphmatic_pl " + " ".join(shlex.quote(a) for a in args)


def _run(args: list[str], log: Path) -> float:
    start = time.perf_counter()
    with open(log, "a") as out:
        out.write(f"\n$ {_command(args)}\n")
        out.flush()
        code = subprocess.run([sys.executable, "-m", "graphmatic_pl", *args], stdout=out, stderr=subprocess.STDOUT)
    if code.returncode != 0:
        raise UserInputError(f"'{_command(args[:3])} ...' failed with exit code {code.returncode}; see {log}")
    return time.perf_counter() - start


def run_row(row: str, scale: str, runs: Path, extra: Sequence[str] = ()) -> dict[str, Any]:
    """Fit and test one row (or finish what an earlier run left); returns its ``row.json`` record."""
    folder = runs / scale / row.lower()
    folder.mkdir(parents=True, exist_ok=True)
    record_path = folder / "row.json"
    record = json.loads(record_path.read_text()) if record_path.is_file() else {}
    config = row.lower()
    logger = [f"--trainer.logger.init_args.save_dir={runs / scale}", f"--trainer.logger.init_args.name={config}"]
    overrides = [*row_overrides(row, scale), *extra, "--trainer.enable_progress_bar=false"]
    fit = ["fit", "--config", config, *overrides, *logger, "--trainer.logger.init_args.version=version_0",
           "--test_after_fit=false"]
    record.update(row=row, scale=scale, config=f"configs/{config}.yaml", overrides=overrides,
                  command=f"python -m graphmatic_pl reproduce --scale {scale} --only {row}", fit_command=_command(fit))
    log = folder / "log.txt"
    last = folder / "version_0" / "checkpoints" / "last.ckpt"
    if "fit_seconds" not in record:
        resume = [f"--ckpt_path={last}"] if last.is_file() else []
        if resume:
            print(f"{row}: resuming the fit from {last}", flush=True)
            # The killed attempt's time up to its last checkpoint counts; what came after is done again.
            started = record.pop("fit_attempt_started", None)
            if started is not None:
                record["fit_seconds_before_resume"] = (record.get("fit_seconds_before_resume", 0.0)
                                                       + max(0.0, last.stat().st_mtime - started))
        record["fit_attempt_started"] = time.time()
        write_json(record, record_path)
        seconds = _run([*fit, *resume], log)
        del record["fit_attempt_started"]
        record["fit_seconds"] = record.get("fit_seconds_before_resume", 0.0) + seconds
        record["resumed"] = bool(resume) or record.get("resumed", False)
        record.update(_fit_summary(folder / "version_0"))
        write_json(record, record_path)
    from graphmatic_pl.trainer_cli import best_checkpoint

    best = best_checkpoint(folder / "version_0")
    record["best_checkpoint"] = str(best)
    splits = record.setdefault("splits", {})
    for split in SPLITS:
        if split in splits:
            continue
        test = ["test", "--config", config, *overrides, *logger, f"--trainer.logger.init_args.version=test_{split}",
                f"--ckpt_path={best}", f"--split={split}"]
        seconds = _run(test, log)
        metrics = json.loads((folder / f"test_{split}" / "metrics.json").read_text())[split]
        splits[split] = {**metrics, "test_seconds": seconds}
        write_json(record, record_path)
    return record


def export_figures(row: str, scale: str, runs: Path, results: Path) -> list[Path]:
    """Run ``analyze`` on a row's extrapolation test and copy its figures to ``figures/<scale>/<row>/`` beside
    the report; returns the copies."""
    import shutil

    from graphmatic_pl.analyze import analyze

    source = runs / scale / row.lower() / "test_extrapolation"
    if not (source / "analysis.json").is_file():
        analyze(source)
    target = results.parent / "figures" / scale / row.lower()
    target.mkdir(parents=True, exist_ok=True)
    copies = []
    for name in FIGURES:
        if (source / f"{name}.png").is_file():
            copies.append(Path(shutil.copy2(source / f"{name}.png", target / f"{name}.png")))
    return copies


def _fit_summary(version: Path) -> dict[str, Any]:
    import torch

    state = torch.load(version / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    stop = next((v for k, v in state["callbacks"].items() if k.startswith("EarlyStopping")), {})
    best = next((v for k, v in state["callbacks"].items() if k.startswith("ModelCheckpoint")), {})
    return {"epochs": int(state["epoch"]) + 1, "early_stopped": bool(stop.get("stopped_epoch", 0)),
            "best_early_stop_loss": float(best["best_model_score"]) if best.get("best_model_score") is not None
            else None}


def _pm(figures: dict[str, float] | None, key: str) -> str:
    """``mean ± std`` of ``key`` (``–`` where the paper reports nothing)."""
    return "–" if figures is None else f"{figures[key + '_mean']:.1f} ± {figures[key + '_std']:.1f}"


def _fmt(value: float | None, digits: int = 4) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _span(values: list[float], digits: int) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "–"
    low, high = min(values), max(values)
    if round(low, digits) == round(high, digits):
        return f"{low:.{digits}f}"
    return f"{low:.{digits}f} to {high:.{digits}f}"


def _reading(mine: list[dict], one: dict, two: dict) -> list[str]:
    """The tables summarised per group of rows (mode x 3 or 5-6 DOF), every figure computed from them."""
    lines = ["### Reading the tables", "",
             "Per group of rows, ranges over the group (test = extrapolation configuration):", "",
             "| group | rows | test R² | paper | test loss / baseline's | paper's / our baseline's "
             "| test position (cm) | paper | baseline test position (cm) | rows beating the baseline's test position |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    groups: dict[str, list[dict]] = {}
    for r in mine:
        mode, _, dof = r["row"].split("-")[:3]
        groups.setdefault(f"{mode}, {'3 DOF' if dof == '3' else '5-6 DOF'}", []).append(r)
    for name, group in groups.items():
        test = [r["splits"]["extrapolation"] for r in group]
        paper2 = [two.get(r["row"]) or {} for r in group]
        beats = sum(t["pos_err_cm_mean"] < t["baseline_pos_err_cm_mean"] for t in test)
        ratio = [t["loss"] / t["baseline_loss"] for t in test]
        paper_ratio = [one[r["row"]]["test_loss"] / t["baseline_loss"] for r, t in zip(group, test)]
        lines.append(f"| {name} | {len(group)} | {_span([t['r2'] for t in test], 4)} "
                     f"| {_span([one[r['row']]['test_r2'] for r in group], 4)} "
                     f"| {_span(ratio, 3)} | {_span(paper_ratio, 3)} "
                     f"| {_span([t['pos_err_cm_mean'] for t in test], 1)} "
                     f"| {_span([p.get('test_pos_cm_mean') for p in paper2], 1)} "
                     f"| {_span([t['baseline_pos_err_cm_mean'] for t in test], 1)} | {beats} of {len(group)} |")
    lines += ["", "\"test loss / baseline's\": 1 means the model adds nothing to its baseline. For RG the baseline's "
              "loss is the variance of the reference noise, (10 deg)² / 3 = 0.0102 rad², the same in the paper's "
              "setup, so the paper's test loss divided by it compares directly; for DE the baseline (the circular "
              "mean of the training split) depends on the data only.", ""]
    return lines


def write_results(runs: Path, path: Path) -> None:
    """Collect every finished row of every scale under ``runs`` into the markdown report at ``path``."""
    one, two = table1(), table2()
    records = []
    for scale in SCALES:
        for row in rows():
            record_path = runs / scale / row.lower() / "row.json"
            if record_path.is_file():
                record = json.loads(record_path.read_text())
                if all(s in record.get("splits", {}) for s in SPLITS):
                    records.append(record)
    lines = ["# Results: the paper's Tables I and II, reproduced", "",
             "Generated by `python -m graphmatic_pl reproduce` from the rows' `row.json` files; do not edit by hand.",
             "Every figure of ours is computed from the `predictions.parquet` of the row's test run.", ""]
    for scale in SCALES:
        mine = [r for r in records if r["scale"] == scale]
        if not mine:
            continue
        lines += [f"## Scale `{scale}`", "", f"{SCALES[scale]['about']}.", "",
                  "### Table I: loss (MSE of the joint angles, rad²) and R²", "",
                  "\"train\" is the early-stop split (the 20 % of the training configurations' samples held out), "
                  "\"test\" the extrapolation configuration, both for the best checkpoint. The baseline is "
                  "theta_ref itself (RG) or the per-joint circular mean of the training split (DE).", "",
                  "| row | train loss | paper | train R² | paper | test loss | paper | test R² | paper "
                  "| baseline test loss | baseline test R² |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in mine:
            p, s = one[r["row"]], r["splits"]
            lines.append(f"| {r['row']} | {_fmt(s['early_stop']['loss'])} | {p['train_loss']:.4f} "
                         f"| {_fmt(s['early_stop']['r2'])} | {p['train_r2']:.4f} | {_fmt(s['extrapolation']['loss'])} "
                         f"| {p['test_loss']:.4f} | {_fmt(s['extrapolation']['r2'])} | {p['test_r2']:.4f} "
                         f"| {_fmt(s['extrapolation'].get('baseline_loss'))} "
                         f"| {_fmt(s['extrapolation']['baseline_r2'])} |")
        lines += ["", "### Table II: position (cm) and orientation (deg) errors, mean ± std", "",
                  "Orientation is the paper's Euler measure; the geodesic angle and the baseline's errors are "
                  "beside it (the paper reports neither). Validation: unseen link lengths inside the training "
                  "range; test: the extrapolation configuration.", "",
                  "| row | val position | paper | val orientation | paper | test position | paper "
                  "| test orientation | paper | test geodesic | baseline test position | baseline test orientation |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in mine:
            v, t, p = r["splits"]["validation"], r["splits"]["extrapolation"], two.get(r["row"])
            lines.append(f"| {r['row']} | {_pm(v, 'pos_err_cm')} | {_pm(p, 'val_pos_cm')} "
                         f"| {_pm(v, 'orn_err_deg')} | {_pm(p, 'val_orn_deg')} | {_pm(t, 'pos_err_cm')} "
                         f"| {_pm(p, 'test_pos_cm')} | {_pm(t, 'orn_err_deg')} | {_pm(p, 'test_orn_deg')} "
                         f"| {_pm(t, 'geo_err_deg')} | {_pm(t, 'baseline_pos_err_cm')} "
                         f"| {_pm(t, 'baseline_orn_err_deg')} |")
        lines += ["", *_reading(mine, one, two)]
        lines += ["### Runs", "", "| row | command | overrides of the bundled config | epochs | early stopped "
                  "| fit wall time | tests wall time |", "|---|---|---|---|---|---|---|"]
        for r in mine:
            tests = sum(s.get("test_seconds", 0.0) for s in r["splits"].values())
            overrides = " ".join(o for o in r["overrides"] if "progress_bar" not in o) or "–"
            lines.append(f"| {r['row']} | `{r['command']}` | `{overrides}` | {r['epochs']} "
                         f"| {'yes' if r.get('early_stopped') else 'no'} | {r['fit_seconds'] / 60:.1f} min "
                         f"| {tests / 60:.1f} min |")
        lines.append("")
        shown = [r for r in mine if (path.parent / "figures" / scale / r["row"].lower()).is_dir()]
        if shown:
            lines += ["### The 5 % worst samples of the extrapolation configuration", "",
                      "`python -m graphmatic_pl analyze runs/reproduce/<scale>/<row>/test_extrapolation` "
                      "(`docs/analysis.md` explains the 3-DOF orientation outliers).", ""]
            for r in shown:
                folder = path.parent / "figures" / scale / r["row"].lower()
                lines += [f"#### {r['row']}", ""]
                lines += [f"![{name}](figures/{scale}/{r['row'].lower()}/{name}.png)" for name in FIGURES
                          if (folder / f"{name}.png").is_file()]
                lines.append("")
    missing = [f"{scale}/{row}" for scale in ("cpu",) for row in rows()
               if not any(r["scale"] == scale and r["row"] == row for r in records)]
    if missing:
        lines += ["## Not yet run", "", ", ".join(missing), ""]
    if not any(r["scale"] == "paper" for r in records):
        lines += ["## Scale `paper`", "",
                  "No row has run at the paper's scale yet: `python -m graphmatic_pl reproduce --scale paper` "
                  "trains every row at the paper's settings (5, 10 or 20 M samples a row, up to 1000 epochs: "
                  "work for a GPU) "
                  "and adds them here, marked as such.", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)


def _parser() -> argparse.ArgumentParser:
    from graphmatic_pl.cli import _OneLineParser

    parser = _OneLineParser(prog="python -m graphmatic_pl reproduce",
                            description="Train and test every row of the paper's Table I; write docs/results.md.",
                            formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--scale", choices=list(SCALES), default="cpu",
                        help="; ".join(f"{k}: {v['about']}" for k, v in SCALES.items()))
    parser.add_argument("--only", nargs="+", default=None, metavar="ROW", help="rows to run, e.g. RG-N-3-2-32")
    parser.add_argument("--runs", type=Path, default=Path("runs/reproduce"), help="where the rows' runs go")
    parser.add_argument("--results", type=Path, default=Path("docs/results.md"), help="the report to write")
    parser.add_argument("--dry-run", action="store_true", help="print the rows' commands, run nothing")
    return parser


def reproduce_main(argv: Sequence[str]) -> int:
    """Run ``reproduce`` with command-line arguments ``argv``; returns the exit code."""
    args = _parser().parse_args(list(argv))
    picked = _resolve_rows(args.only)
    if args.dry_run:
        for row in picked:
            print(f"{row}: python -m graphmatic_pl fit --config {row.lower()} "
                  f"{' '.join(row_overrides(row, args.scale))}")
        return 0
    for k, row in enumerate(picked, 1):
        start = time.perf_counter()
        print(f"[{k}/{len(picked)}] {row} ({args.scale})", flush=True)
        record = run_row(row, args.scale, args.runs)
        if row in FIGURE_ROWS:
            export_figures(row, args.scale, args.runs, args.results)
        write_results(args.runs, args.results)
        t = record["splits"]["extrapolation"]
        print(f"[{k}/{len(picked)}] {row}: {record['epochs']} epochs, extrapolation R² {t['r2']:.4f}, "
              f"position {t['pos_err_cm_mean']:.2f} cm ({time.perf_counter() - start:.0f} s)", flush=True)
    print(f"results written to {args.results}")
    return 0
