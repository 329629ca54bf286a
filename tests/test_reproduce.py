"""``reproduce`` on a tiny scale: a row is fitted, tested on three splits, reported, and resumed on rerun."""

from __future__ import annotations

import json

import pytest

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
    # RG-N-3-2-32 is one of the rows whose worst-sample figures the report shows.
    assert (tmp / "figures" / "tiny" / "rg-n-3-2-32" / "worst_orientation_theta23.png").is_file()
    assert "![worst_orientation_theta23](figures/tiny/rg-n-3-2-32/worst_orientation_theta23.png)" in report
    log = (folder / "log.txt").read_text()
    code, out = run(args, capsys)  # finished: nothing runs again
    assert code == 0 and (folder / "log.txt").read_text() == log


def test_a_rerun_resumes_a_killed_fit_and_runs_missing_tests(tiny_scale, capsys):
    tmp = tiny_scale
    args = ["--scale", "tiny", "--only", "DE-F-3-2-22", "--runs", str(tmp / "runs"), "--results", str(tmp / "r.md")]
    assert run(args, capsys)[0] == 0
    folder = tmp / "runs" / "tiny" / "de-f-3-2-22"
    record = json.loads((folder / "row.json").read_text())
    # What a kill during the fit leaves: a last.ckpt but no finished fit; and a test not yet run.
    del record["fit_seconds"]
    del record["splits"]["validation"]
    (folder / "row.json").write_text(json.dumps(record))
    code, out = run(args, capsys)
    assert code == 0, out.err
    assert "resuming the fit" in out.out
    record = json.loads((folder / "row.json").read_text())
    assert record["resumed"] and "validation" in record["splits"]
    assert not (folder / "version_1").exists()


def test_bad_requests(capsys):
    for args, fragment in ((["--only", "RG-N-7-2-32"], "unknown row"), (["--scale", "gpu"], "invalid choice")):
        code, out = run(args, capsys)
        lines = out.err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and fragment in lines[0], lines
