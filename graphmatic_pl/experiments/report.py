"""``docs/results.md`` from the committed row records (:mod:`graphmatic_pl.experiments.grid`): the paper's Tables I and
II beside ours, the baselines, and per row how every figure was obtained. Writing the report runs nothing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from graphmatic_pl.experiments.grid import FIGURES, SCALES, read_records, rows
from graphmatic_pl.paper import table1, table2

__all__ = ["write_results", "PAPER_REACH_M"]

#: The longest chain the paper's tables allow (sum of the link-length maxima of Tables III-V, m): its
#: extrapolation chain is at most this long, so its position error as a share of reach is at least the
#: share of this (``docs/results.md`` marks those figures as lower bounds).
PAPER_REACH_M = {"3": 0.60 + 0.36 + 0.20, "5": 0.60 + 0.36 + 0.20 + 0.13 + 0.08,
                 "6": 0.60 + 0.36 + 0.20 + 0.13 + 0.08 + 0.05}


def _pm(figures: dict[str, float] | None, key: str, digits: int = 1) -> str:
    if not figures or f"{key}_mean" not in figures or f"{key}_std" not in figures:
        return "–"
    return f"{figures[key + '_mean']:.{digits}f} ± {figures[key + '_std']:.{digits}f}"


def _fmt(value: float | None, digits: int = 4) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _span(values: list[float | None], digits: int) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "–"
    low, high = min(values), max(values)
    if round(low, digits) == round(high, digits):
        return f"{low:.{digits}f}"
    return f"{low:.{digits}f} to {high:.{digits}f}"


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a / b


#: How a fit's time was taken when nothing else is to be said of it (``fit.seconds_how`` of a record).
PLAIN_TIMING = "measured: the wall time of the fit command"


def _mark(record: dict[str, Any]) -> str:
    return "" if record.get("provenance") == "measured" else " †"


def _reading(mine: list[dict], one: dict, two: dict) -> list[str]:
    lines = ["### Reading the tables", "",
             "Per group of rows, ranges over the group (test = extrapolation configuration; loss and R² in the "
             "paper's measure, each ratio against the baseline of that measure):", "",
             "| group | rows | test R² | paper | test loss / baseline's | paper's / our baseline's "
             "| test position (% of reach) | paper (lower bound) | baseline test position (% of reach) "
             "| rows beating the baseline's test position |", "|---|---|---|---|---|---|---|---|---|---|"]
    groups: dict[str, list[dict]] = {}
    for r in mine:
        mode, _, dof = r["row"].split("-")[:3]
        groups.setdefault(f"{mode}, {'3 DOF' if dof == '3' else '5-6 DOF'}", []).append(r)
    for name, group in groups.items():
        test = [r["splits"]["extrapolation"] for r in group]
        beats = sum(t["pos_err_cm_mean"] < t["baseline_pos_err_cm_mean"] for t in test)
        paper_share = [two[r["row"]]["test_pos_cm_mean"] / PAPER_REACH_M[r["row"].split("-")[2]]
                       if r["row"] in two else None for r in group]
        ratio = [_ratio(t["loss"], t["baseline_loss"]) for t in test]
        paper_ratio = [_ratio(one[r["row"]]["test_loss"], t["baseline_loss"]) for r, t in zip(group, test)]
        share = [t.get("pos_err_reach_pct_mean") for t in test]
        base_share = [t.get("baseline_pos_err_reach_pct_mean") for t in test]
        lines.append(f"| {name} | {len(group)} | {_span([t['r2'] for t in test], 4)} "
                     f"| {_span([one[r['row']]['test_r2'] for r in group], 4)} | {_span(ratio, 3)} "
                     f"| {_span(paper_ratio, 3)} | {_span(share, 1)} | {_span(paper_share, 1)} "
                     f"| {_span(base_share, 1)} | {beats} of {len(group)} |")
    lines += ["", "\"test loss / baseline's\": 1 means the model adds nothing to its baseline. For RG the baseline is "
              "theta_ref, whose loss is the variance of the reference noise, (10 deg)² / 3 = 0.0102 rad², the same in "
              "the paper's setup, so the paper's test loss divided by it compares directly; for DE the baseline "
              "depends on the data only. The paper's position as a share of reach divides its test position by the "
              "longest chain its tables allow (116, 137, 142 cm for 3, 5, 6 DOF): a lower bound of its share.", ""]
    return lines


#: The shares of samples an RG model made worse than theta_ref (``metrics.json``, since issue 21), by error.
WORSE = {"position": "pos_err_cm_worse_than_ref_pct", "Euler": "orn_err_deg_worse_than_ref_pct",
         "geodesic": "geo_err_deg_worse_than_ref_pct"}


def _worse_than_reference(mine: list[dict]) -> list[str]:
    """The RG rows' shares of samples made worse than theta_ref, on validation and extrapolation."""
    rg = [r for r in mine if r["row"].removeprefix("OURS-").startswith("RG")]
    if not rg:
        return []
    lines = ["### RG: samples made worse than theta_ref", "",
             "The share of samples whose error under the model is above theta_ref's own (`metrics.json`'s "
             "`<error>_worse_than_ref_pct`, `docs/metrics.md`); – where the record predates it (issue 21): those "
             "rows' predictions are not kept, so it cannot be recomputed from the record. Feedback rows (`-FB3`) "
             "recorded before issue 21 were trained on the last round's loss alone and predict without the "
             "accept-if-better guard; their `rerun` trains and predicts with both (`docs/models.md`).", "",
             "| row | " + " | ".join(f"{split} {name}" for split in ("val", "test") for name in WORSE) + " |",
             "|---|" + "---|" * (2 * len(WORSE))]
    for r in rg:
        cells = [_fmt(r["splits"][split].get(key), 1) for split in ("validation", "extrapolation")
                 for key in WORSE.values()]
        lines.append(f"| {r['row']}{_mark(r)} | " + " | ".join(f"{c} %" if c != "–" else c for c in cells) + " |")
    return lines


def _provenance(mine: list[dict]) -> list[str]:
    carried = [r["row"] for r in mine if r.get("provenance") != "measured"]
    lines = ["### Where the figures come from", "",
             "Every row has a record under `docs/results/<scale>/<row>.json`; this report is built from them alone "
             "(`python -m graphmatic_pl reproduce --report-only`). A record of a row that ran (`provenance: "
             "measured`) holds the metrics of its tests' `metrics.json` (each computed from the `predictions.parquet` "
             "beside it), its settings as they ran (configs, overrides, commands, library versions, CPU), and its "
             "timings with how each was taken.", ""]
    if carried:
        lines += [f"Rows marked † ({len(carried)} of {len(mine)}) were not rerun since the defects of issue 10 were "
                  "fixed: their model figures (loss, R², pose errors in cm and deg, fit and test times) are carried "
                  "over from the committed report of the grid run before (`docs/results.md` at commit da53546; its "
                  "runs were not kept), at the digits it printed. Their baseline figures are recomputed from the data "
                  "by `reproduce --rescore-baselines` (no model needed). Not available for them, because it needs the "
                  "model's predictions: the wrapped measure of the model, the position error as a share of reach "
                  "(mean ± std of the model), and, for 3-DOF rows, validation figures on the validation set as it is "
                  "now (the validation configurations of dof3 seed 0 were redrawn; the carried-over 3-DOF validation "
                  "columns are of the previous set). Their epochs run and end are derived from the best epoch the old "
                  "report printed (see Runs).", ""]
    return lines


def write_results(records: Path, path: Path) -> None:
    """Build the markdown report at ``path`` from the row records under ``records``."""
    one, two = table1(), table2()
    all_records = read_records(records)
    lines = ["# Results: the paper's Tables I and II, reproduced", "",
             "Written by `python -m graphmatic_pl reproduce` from the row records in `docs/results/`; rerun it, "
             "do not edit this file.", ""]
    # A row whose tests are still running (another reproduce writes its record after every stage) waits for them.
    unfinished = [r["row"] for r in all_records if not {"early_stop", "extrapolation"} <= set(r.get("splits", {}))]
    all_records = [r for r in all_records if r["row"] not in unfinished]
    if unfinished:
        lines += [f"Not reported yet, their tests unfinished: {', '.join(unfinished)}.", ""]
    for scale in SCALES:
        mine = [r for r in all_records if r["scale"] == scale]
        if not mine:
            continue
        lines += [f"## Scale `{scale}`", "", f"{SCALES[scale]['about']}.", "", *_provenance(mine),
                  "### Table I: loss (MSE of the joint angles, rad²) and R²", "",
                  "\"train\" is the early-stop split (the 20 % of the training configurations' samples held out), "
                  "\"test\" the extrapolation configuration, both for the best checkpoint. The paper's measure takes "
                  "the angles as numbers in [0, 2 pi), as the model is trained; its baseline is theta_ref (RG) or the "
                  "per-joint arithmetic mean of the training split (DE), the best constant under it. The wrapped "
                  "measure takes differences on the circle; its DE baseline is the per-joint least-squares constant on "
                  "the circle (`docs/metrics.md`).", "",
                  "| row | train loss | paper | train R² | paper | test loss | paper | test R² | paper "
                  "| baseline test loss | baseline test R² | test loss, wrapped | test R², wrapped "
                  "| baseline, wrapped: loss | R² |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in mine:
            p, s = one.get(r["row"], {}), r["splits"]
            e, t = s["early_stop"], s["extrapolation"]
            lines.append(f"| {r['row']}{_mark(r)} | {_fmt(e.get('loss'))} | {_fmt(p.get('train_loss'))} "
                         f"| {_fmt(e.get('r2'))} "
                         f"| {_fmt(p.get('train_r2'))} | {_fmt(t.get('loss'))} | {_fmt(p.get('test_loss'))} "
                         f"| {_fmt(t.get('r2'))} "
                         f"| {_fmt(p.get('test_r2'))} | {_fmt(t.get('baseline_loss'))} | {_fmt(t.get('baseline_r2'))} "
                         f"| {_fmt(t.get('loss_wrapped'))} | {_fmt(t.get('r2_wrapped'))} "
                         f"| {_fmt(t.get('baseline_loss_wrapped'))} | {_fmt(t.get('baseline_r2_wrapped'))} |")
        lines += ["", "### Table II: position (cm, and % of the configuration's reach) and orientation (deg) errors, "
                  "mean ± std", "",
                  "Orientation is the paper's Euler measure; the geodesic angle and the baseline's errors are beside "
                  "it (the paper reports neither). Reach is the sum of the configuration's link lengths. Validation: "
                  "unseen "
                  "link lengths inside the training min-max on every link, on chains no longer than the longest "
                  "training chain; test: the extrapolation configuration.", "",
                  "| row | val position | paper | val orientation | paper | test position | paper "
                  "| test position, % of reach | test orientation | paper | test geodesic | baseline test position "
                  "| baseline, % of reach | baseline test orientation |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in mine:
            v, t, p = r["splits"]["validation"], r["splits"]["extrapolation"], two.get(r["row"])
            lines.append(f"| {r['row']}{_mark(r)} | {_pm(v, 'pos_err_cm')} | {_pm(p, 'val_pos_cm')} "
                         f"| {_pm(v, 'orn_err_deg')} | {_pm(p, 'val_orn_deg')} | {_pm(t, 'pos_err_cm')} "
                         f"| {_pm(p, 'test_pos_cm')} | {_pm(t, 'pos_err_reach_pct')} | {_pm(t, 'orn_err_deg')} "
                         f"| {_pm(p, 'test_orn_deg')} | {_pm(t, 'geo_err_deg')} | {_pm(t, 'baseline_pos_err_cm')} "
                         f"| {_pm(t, 'baseline_pos_err_reach_pct')} | {_pm(t, 'baseline_orn_err_deg')} |")
        ours = [r["row"] for r in mine if r["row"] not in one]
        if ours:
            lines += ["", f"{', '.join(ours)}: ours, not rows of the paper (`docs/models.md` says what each changes; "
                      "configs `configs/<row>.yaml`), run at the same scale and scored the same way; the paper has no "
                      "figures for them (–)."]
        lines += ["", *_worse_than_reference(mine)]
        lines += ["", *_reading([r for r in mine if r["row"] in one], one, two)]
        lines += ["### Runs", "", "\"epochs run\" counts the epochs trained; \"ended by\" says what ended the fit: "
                  "early stopping (10 epochs without improvement of the early-stop loss) or the one-cycle horizon / "
                  "`trainer.max_epochs`.", "",
                  "| row | rerun alone with | configs and overrides as run | epochs run | ended by "
                  "| best epoch (from 0) | fit wall time "
                  "| tests wall time | CPU |", "|---|---|---|---|---|---|---|---|---|"]
        for r in mine:
            fit = r["fit"]
            tests = r.get("tests_seconds", sum(s.get("test_seconds", 0.0) for s in r["splits"].values()))
            settings = " ".join([*(f"--config {c}" for c in r.get("configs", [])), *r.get("overrides", [])])
            ended = "early stopping" if fit.get("early_stopped") else "horizon"
            how = "" if fit.get("seconds_how", PLAIN_TIMING) == PLAIN_TIMING else " ‡"
            rerun = r.get("rerun", r["command"])
            lines.append(f"| {r['row']}{_mark(r)} | `{rerun}` | `{settings}` | {fit.get('epochs_run', '–')} "
                         f"| {ended} | {fit.get('best_epoch', '–')} | {fit['seconds'] / 60:.1f} min{how} "
                         f"| {tests / 60:.1f} min | {r.get('environment', {}).get('cpu', '–')} |")
        # Every fit time that is not one plain measurement says how it was taken, row by row: resumed attempts,
        # other jobs on the cores (the records' notes added by hand).
        notes = [f"- ‡ {r['row']}: {r['fit']['seconds_how']}" for r in mine
                 if r["fit"].get("seconds_how", PLAIN_TIMING) != PLAIN_TIMING]
        notes += [f"- {n}" for n in sorted({r["fit"]["epochs_how"] for r in mine if r["fit"].get("epochs_how")})]
        # the command that ran, where it was not the row's rerun command (a record keeps both since issue 21)
        notes += [f"- {r['row']} ran as `{r['command']}`" for r in mine if r.get("rerun", r["command"]) != r["command"]]
        lines += ["", *notes, ""]
        shown = [r for r in mine if (path.parent / "figures" / scale / r["row"].lower()).is_dir()]
        if shown:
            lines += ["### The 5 % worst samples of the extrapolation configuration", "",
                      "`python -m graphmatic_pl analyze "
                      "runs/reproduce/<scale>/<row>/version_0/eval/test-extrapolation` "
                      "(`docs/analysis.md` explains the 3-DOF orientation outliers).", ""]
            for r in shown:
                folder = path.parent / "figures" / scale / r["row"].lower()
                lines += [f"#### {r['row']}{_mark(r)}", ""]
                lines += [f"![{name}](figures/{scale}/{r['row'].lower()}/{name}.png)" for name in FIGURES
                          if (folder / f"{name}.png").is_file()]
                lines.append("")
    missing = [row for row in rows() if not any(r["scale"] == "cpu" and r["row"] == row for r in all_records)]
    if missing:
        lines += ["## Not yet run at scale `cpu`", "", ", ".join(missing), ""]
    if not any(r["scale"] == "paper" for r in all_records):
        lines += ["## Scale `paper`", "",
                  "No row has run at the paper's scale yet: `python -m graphmatic_pl reproduce --scale paper` trains "
                  "every row at the paper's settings (5, 10 or 20 M samples a row, up to 1000 epochs: work for a GPU) "
                  "and adds them here.", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
