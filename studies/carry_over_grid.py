"""Row records of the cpu grid that ran before issue 10, carried over from the report it wrote.

That grid's runs were not kept (``runs/`` is not committed), so its model figures survive only in the committed
``docs/results.md`` of commit da53546. This script parses that report (``git show da53546:docs/results.md``)
into one record per row under ``docs/results/cpu/``, marked ``provenance: carried over`` and saying how each
figure was obtained; ``python -m graphmatic_pl reproduce --scale cpu --rescore-baselines`` then recomputes their
baselines from the data. A row rerun by ``reproduce --only ROW`` replaces its carried-over record.

    python studies/carry_over_grid.py [--commit da53546] [--records docs/results]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
from pathlib import Path

SOURCE = "docs/results.md at commit {commit} (the grid's runs were not kept)"
#: The one fit time of that grid not measured by the tool (its note of stop 8 says so).
BY_HAND = {"RG-F-3-2-22": "carried over, and not measured by the tool: entered by hand in that run's row.json after "
                          "an environment restart killed the fit (240 s of the killed attempt, read from its "
                          "TensorBoard events, plus 52 s after the resume)"}


def _table(lines: list[str], heading: str) -> list[list[str]]:
    start = next(i for i, line in enumerate(lines) if line.startswith(heading))
    rows, seen = [], False
    for line in lines[start + 1:]:
        if line.startswith("|"):
            seen = True
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if cells[0] not in ("row", "") and not set(cells[0]) <= {"-"}:
                rows.append(cells)
        elif seen:
            break
    return rows


def _pm(cell: str, key: str) -> dict[str, float]:
    mean, std = (float(v) for v in cell.split("±"))
    return {f"{key}_mean": mean, f"{key}_std": std}


def carry_over(report: str, commit: str) -> list[dict]:
    lines = report.splitlines()
    one = {r[0]: r for r in _table(lines, "### Table I")}
    two = {r[0]: r for r in _table(lines, "### Table II")}
    runs = {r[0]: r for r in _table(lines, "### Runs")}
    records = []
    for row, t1 in one.items():
        t2, run = two[row], runs[row]
        dof = row.split("-")[2]
        horizon = int(re.search(r"schedule_epochs=(\d+)", run[2]).group(1))
        best = int(run[3])  # that report's "epochs": last.ckpt's epoch + 1, and last.ckpt was the best epoch's
        fit_how = BY_HAND.get(row, "carried over: that report's fit wall time, printed to 0.1 min")
        records.append({
            "row": row, "scale": "cpu", "provenance": "carried over from " + SOURCE.format(commit=commit),
            "command": f"python -m graphmatic_pl reproduce --scale cpu --only {row}",
            "configs": [f"configs/{row.lower()}.yaml"],
            "overrides": run[2].strip("`").split(),
            "settings_note": "phi_e ran in float32, the default when that grid ran (model.message_precision: auto "
                             "came later; configs/scales/cpu-dof*.yaml pin it to 32)",
            "fit": {"seconds": float(run[5].split()[0]) * 60, "seconds_how": fit_how, "best_epoch": best - 1,
                    "epochs_run": horizon, "early_stopped": False,
                    "epochs_how": ("carried-over rows: that report's 'epochs' column was the best epoch (1-based); "
                                   "every row's best epoch was the horizon's last or last but one, and early stopping "
                                   "needs 10 epochs without improvement after the best, so each fit ran to its "
                                   "one-cycle horizon (20 epochs for 3 DOF, 30 for 5-6 DOF)")},
            "tests_seconds": float(run[6].split()[0]) * 60,
            "splits": {
                "early_stop": {"loss": float(t1[1]), "r2": float(t1[3])},
                "validation": {**_pm(t2[1], "pos_err_cm"), **_pm(t2[3], "orn_err_deg"),
                               **({"validation_set": "the dof3 validation set before its configurations 15-19 were "
                                                     "redrawn (issue 10)"} if dof == "3" else {})},
                "extrapolation": {"loss": float(t1[5]), "r2": float(t1[7]), **_pm(t2[5], "pos_err_cm"),
                                  **_pm(t2[7], "orn_err_deg"), **_pm(t2[9], "geo_err_deg")},
            },
        })
    return records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commit", default="da53546")
    parser.add_argument("--records", type=Path, default=Path("docs/results"))
    args = parser.parse_args()
    report = subprocess.run(["git", "show", f"{args.commit}:docs/results.md"], capture_output=True, text=True,
                            check=True).stdout
    for record in carry_over(report, args.commit):
        path = args.records / "cpu" / f"{record['row'].lower()}.json"
        if path.is_file() and json.loads(path.read_text()).get("provenance") == "measured":
            print(f"{record['row']}: kept the measured record {path}")
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=2) + "\n")
        print(f"{record['row']}: {path}")


if __name__ == "__main__":
    main()
