"""``reproduce`` on a tiny scale: a row is fitted, tested on three splits, recorded, reported, and resumed on rerun."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
import torch
import yaml

from graphmatic_pl.cli import main
from graphmatic_pl.experiments import grid, runner
from graphmatic_pl.experiments.runner import command_line

# Whole fits in subprocesses: the full suite only (bash .ci/run, or -m slow).
pytestmark = pytest.mark.slow


@pytest.fixture()
def tiny_scale(monkeypatch, tmp_path):
    overlay = tmp_path / "tiny.yaml"
    overlay.write_text(yaml.safe_dump({
        "data": {"root": str(tmp_path / "data"), "samples_per_config": 300, "configs": 3, "validation_samples": 60,
                 "validation_configs": 2, "batch_size": 128},
        "trainer": {"max_epochs": 2, "enable_model_summary": False, "enable_progress_bar": False}}))
    monkeypatch.setitem(grid.SCALES, "tiny", {"about": "a test scale", "overlays": {
        "dof3": str(overlay), "dof5": str(overlay), "dof6": str(overlay)}})
    return tmp_path


def run(args, capsys):
    with pytest.raises(SystemExit) as info:
        main(["reproduce", *args])
    out = capsys.readouterr()
    return info.value.code, out


def paths(tmp):
    return ["--runs", str(tmp / "runs"), "--records", str(tmp / "records"), "--results", str(tmp / "r.md")]


def test_a_row_is_fitted_tested_recorded_reported_not_run_again_and_only_its_record_replaced(tiny_scale, capsys):
    tmp = tiny_scale
    args = ["--scale", "tiny", "--only", "rg-n-3-2-32", *paths(tmp)]
    code, out = run(args, capsys)
    assert code == 0, out.err
    folder = tmp / "runs" / "tiny" / "rg-n-3-2-32"
    record = json.loads((tmp / "records" / "tiny" / "rg-n-3-2-32.json").read_text())  # the committed record
    assert record["provenance"] == "measured" and record["configs"][0] == "configs/rg-n-3-2-32.yaml"
    fit = record["fit"]
    assert fit["epochs_run"] == 2 and fit["early_stopped"] is False and fit["best_epoch"] in (0, 1)
    assert fit["seconds_how"].startswith("measured") and record["environment"]["torch"] == torch.__version__
    assert set(record["splits"]) == {"early_stop", "validation", "extrapolation"}
    for split in record["splits"]:
        tested = folder / "version_0" / "eval" / f"test-{split}"  # the fit's eval/ (graphmatic_pl.run_folder)
        assert (tested / "predictions.parquet").is_file()
        metrics = json.loads((tested / "metrics.json").read_text())[split]
        assert record["splits"][split]["r2"] == metrics["r2"]
        assert record["splits"][split]["pos_err_reach_pct_mean"] == metrics["pos_err_reach_pct_mean"]
    report = (tmp / "r.md").read_text()
    assert "| RG-N-3-2-32 |" in report and "0.9997" in report  # our row beside the paper's R²
    assert "reproduce --scale tiny --only RG-N-3-2-32" in report
    # the record keeps the command that ran (here a whole --only run with its paths), and how to rerun the row
    assert record["command"] == command_line(["reproduce", *args])
    assert record["rerun"] == "python -m graphmatic_pl reproduce --scale tiny --only RG-N-3-2-32"
    assert f"- RG-N-3-2-32 ran as `{record['command']}`" in report
    # the RG row's shares of samples made worse than theta_ref, from its tests' metrics.json
    worse = [f"{record['splits'][s][f'{e}_worse_than_ref_pct']:.1f} %" for s in ("validation", "extrapolation")
             for e in ("pos_err_cm", "orn_err_deg", "geo_err_deg")]
    assert f"| RG-N-3-2-32 | {' | '.join(worse)} |" in report
    t = record["splits"]["extrapolation"]
    beats = int(t["pos_err_cm_mean"] < t["baseline_pos_err_cm_mean"])
    assert (f"| RG, 3 DOF | 1 | {t['r2']:.4f} | 0.9997 | {t['loss'] / t['baseline_loss']:.3f} "
            f"| {0.0008 / t['baseline_loss']:.3f} | {t['pos_err_reach_pct_mean']:.1f} | {0.9 / 1.16:.1f} "
            f"| {t['baseline_pos_err_reach_pct_mean']:.1f} | {beats} of 1 |") in report
    # RG-N-3-2-32 is one of the rows whose worst-sample figures the report shows.
    assert (tmp / "figures" / "tiny" / "rg-n-3-2-32" / "worst_orientation_theta23.png").is_file()
    assert "![worst_orientation_theta23](figures/tiny/rg-n-3-2-32/worst_orientation_theta23.png)" in report
    log = (folder / "log.txt").read_text()
    code, out = run(args, capsys)  # finished: nothing runs again
    assert code == 0 and (folder / "log.txt").read_text() == log
    # --only replaces that row's record and no other, and the report is built from the records (on the same run:
    # one fit serves both checks)
    other = tmp / "records" / "tiny" / "de-n-3-2-22.json"
    fake = {"row": "DE-N-3-2-22", "scale": "tiny", "provenance": "carried over from a test", "command": "c",
            "configs": [], "overrides": [], "fit": {"seconds": 60.0, "seconds_how": "typed in a test",
                                                     "epochs_run": 7, "early_stopped": True, "best_epoch": 3},
            "splits": {s: {"loss": 0.5, "r2": 0.25, "baseline_loss": 1.0, "pos_err_cm_mean": 2.0,
                           "pos_err_cm_std": 1.0, "baseline_pos_err_cm_mean": 3.0} for s in grid.SPLITS}}
    other.write_text(json.dumps(fake))
    code, out = run(["--scale", "tiny", "--only", "RG-N-3-2-32", *paths(tmp)], capsys)
    assert code == 0, out.err
    assert json.loads(other.read_text()) == fake  # untouched
    report = (tmp / "r.md").read_text()
    assert "| DE-N-3-2-22 † |" in report and "| RG-N-3-2-32 |" in report
    assert "| 7 | early stopping | 3 | 1.0 min ‡ |" in report and "- ‡ DE-N-3-2-22: typed in a test" in report
    # a measured time with a note added by hand is shown with its note, row by row
    fake["provenance"] = "measured"
    fake["fit"]["seconds_how"] = "measured: the wall time of the fit command; a CI run shared the cores (by hand)"
    other.write_text(json.dumps(fake))
    code, out = run(["--scale", "tiny", "--report-only", *paths(tmp)], capsys)
    report = (tmp / "r.md").read_text()
    assert code == 0 and "| 1.0 min ‡ |" in report
    assert "- ‡ DE-N-3-2-22: measured: the wall time of the fit command; a CI run shared the cores" in report
    # Without runs: the report is rebuilt from the records alone, to the same text.
    import shutil

    shutil.rmtree(tmp / "runs")
    (tmp / "r.md").unlink()
    code, out = run(["--scale", "tiny", "--report-only", *paths(tmp)], capsys)
    assert code == 0 and (tmp / "r.md").read_text() == report


def test_a_rerun_resumes_a_killed_fit_and_runs_missing_tests(tiny_scale, capsys, monkeypatch):
    tmp = tiny_scale
    overlay = yaml.safe_load((tmp / "tiny.yaml").read_text())
    overlay["data"].update(samples_per_config=1500, batch_size=32)
    overlay["trainer"]["max_epochs"] = 3
    (tmp / "tiny.yaml").write_text(yaml.safe_dump(overlay))
    args = ["--scale", "tiny", "--only", "DE-F-3-2-22", *paths(tmp)]
    folder = tmp / "runs" / "tiny" / "de-f-3-2-22"
    last = folder / "version_0" / "checkpoints" / "last.ckpt"
    original = runner._run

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

    monkeypatch.setattr(runner, "_run", killed_during_the_fit)
    code, out = run(args, capsys)  # Ctrl-C: one line saying how to resume, exit code 130
    assert code == 130 and "rerun the same command to resume" in out.err
    assert torch.load(last, weights_only=False)["epoch"] < 2  # killed during training
    monkeypatch.setattr(runner, "_run", original)
    code, out = run(args, capsys)
    assert code == 0, out.err
    assert "resuming the fit" in out.out
    record = json.loads((folder / "record.json").read_text())
    fit = record["fit"]
    assert [a["ended"] for a in fit["attempts"]] == ["killed", "finished"]
    assert fit["attempts"][1]["resumed_from_checkpoint"] and fit["attempts"][0]["seconds"] > 0
    assert fit["epochs_run"] == 3 and set(record["splits"]) == set(grid.SPLITS)
    assert fit["seconds"] == pytest.approx(sum(a["seconds"] for a in fit["attempts"]))
    assert "sum of 2 attempts" in fit["seconds_how"]
    assert not (folder / "version_1").exists()
    # A test that is missing (removed here) is run again, and only it.
    del record["splits"]["validation"]
    (folder / "record.json").write_text(json.dumps(record))
    code, out = run(args, capsys)
    assert code == 0 and "validation" in json.loads((folder / "record.json").read_text())["splits"]
    log = (folder / "log.txt").read_text()
    assert log.count("$ python -m graphmatic_pl fit") == 1 and log.count("$ python -m graphmatic_pl test") == 4


def test_bad_requests(capsys):
    for args, fragment in ((["--only", "RG-N-7-2-32"], "unknown row"), (["--scale", "gpu"], "invalid choice")):
        code, out = run(args, capsys)
        lines = out.err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and fragment in lines[0], lines
