"""``reproduce`` on a tiny scale: a row is fitted, tested on three splits, reported, and resumed on rerun."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
import torch

from graphmatic_pl import reproduce
from graphmatic_pl.cli import main


@pytest.fixture()
def tiny_scale(monkeypatch, tmp_path):
    tiny = [f"--data.root={tmp_path / 'data'}", "--data.samples_per_config=300", "--data.configs=3",
            "--data.validation_samples=60", "--data.validation_configs=2", "--data.batch_size=128",
            "--trainer.max_epochs=2", "--trainer.enable_model_summary=false"]
    monkeypatch.setitem(reproduce.SCALES, "tiny", {"about": "a test scale", "dof3": tiny, "dof5": tiny,
                                                   "dof6": tiny})
    return tmp_path


def run(args, capsys):
    with pytest.raises(SystemExit) as info:
        main(["reproduce", *args])
    out = capsys.readouterr()
    return info.value.code, out


def test_a_row_is_fitted_tested_reported_and_not_run_again(tiny_scale, capsys):
    tmp = tiny_scale
    args = ["--scale", "tiny", "--only", "rg-n-3-2-32", "--runs", str(tmp / "runs"), "--results", str(tmp / "r.md")]
    code, out = run(args, capsys)
    assert code == 0, out.err
    folder = tmp / "runs" / "tiny" / "rg-n-3-2-32"
    record = json.loads((folder / "row.json").read_text())
    assert record["epochs"] == 2 and set(record["splits"]) == {"early_stop", "validation", "extrapolation"}
    for split in record["splits"]:
        assert (folder / f"test_{split}" / "predictions.parquet").is_file()
        metrics = json.loads((folder / f"test_{split}" / "metrics.json").read_text())[split]
        assert record["splits"][split]["r2"] == metrics["r2"]
    report = (tmp / "r.md").read_text()
    assert "| RG-N-3-2-32 |" in report and "0.9997" in report  # our row beside the paper's R²
    assert "reproduce --scale tiny --only RG-N-3-2-32" in report
    t = record["splits"]["extrapolation"]
    beats = int(t["pos_err_cm_mean"] < t["baseline_pos_err_cm_mean"])
    assert (f"| RG, 3 DOF | 1 | {t['r2']:.4f} | 0.9997 | {t['loss'] / t['baseline_loss']:.3f} "
            f"| {0.0008 / t['baseline_loss']:.3f} | {t['pos_err_cm_mean']:.1f} | 0.9 "
            f"| {t['baseline_pos_err_cm_mean']:.1f} | {beats} of 1 |") in report
    # RG-N-3-2-32 is one of the rows whose worst-sample figures the report shows.
    assert (tmp / "figures" / "tiny" / "rg-n-3-2-32" / "worst_orientation_theta23.png").is_file()
    assert "![worst_orientation_theta23](figures/tiny/rg-n-3-2-32/worst_orientation_theta23.png)" in report
    log = (folder / "log.txt").read_text()
    code, out = run(args, capsys)  # finished: nothing runs again
    assert code == 0 and (folder / "log.txt").read_text() == log


def test_a_rerun_resumes_a_killed_fit_and_runs_missing_tests(tiny_scale, capsys, monkeypatch):
    tmp = tiny_scale
    slow = [a for a in reproduce.SCALES["tiny"]["dof3"] if "samples_per_config" not in a and "batch_size" not in a
            and "max_epochs" not in a] + ["--data.samples_per_config=1500", "--data.batch_size=32",
                                          "--trainer.max_epochs=3"]
    monkeypatch.setitem(reproduce.SCALES, "tiny", {"about": "a test scale", "dof3": slow})
    args = ["--scale", "tiny", "--only", "DE-F-3-2-22", "--runs", str(tmp / "runs"), "--results", str(tmp / "r.md")]
    folder = tmp / "runs" / "tiny" / "de-f-3-2-22"
    last = folder / "version_0" / "checkpoints" / "last.ckpt"
    original = reproduce._run

    def killed_during_the_fit(run_args, log):  # kill -9 the fit, then the whole command, at its first checkpoint
        if run_args[0] != "fit":
            return original(run_args, log)
        child = subprocess.Popen([sys.executable, "-m", "graphmatic_pl", *run_args], stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 300
        while not last.is_file() and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        child.send_signal(signal.SIGKILL)
        child.wait()
        raise KeyboardInterrupt

    monkeypatch.setattr(reproduce, "_run", killed_during_the_fit)
    with pytest.raises(KeyboardInterrupt):
        reproduce.reproduce_main(args)
    assert torch.load(last, weights_only=False)["epoch"] < 2  # killed during training
    monkeypatch.setattr(reproduce, "_run", original)
    code, out = run(args, capsys)
    assert code == 0, out.err
    assert "resuming the fit" in out.out
    record = json.loads((folder / "row.json").read_text())
    assert record["resumed"] and record["epochs"] == 3 and set(record["splits"]) == set(reproduce.SPLITS)
    assert record["fit_seconds"] > record["fit_seconds_before_resume"] > 0
    assert not (folder / "version_1").exists()
    # A test that is missing (removed here) is run again, and only it.
    del record["splits"]["validation"]
    (folder / "row.json").write_text(json.dumps(record))
    code, out = run(args, capsys)
    assert code == 0 and "validation" in json.loads((folder / "row.json").read_text())["splits"]
    log = (folder / "log.txt").read_text()
    assert log.count("$ python -m graphmatic_pl fit") == 1 and log.count("$ python -m graphmatic_pl test") == 4


def test_bad_requests(capsys):
    for args, fragment in ((["--only", "RG-N-7-2-32"], "unknown row"), (["--scale", "gpu"], "invalid choice")):
        code, out = run(args, capsys)
        lines = out.err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and fragment in lines[0], lines
