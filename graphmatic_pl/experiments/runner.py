"""One resumable fit-then-test runner for ``reproduce`` and the studies.

An :class:`Experiment` is a ``fit`` of one or more configs (the first names the run, later ones are overlays)
with command-line overrides, followed by a ``test`` of its best checkpoint on each split asked for, all as
subprocesses of the ordinary command line. The fit goes to ``<folder>/version_0``, each test into its
``version_0/eval/test-<split>/`` (never among the fit's own files: :mod:`graphmatic_pl.run_folder`). What is
done is kept in a record (a ``dict`` saved as JSON after every stage); running the same experiment again skips
what the record holds, resumes a killed fit from its ``last.ckpt`` (which holds the last finished epoch) and
runs only the missing tests. Every figure in the record says how it was obtained.
"""

from __future__ import annotations

import json
import platform
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from graphmatic_pl._compat import checkpoint_callback_state
from graphmatic_pl.data.datamodule import SPLITS
from graphmatic_pl.data.storage import write_json
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.run_folder import evaluation_folder

__all__ = ["Experiment", "run_experiment", "fit_summary", "environment", "command_line", "cpu_model"]


@dataclass(frozen=True)
class Experiment:
    """A fit and its tests.

    Args:
        name: the run's name (its logger name and folder name).
        configs: ``--config`` values, in order (bundled names or paths); the first is the run's config.
        overrides: further command-line arguments of both the fit and the tests.
        splits: splits to test the best checkpoint on.
        recorded_configs: how the record names ``configs`` (repo-relative names instead of resolved paths;
            default: ``configs`` as given).
    """

    name: str
    configs: tuple[str, ...]
    overrides: tuple[str, ...] = ()
    splits: tuple[str, ...] = SPLITS
    recorded_configs: tuple[str, ...] = field(default=())

    def config_arguments(self, recorded: bool = False) -> list[str]:
        configs = self.recorded_configs if recorded and self.recorded_configs else self.configs
        return [arg for config in configs for arg in ("--config", str(config))]


def command_line(args: Sequence[str]) -> str:
    """``args`` as the shell command a user would type."""
    return "python -m graphmatic_pl " + " ".join(shlex.quote(str(a)) for a in args)


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (Linux), else ``platform.processor()``: named beside every figure."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict[str, str]:
    """What a figure was measured with: package and library versions, Python, the CPU."""
    from importlib.metadata import version

    import torch

    from graphmatic_pl import __version__

    out = {"graphmatic_pl": __version__, "torch": torch.__version__, "lightning": version("lightning"),
           "torch_geometric": version("torch_geometric"), "python": platform.python_version(), "cpu": cpu_model()}
    try:  # the source it ran from, where that is a git checkout: the commit, and whether its code differed from it
        where = Path(__file__).resolve().parent
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10)
        # Only the code and the configs count: a grid rewrites its committed records while it runs.
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "graphmatic_pl",
                                "configs"], cwd=where.parent, capture_output=True, text=True, timeout=10)
        if head.returncode == 0:
            out["commit"] = head.stdout.strip() + (" (with uncommitted changes)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def _command(args: list[str]) -> list[str]:
    """The subprocess of :func:`_run`: ``python -m graphmatic_pl ARGS`` with this interpreter."""
    return [sys.executable, "-m", "graphmatic_pl", *args]


def _terminated(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


def _run(args: list[str], log: Path) -> float:
    """Run ``python -m graphmatic_pl ARGS`` with its output appended to ``log``; returns its wall time (s).

    A ``kill`` (SIGTERM) of this process, or Ctrl-C, ends the subprocess too before this one exits: left running,
    an orphaned fit would go on writing into the run folder that the rerun resumes in.
    """
    start = time.perf_counter()
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminated) if main_thread else None
    try:
        with open(log, "a") as out:
            out.write(f"\n$ {command_line(args)}\n")
            out.flush()
            child = subprocess.Popen(_command(args), stdout=out, stderr=subprocess.STDOUT)
            try:
                code = child.wait()
            except BaseException:
                child.terminate()
                try:
                    child.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    child.kill()
                    child.wait()
                raise
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    if code != 0:
        raise UserInputError(f"'{command_line(args[:3])} ...' failed with exit code {code}; see {log}")
    return time.perf_counter() - start


def fit_summary(version: Path) -> dict[str, Any]:
    """Epochs run, how the fit ended and its best epoch, read from the checkpoints of a finished fit.

    ``last.ckpt`` holds the last finished epoch (``configs/defaults.yaml``); the monitored ``ModelCheckpoint``'s
    state in it names the best checkpoint and its score; ``EarlyStopping``'s ``stopped_epoch`` is non-zero
    exactly when early stopping ended the fit (Lightning 2.6.6, ``EarlyStopping._run_early_stopping_check``).
    """
    import torch

    state = torch.load(version / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    stop = checkpoint_callback_state(state, "EarlyStopping")
    best = checkpoint_callback_state(state)
    best_path = Path(str(best.get("best_model_path") or ""))
    best_epoch = None
    if best_path.name and (version / "checkpoints" / best_path.name).is_file():
        best_epoch = int(torch.load(version / "checkpoints" / best_path.name, map_location="cpu",
                                    weights_only=True)["epoch"])
    score = best.get("best_model_score")
    return {"epochs_run": int(state["epoch"]) + 1, "early_stopped": bool(stop.get("stopped_epoch", 0)),
            "best_epoch": best_epoch, "best_checkpoint": best_path.name or None,
            "best_early_stop_loss": float(score) if score is not None else None}


def run_experiment(experiment: Experiment, folder: Path, record: dict[str, Any] | None = None,
                   save=None) -> dict[str, Any]:
    """Fit and test ``experiment`` in ``folder``, or finish what an earlier call left.

    Args:
        experiment: what to run.
        folder: the run's folder: ``version_0/`` (the fit, its tests in ``version_0/eval/test-<split>/``),
            ``log.txt``.
        record: the record of an earlier call (default: ``folder/record.json`` if it exists).
        save: called with the record after every stage (default: write ``folder/record.json``).

    Returns:
        The record: ``name``, ``configs``, ``overrides``, ``fit`` (``command``, ``started_utc``, ``seconds``,
        ``seconds_how``, ``attempts``, the keys of :func:`fit_summary`), ``splits`` (per split the metrics of
        its ``metrics.json`` and ``test_seconds``, ``command``) and ``environment``.
    """
    folder.mkdir(parents=True, exist_ok=True)
    record_path = folder / "record.json"
    if record is None:
        record = json.loads(record_path.read_text()) if record_path.is_file() else {}
    save = save or (lambda r: write_json(r, record_path))
    log = folder / "log.txt"
    save_dir, name = folder.parent, folder.name
    logger = [f"--trainer.logger.init_args.save_dir={save_dir}", f"--trainer.logger.init_args.name={name}"]
    args = [*experiment.config_arguments(), *experiment.overrides]
    shown = [*experiment.config_arguments(recorded=True), *experiment.overrides]
    fit = ["fit", *args, *logger, "--trainer.logger.init_args.version=version_0", "--test_after_fit=false"]
    record.update(name=experiment.name, configs=list(experiment.recorded_configs or experiment.configs),
                  overrides=list(experiment.overrides))
    version = folder / "version_0"
    last = version / "checkpoints" / "last.ckpt"
    fit_record = record.setdefault("fit", {})
    if "seconds" not in fit_record:
        resume = [f"--ckpt_path={last}"] if last.is_file() else []
        attempts = fit_record.setdefault("attempts", [])
        if resume and attempts and "ended" not in attempts[-1]:
            # The killed attempt counts up to its last checkpoint; what came after it is done again.
            attempts[-1]["ended"] = "killed"
            attempts[-1]["seconds"] = max(0.0, last.stat().st_mtime - attempts[-1]["started"])
            print(f"{experiment.name}: resuming the fit from {last}", flush=True)
        fit_record.update(command=command_line(["fit", *shown]))
        fit_record.setdefault("started_utc", datetime.now(UTC).isoformat(timespec="seconds"))
        attempts.append({"started": time.time(), "resumed_from_checkpoint": bool(resume)})
        save(record)
        seconds = _run([*fit, *resume], log)
        attempts[-1].update(ended="finished", seconds=seconds)
        fit_record["seconds"] = sum(a["seconds"] for a in attempts)
        fit_record["seconds_how"] = ("measured: the wall time of the fit command" if len(attempts) == 1 else
                                     f"measured: the sum of {len(attempts)} attempts' wall times, each killed one "
                                     "up to its last checkpoint's file time")
        fit_record.update(fit_summary(version))
        record["environment"] = environment()
        save(record)
    splits = record.setdefault("splits", {})
    best = version / "checkpoints" / str(fit_record.get("best_checkpoint") or "last.ckpt")
    for split in experiment.splits:
        if split in splits:
            continue
        # A test of the fit's checkpoint writes into the fit's eval/test-<split>/ (graphmatic_pl.run_folder).
        test = ["test", *args, f"--ckpt_path={best}", f"--split={split}"]
        seconds = _run(test, log)
        metrics = json.loads((evaluation_folder(version, "test", split) / "metrics.json").read_text())[split]
        splits[split] = {**metrics, "test_seconds": seconds,
                         "command": command_line(["test", *shown,
                                                  f"--ckpt_path=<run>/version_0/checkpoints/{best.name}",
                                                  f"--split={split}"])}
        save(record)
    return record
