"""Checkpoints of a fit: ``best-epoch=E.ckpt`` holds the best epoch, ``last.ckpt`` the last finished one, every epoch.

Lightning's ``ModelCheckpoint(save_last=True)`` writes its ``last.ckpt`` only together with a top-k checkpoint
(Lightning 2.6.6, ``ModelCheckpoint.on_validation_end``), i.e. only when the monitored loss improved; the
defaults therefore use a second, unmonitored ``ModelCheckpoint`` for ``last.ckpt``. At a learning rate of
1e-30 the weights never change, so no epoch after the first improves the early-stop loss: the best
checkpoint stays at epoch 0 while ``last.ckpt`` must follow every epoch.
"""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from graphmatic_pl._compat import checkpoint_callback_state

FROZEN = ["--model.lr_scheduler=null", "--model.max_lr=1e-30"]

# Whole fits in subprocesses: the full suite only (bash .ci/run, or -m slow).
pytestmark = pytest.mark.slow


def _args(tmp: Path, name: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "graphmatic_pl", "fit", "--config", "quickstart", f"--data.root={tmp / 'data'}",
            "--data.samples_per_config=300", "--data.configs=3", "--data.validation_samples=60",
            "--data.validation_configs=2", "--data.batch_size=128",
            f"--trainer.logger.init_args.save_dir={tmp / 'runs'}",
            f"--trainer.logger.init_args.name={name}", "--trainer.enable_progress_bar=false",
            "--trainer.enable_model_summary=false", "--test_after_fit=false", *extra]


def _checkpoints(tmp: Path, name: str) -> Path:
    return tmp / "runs" / name / "version_0" / "checkpoints"


def test_last_ckpt_holds_the_last_finished_epoch_also_without_improvement(tmp_path):
    done = subprocess.run(_args(tmp_path, "frozen", *FROZEN, "--trainer.max_epochs=6"), capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    folder = _checkpoints(tmp_path, "frozen")
    assert sorted(p.name for p in folder.iterdir()) == ["best-epoch=0.ckpt", "last.ckpt"]
    last = torch.load(folder / "last.ckpt", map_location="cpu", weights_only=True)
    assert last["epoch"] == 5  # the sixth and last epoch run, not the best one
    best = checkpoint_callback_state(last)  # the monitored callback's state, saved in last.ckpt
    assert Path(best["best_model_path"]).name == "best-epoch=0.ckpt"
    assert torch.load(folder / "best-epoch=0.ckpt", map_location="cpu", weights_only=True)["epoch"] == 0
    stop = checkpoint_callback_state(last, "EarlyStopping")
    assert stop["wait_count"] == 5  # five epochs without improvement were counted


def test_a_fit_killed_after_an_epoch_that_did_not_improve_resumes_from_that_epoch(tmp_path):
    settings = [*FROZEN, "--trainer.max_epochs=9", "--data.samples_per_config=1500", "--data.batch_size=16"]
    whole = subprocess.run(_args(tmp_path, "whole", *settings), capture_output=True, text=True, timeout=600)
    assert whole.returncode == 0, whole.stderr[-3000:]
    killed = subprocess.Popen(_args(tmp_path, "killed", *settings), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    last = _checkpoints(tmp_path, "killed") / "last.ckpt"
    epoch, deadline = -1, time.monotonic() + 300
    while epoch < 2 and killed.poll() is None and time.monotonic() < deadline:
        try:
            epoch = torch.load(last, map_location="cpu", weights_only=True)["epoch"]
        except Exception:  # not written yet, or being written
            time.sleep(0.01)
    killed.send_signal(signal.SIGKILL)
    assert killed.wait(timeout=60) == -signal.SIGKILL, "the run ended before it could be killed"
    state = torch.load(last, map_location="cpu", weights_only=True)
    # The epoch the kill left in last.ckpt is past the best epoch (0): a resume continues from there.
    assert 2 <= state["epoch"] < 8
    assert Path(checkpoint_callback_state(state)["best_model_path"]).name == "best-epoch=0.ckpt"
    resumed = subprocess.run([*_args(tmp_path, "killed", *settings), "--ckpt_path=last"], capture_output=True,
                             text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"Restored all states from the checkpoint at {last}" in resumed.stdout + resumed.stderr
    one, two = (torch.load(_checkpoints(tmp_path, name) / "last.ckpt", map_location="cpu", weights_only=True)
                for name in ("whole", "killed"))
    assert one["epoch"] == two["epoch"] == 8
    assert one["global_step"] == two["global_step"]
    assert checkpoint_callback_state(one, "EarlyStopping") == checkpoint_callback_state(two, "EarlyStopping")
    for key, value in one["state_dict"].items():
        assert torch.equal(value, two["state_dict"][key]), key
