"""Shared by the studies: train a config through the real command line, test it, collect the figures.

Every run goes through the package's one experiment runner (:mod:`graphmatic_pl.experiments.runner`, the same
as ``reproduce``): a ``fit`` into ``runs/studies/<study>/<name>/version_0``, then ``test`` on more splits
beside it, resumed where it stopped when the study is rerun.
"""

from __future__ import annotations

from pathlib import Path

from graphmatic_pl.experiments.runner import Experiment, run_experiment

__all__ = ["fit_and_test", "add_scale_arguments", "scale_overrides"]


def add_scale_arguments(parser, samples: int, epochs: int) -> None:
    """The scale every training study takes: ``--samples`` per configuration and ``--epochs``."""
    parser.add_argument("--samples", type=int, default=samples, help="samples per configuration")
    parser.add_argument("--epochs", type=int, default=epochs, help="one-cycle horizon and maximum epochs")


def scale_overrides(samples: int, epochs: int) -> list[str]:
    """Command-line overrides of that scale: the samples, and one-cycle over ``epochs`` ending training there."""
    return [f"--data.samples_per_config={samples}", f"--model.schedule_epochs={epochs}",
            f"--trainer.max_epochs={epochs}"]


def fit_and_test(study: str, name: str, config: str, overrides: list[str], splits: tuple[str, ...],
                 runs: Path = Path("runs/studies")) -> dict:
    """Fit ``config`` with ``overrides``, test its best checkpoint on ``splits``; returns the figures.

    Returns:
        ``{"name", "epochs_run", "best_epoch", "early_stopped", "fit_seconds", "best_early_stop_loss",
        <split>: metrics}``.
    """
    experiment = Experiment(name=name, configs=(config,),
                            overrides=(*overrides, "--trainer.enable_progress_bar=false"), splits=splits)
    record = run_experiment(experiment, runs / study / name)
    fit = record["fit"]
    return {"name": name, "epochs_run": fit["epochs_run"], "best_epoch": fit["best_epoch"],
            "early_stopped": fit["early_stopped"], "fit_seconds": round(fit["seconds"], 1),
            "best_early_stop_loss": fit["best_early_stop_loss"], **record["splits"]}
