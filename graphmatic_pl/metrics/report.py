"""What an evaluated split leaves behind: its printed table, ``metrics.json``, ``predictions.parquet`` and its
TensorBoard hyperparameters and figure.

The evaluation's folder is the caller's to choose (:class:`graphmatic_pl.metrics.PoseMetrics` writes into its
trainer's ``log_dir``, which the command line puts in ``<fit>/eval/<command>-<split>/``:
:mod:`graphmatic_pl.run_folder`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from graphmatic_pl.data.storage import write_json, write_parquet
from graphmatic_pl.metrics.summaries import ERRORS, STATS, WORSE

__all__ = ["format_table", "write_metrics", "write_predictions", "log_hyperparameters", "log_figures", "METRICS",
           "PREDICTIONS"]

#: File names of a split's figures and of its per-sample predictions in an evaluation's folder.
METRICS = "metrics.json"
PREDICTIONS = "predictions.parquet"


def format_table(split: str, metrics: dict[str, float], baseline: str | None = None) -> str:
    """The metrics of one split as a fixed-width text table, each error with its baseline's row below, and, where
    the baseline is the model's reference (RG), the share of samples the model made worse than it."""
    lines = [f"{split}: {int(metrics.get('samples', 0)):,} samples"
             + (f"; baseline: {baseline}" if baseline and "baseline_r2" in metrics else ""),
             f"{'joint angles':<18}{'R²':>10}{'loss rad²':>12}" + (f"{'baseline R²':>14}{'loss rad²':>12}"
                                                                   if "baseline_r2" in metrics else "")]
    for label, suffix in (("paper's measure", ""), ("wrapped", "_wrapped")):
        if f"r2{suffix}" not in metrics:
            continue
        line = f"{label:<18}{metrics[f'r2{suffix}']:>10.5f}{metrics[f'loss{suffix}']:>12.5f}"
        if f"baseline_r2{suffix}" in metrics:
            line += f"{metrics[f'baseline_r2{suffix}']:>14.5f}{metrics[f'baseline_loss{suffix}']:>12.5f}"
        lines.append(line)
    lines.append(f"{'pose error':<18}" + "".join(f"{s:>10}" for s in STATS))
    for name in ERRORS:
        lines.append(f"{name:<18}" + "".join(f"{metrics[f'{name}_{s}']:>10.3f}" for s in STATS))
        if f"baseline_{name}_mean" in metrics:
            lines.append(f"{'  baseline':<18}" + "".join(f"{metrics[f'baseline_{name}_{s}']:>10.3f}" for s in STATS))
    if all(f"{name}_worse_than_ref_pct" in metrics for name in WORSE):
        shares = [metrics[f"{name}_worse_than_ref_pct"] for name in WORSE]
        lines.append(f"worse than {baseline or 'the reference'}: position {shares[0]:.1f} %, Euler {shares[1]:.1f} %, "
                     f"geodesic {shares[2]:.1f} % of the samples")
    return "\n".join(lines)


def write_metrics(split: str, metrics: dict[str, float], folder: Path) -> Path:
    """Write ``metrics`` as the ``split`` entry of ``folder/metrics.json``, beside the file's other splits (a
    damaged file is replaced); returns its path."""
    path = Path(folder) / METRICS
    try:
        existing = json.loads(path.read_text()) if path.is_file() else {}
    except (OSError, json.JSONDecodeError):
        existing = {}  # a damaged file from an earlier run is replaced
    existing = existing if isinstance(existing, dict) else {}
    existing[split] = metrics
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(existing, path)
    return path


def write_predictions(batches: Iterable, folder: Path) -> Path:
    """Write the record batches of :func:`graphmatic_pl.metrics.summaries.predictions_table` to
    ``folder/predictions.parquet``; returns its path."""
    path = Path(folder) / PREDICTIONS
    path.parent.mkdir(parents=True, exist_ok=True)
    write_parquet(batches, path)
    return path


def log_hyperparameters(logger, hparams: dict[str, Any], split: str, metrics: dict[str, float]) -> None:
    """Log the run's hyperparameters with the split's final figures (``hparam/<split>/<key>``), where the logger
    takes them."""
    if logger is not None and hasattr(logger, "log_hyperparams"):
        logger.log_hyperparams(hparams, {f"hparam/{split}/{k}": v for k, v in metrics.items()})


def log_figures(logger, split: str, metrics: dict[str, float], step: int) -> None:
    """A bar chart of the error statistics, model beside baseline, in TensorBoard's Images tab."""
    experiment = getattr(logger, "experiment", None)
    if experiment is None or not hasattr(experiment, "add_figure"):
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats = ("mean", "median", "p95", "max")
    x = np.arange(len(stats))
    fig, axes = plt.subplots(1, len(ERRORS), figsize=(12, 3.2))
    for ax, name in zip(axes, ERRORS):
        ax.bar(x - 0.2, [metrics[f"{name}_{s}"] for s in stats], 0.4, color="#4c72b0", label="model")
        if f"baseline_{name}_mean" in metrics:
            ax.bar(x + 0.2, [metrics[f"baseline_{name}_{s}"] for s in stats], 0.4, color="#bbbbbb",
                   label="baseline")
        ax.set_xticks(x, stats)
        ax.set_title(name)
    axes[0].legend()
    fig.suptitle(f"{split}: pose errors")
    fig.tight_layout()
    experiment.add_figure(f"{split}/pose_errors", fig, global_step=step)
    plt.close(fig)
