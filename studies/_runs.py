"""Shared by the studies: train a config through the real command line, test it, collect the figures.

Every run is a pair of subprocesses, ``python -m graphmatic_pl fit ...`` then ``test`` on more splits, into
``runs/studies/<study>/<name>/version_0``. A run whose ``metrics.json`` holds every split asked for is
not run again, so an interrupted study resumes where it stopped.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import torch

__all__ = ["fit_and_test", "add_scale_arguments", "scale_overrides"]


def add_scale_arguments(parser, samples: int, epochs: int) -> None:
    """The scale every training study takes: ``--samples`` per configuration and ``--epochs``."""
    parser.add_argument("--samples", type=int, default=samples, help="samples per configuration")
    parser.add_argument("--epochs", type=int, default=epochs, help="one-cycle horizon and maximum epochs")


def scale_overrides(samples: int, epochs: int) -> list[str]:
    """Command-line overrides of that scale: the samples, and one-cycle over ``epochs`` ending training there."""
    return [f"--data.samples_per_config={samples}", f"--model.schedule_epochs={epochs}",
            f"--trainer.max_epochs={epochs}"]


def _run(args: list[str], log: Path) -> float:
    start = time.perf_counter()
    with open(log, "a") as out:
        code = subprocess.run([sys.executable, "-m", "graphmatic_pl", *args], stdout=out, stderr=subprocess.STDOUT)
    if code.returncode != 0:
        raise SystemExit(f"run failed ({code.returncode}): see {log}")
    return time.perf_counter() - start


def fit_and_test(study: str, name: str, config: str, overrides: list[str], splits: tuple[str, ...],
                 runs: Path = Path("runs/studies")) -> dict:
    """Fit ``config`` with ``overrides``, test its best checkpoint on ``splits``; returns the figures.

    Returns:
        ``{"name", "epochs", "fit_seconds", "best_early_stop_loss", <split>: metrics}``.
    """
    folder = runs / study / name / "version_0"
    summary = folder / "study.json"
    if summary.is_file():
        done = json.loads(summary.read_text())
        if all(s in done for s in splits):
            return done
    folder.mkdir(parents=True, exist_ok=True)
    log = folder.parent / "log.txt"
    logger = [f"--trainer.logger.init_args.save_dir={runs / study}", f"--trainer.logger.init_args.name={name}"]
    last = folder / "checkpoints" / "last.ckpt"
    resume = [f"--ckpt_path={last}"] if last.is_file() else []
    seconds = _run(["fit", "--config", config, *overrides, *logger, "--trainer.logger.init_args.version=0",
                    "--test_after_fit=false", "--trainer.enable_progress_bar=false", *resume], log)
    checkpoint = torch.load(last, map_location="cpu", weights_only=False)
    callback = next(v for k, v in checkpoint["callbacks"].items() if k.startswith("ModelCheckpoint"))
    best = callback["best_model_path"]
    out = {"name": name, "epochs": checkpoint["epoch"] + 1, "fit_seconds": round(seconds, 1),
           "best_early_stop_loss": float(callback["best_model_score"])}
    for split in splits:
        _run(["test", "--config", config, *overrides, *logger, f"--trainer.logger.init_args.version=test_{split}",
              f"--ckpt_path={best}", f"--split={split}", "--trainer.enable_progress_bar=false"], log)
        metrics = json.loads((folder.parent / f"test_{split}" / "metrics.json").read_text())
        out[split] = metrics[split]
    summary.write_text(json.dumps(out, indent=2) + "\n")
    return out
