"""The paper's grid: every row of its Table I at a scale, each row's record committed beside the report.

A row is the bundled config of its name (``configs/rg-n-3-2-32.yaml`` ...) read before the scale's overlay for
its family (``configs/scales/<scale>-dof3.yaml`` ...), run by :func:`graphmatic_pl.experiments.runner.run_experiment`
in ``<runs>/<scale>/<row>/``. Its record (settings as they ran, metrics, timings, and how each was obtained)
is written to ``<records>/<scale>/<row>.json`` after every stage: the records are small and committed
(``docs/results/``), so that :mod:`graphmatic_pl.experiments.report` rebuilds ``docs/results.md`` on any machine,
and rerunning one row replaces that row's record alone.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from graphmatic_pl.config_files import bundled_config
from graphmatic_pl.data.datamodule import SPLITS  # every row is tested on every split
from graphmatic_pl.data.storage import write_json
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.experiments.runner import Experiment, run_experiment
from graphmatic_pl.paper import table1

__all__ = ["SCALES", "SPLITS", "rows", "OURS", "all_rows", "resolve_rows", "row_experiment", "run_row", "read_records",
           "record_path", "rescore_baselines", "FIGURE_ROWS", "FIGURES"]

#: Rows whose extrapolation analysis (``analyze``) is copied next to the report and shown in it.
FIGURE_ROWS = ("RG-N-3-2-32", "RG-N-6-4-35", "DE-N-6-4-35")
#: Figures of each such row, as ``analyze`` names them.
FIGURES = ("worst_position_hist", "worst_orientation_hist", "worst_positions", "worst_orientation_theta23",
           "euler_vs_geodesic")
#: Scales by name: what they mean, and the overlay of each family (a bundled config under ``configs/scales/``).
SCALES: dict[str, dict[str, Any]] = {
    "paper": {
        "about": "the paper's settings: every row's bundled config as it is (0.5 M / 1 M / 2 M samples per "
                 "configuration for 3 / 5 / 6 DOF, batch 5000, up to 1000 epochs)",
        "overlays": {"dof3": "scales/paper.yaml", "dof5": "scales/paper.yaml", "dof6": "scales/paper.yaml"},
    },
    "cpu": {
        "about": "3-DOF rows at the paper's data size (500,000 samples per configuration) with the one-cycle "
                 "schedule over 20 epochs (14,400 steps, the step count of the schedule study's best horizon); "
                 "5- and 6-DOF rows at 100,000 samples per configuration (1/10 and 1/20 of the paper's) over 30 "
                 "epochs; phi_e in float32; everything else as the bundled configs, so that the paper's 20 rows take "
                 "about 3 hours on 2 CPU cores (3.06 h, the sum of their records' fit and test times) (overlays "
                 "`configs/scales/cpu-dof3.yaml`, `cpu-dof5.yaml`, `cpu-dof6.yaml`)",
        "overlays": {"dof3": "scales/cpu-dof3.yaml", "dof5": "scales/cpu-dof5.yaml", "dof6": "scales/cpu-dof6.yaml"},
    },
}


#: Our rows beyond the paper's (``docs/models.md``): each the bundled config of its name (``configs/ours-*.yaml``),
#: run at a scale like the paper's rows and reported beside them under the same columns, without paper figures.
OURS = ("OURS-RG-N-3-FB3", "OURS-DE-F-3-FK", "OURS-DE-F-3-FK-64", "OURS-RG-N-5-FB3", "OURS-DE-N-5-FK",
        "OURS-RG-N-6-FB3", "OURS-RG-N-6-FB3-70", "OURS-DE-N-6-FK")


def rows() -> list[str]:
    """The 20 rows of the paper's Table I, in its order (DE before RG, as printed)."""
    return list(table1())


def all_rows() -> list[str]:
    """The paper's rows, then ours (:data:`OURS`)."""
    return [*rows(), *OURS]


def resolve_rows(only: Sequence[str] | None) -> list[str]:
    """Rows named by ``--only`` (any case, ``.yaml`` allowed), in the order given; the paper's 20 rows when empty
    (ours run when named)."""
    known = {r.lower(): r for r in all_rows()}
    if not only:
        return rows()
    picked = []
    for name in only:
        key = name.lower().removesuffix(".yaml")
        if key not in known:
            raise UserInputError(f"--only {name}: unknown row; expected Table I names such as RG-N-3-2-32 "
                                 f"({', '.join(rows())}) or ours ({', '.join(OURS)})")
        picked.append(known[key])
    return picked


def _family(row: str) -> str:
    """``dof<n>`` of a row's name: its first all-digit part (``RG-N-3-2-32``, ``OURS-RG-N-6-FB3``)."""
    return f"dof{next(part for part in row.split('-') if part.isdigit())}"


def row_experiment(row: str, scale: str, extra: Sequence[str] = ()) -> Experiment:
    """The experiment of one row at one scale: its bundled config, then the scale's overlay for its family."""
    if scale not in SCALES:
        raise UserInputError(f"--scale {scale}: expected one of {', '.join(SCALES)}")
    overlay = SCALES[scale]["overlays"][_family(row)]
    configs = (row.lower(), str(bundled_config(overlay)))
    return Experiment(name=row.lower(), configs=configs, overrides=tuple(extra), splits=SPLITS,
                      recorded_configs=(f"configs/{row.lower()}.yaml", f"configs/{overlay}"))


def record_path(records: Path, scale: str, row: str) -> Path:
    """Where a row's committed record lives: ``<records>/<scale>/<row>.json``."""
    return records / scale / f"{row.lower()}.json"


def run_row(row: str, scale: str, runs: Path, records: Path, extra: Sequence[str] = (),
            command: str | None = None) -> dict[str, Any]:
    """Fit and test one row (or finish what an earlier run left); returns its record, also written to
    :func:`record_path`.

    The record keeps ``command``, the command that ran (``reproduce`` passes its own command line; default:
    ``None``, the command that reruns this row alone), and ``rerun``, the command that reruns this row alone.

    The record in ``runs`` is the working copy (it survives a kill); the committed one is replaced by it after
    every stage, so a row rerun with ``--only`` replaces that row's record and no other.
    """
    folder = runs / scale / row.lower()
    committed = record_path(records, scale, row)
    working = folder / "record.json"
    record = json.loads(working.read_text()) if working.is_file() else {}
    rerun = f"python -m graphmatic_pl reproduce --scale {scale} --only {row}"
    record.update(row=row, scale=scale, provenance="measured", command=command or rerun, rerun=rerun)

    def save(r: dict[str, Any]) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        write_json(r, working)
        if "seconds" in r.get("fit", {}):
            committed.parent.mkdir(parents=True, exist_ok=True)
            write_json(r, committed)

    return run_experiment(row_experiment(row, scale, extra), folder, record=record, save=save)


def read_records_file(path: Path) -> dict[str, Any]:
    """One row record; a damaged one is one line naming it."""
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise UserInputError(f"row record '{path}' is not readable JSON ({err}); rerun its row with --only or "
                             "restore the file") from None


def export_figures(row: str, scale: str, runs: Path, results: Path) -> list[Path]:
    """Run ``analyze`` on a row's extrapolation test and copy its figures to ``figures/<scale>/<row>/`` beside
    the report; returns the copies."""
    import shutil

    from graphmatic_pl.analyze import ANALYSIS, analyze
    from graphmatic_pl.run_folder import evaluation_folder

    source = evaluation_folder(runs / scale / row.lower() / "version_0", "test", "extrapolation")
    if not source.is_dir() and (runs / scale / row.lower() / "test_extrapolation").is_dir():
        source = runs / scale / row.lower() / "test_extrapolation"  # a row tested before tests went into eval/
    figures = source / ANALYSIS
    if not (figures / "analysis.json").is_file():
        analyze(source)
    target = results.parent / "figures" / scale / row.lower()
    target.mkdir(parents=True, exist_ok=True)
    return [Path(shutil.copy2(figures / f"{name}.png", target / f"{name}.png")) for name in FIGURES
            if (figures / f"{name}.png").is_file()]


def read_records(records: Path) -> list[dict[str, Any]]:
    """Every committed row record under ``records``, scales in :data:`SCALES` order and rows in Table I order, then
    ours; a damaged record is one line naming it."""
    out = []
    for scale in SCALES:
        for row in all_rows():
            path = record_path(records, scale, row)
            if path.is_file():
                out.append(read_records_file(path))
    return out


def _data_settings(experiment: Experiment) -> dict[str, Any]:
    """The ``data:`` settings of an experiment's configs, later configs overriding earlier ones."""
    import yaml

    data: dict[str, Any] = {}
    for config in experiment.configs:
        data.update((yaml.safe_load(bundled_config(config).read_text()) or {}).get("data") or {})
    for arg in experiment.overrides:
        if arg.startswith("--data.") and "=" in arg:
            key, value = arg[len("--data."):].split("=", 1)
            data[key] = yaml.safe_load(value)
    return data


_RESCORED: dict[str, dict[str, dict[str, float]]] = {}


def rescore_baselines(record: dict[str, Any], root: str = "data") -> dict[str, Any]:
    """Recompute the baseline figures of every split of a row record from the data alone (no model): the
    baselines do not depend on the model, so a record whose model figures were kept can get the baselines of
    today's measures. Generates the row's dataset if it is missing. Returns the record, updated in place."""
    from graphmatic_pl.data.datamodule import GraphMaticDataModule
    from graphmatic_pl.metrics.summaries import baseline_constants, baseline_metrics

    settings = {**_data_settings(row_experiment(record["row"], record["scale"])), "root": root}
    # The baselines depend on the data and the mode only (not on connectivity, edges or the model).
    key = json.dumps({k: v for k, v in settings.items() if k not in ("connectivity", "edge_features", "batch_size")},
                     sort_keys=True)
    if key not in _RESCORED:
        data = GraphMaticDataModule(**settings)
        data.prepare_data()
        constants, figures_of = None, {}
        for split in SPLITS:
            data.hparams.test_split = split
            data.setup("test")
            samples = data.split_samples(split)
            if "theta_ref" in samples:
                paper = wrapped = samples["theta_ref"].double()
            else:
                constants = constants or baseline_constants(data.train_targets(), data.spec().family.prismatic)
                paper, wrapped = constants
            tables = data.graphs(split).chain_tables()
            figures_of[split] = baseline_metrics(samples["theta"], samples["pose"], samples["config_id"], tables,
                                                 paper, wrapped)[0]
        _RESCORED[key] = figures_of
    for split, figures in record["splits"].items():
        for name in [k for k in figures if k.startswith("baseline_")]:
            del figures[name]
        figures.update(_RESCORED[key][split])
    record["baselines_how"] = ("recomputed from the data by `python -m graphmatic_pl reproduce --scale "
                               f"{record['scale']} --rescore-baselines` (no model needed)")
    return record
