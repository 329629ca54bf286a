"""Our rows beside the paper's in ``reproduce``: named, resolved to their bundled configs and families, and reported
under the same columns with no paper figures."""

from __future__ import annotations

import json

import pytest
import yaml

from graphmatic_pl.cli import main
from graphmatic_pl.config_files import bundled_config, config_folder
from graphmatic_pl.experiments import grid


@pytest.mark.parametrize("row", grid.OURS)
def test_every_ours_row_has_its_config_and_its_family(row):
    config = yaml.safe_load(bundled_config(row.lower()).read_text())
    assert row.startswith("OURS-") and row not in grid.rows()
    dof = next(part for part in row.split("-") if part.isdigit())
    assert config["data"]["family"] == f"dof{dof}" == grid._family(row)
    mode, connectivity = row.split("-")[1:3]
    assert config["data"]["mode"] == mode.lower() and config["data"]["connectivity"][0] == connectivity.lower()
    experiment = grid.row_experiment(row, "cpu")
    assert experiment.recorded_configs == (f"configs/{row.lower()}.yaml", f"configs/scales/cpu-dof{dof}.yaml")


def test_ours_rows_run_only_when_named():
    assert grid.resolve_rows(None) == grid.rows()
    assert grid.resolve_rows(["ours-rg-n-6-fb3", "RG-N-3-2-32"]) == ["OURS-RG-N-6-FB3", "RG-N-3-2-32"]


def test_the_report_shows_ours_after_the_papers_rows_without_paper_figures(tmp_path, capsys):
    def record(row):
        return {"row": row, "scale": "cpu", "provenance": "measured", "command": f"c {row}", "configs": [],
                "overrides": [], "fit": {"seconds": 60.0, "seconds_how": "measured: typed in a test", "epochs_run": 7,
                                         "early_stopped": False, "best_epoch": 6},
                "splits": {s: {"loss": 0.5, "r2": 0.25, "baseline_loss": 1.0, "pos_err_cm_mean": 2.0,
                               "pos_err_cm_std": 1.0, "baseline_pos_err_cm_mean": 3.0} for s in grid.SPLITS}}
    folder = tmp_path / "records" / "cpu"
    folder.mkdir(parents=True)
    for row in ("OURS-RG-N-6-FB3", "RG-N-6-4-35"):
        (folder / f"{row.lower()}.json").write_text(json.dumps(record(row)))
    running = record("OURS-DE-N-6-FK")  # its tests still running in another reproduce
    del running["splits"]["extrapolation"]
    (folder / "ours-de-n-6-fk.json").write_text(json.dumps(running))
    with pytest.raises(SystemExit) as info:
        main(["reproduce", "--report-only", "--records", str(tmp_path / "records"), "--results",
              str(tmp_path / "r.md")])
    assert info.value.code == 0, capsys.readouterr().err
    report = (tmp_path / "r.md").read_text()
    ours = "| OURS-RG-N-6-FB3 | 0.5000 | – | 0.2500 | – | 0.5000 | – | 0.2500 | – | 1.0000 |"
    assert ours in report and "| RG-N-6-4-35 | 0.5000 | 0.0082 |" in report
    assert report.index("| RG-N-6-4-35 | 0.5000") < report.index(ours)
    assert "OURS-RG-N-6-FB3: ours, not rows of the paper" in report
    assert "Not reported yet, their tests unfinished: OURS-DE-N-6-FK." in report and "| OURS-DE-N-6-FK |" not in report
    # the paper's reading of its rows counts the paper's rows only
    assert "| RG, 5-6 DOF | 1 |" in report


#: What an ours config may change from its paper's row: our options, nothing of the paper's.
OURS_KEYS = {"data": {"feedback"}, "model": {"target", "rounds", "angle_loss", "pose_loss", "message_rounds",
                                                "share_rounds", "state_channels", "message_l1"}}
#: A paper's setting an ours config may change only where its name says so, by a last part equal to the new value
#: (``ours-de-f-3-fk-64``: 64 hidden units).
OURS_NAMED_SIZES = {"hidden_units"}
#: Every bundled ours config, rows of the grid or not (the distillation's L1 configs, the RG-6 variants), but the
#: generative models ``ours-ik-*`` and the symbolic teacher ``ours-symbolic-3``, which are no paper row with options
#: (their own sizes, heads, orientation input; tests/models/test_heads.py and tests/symbolic/test_exact.py check what
#: they resolve to).
OURS_CONFIGS = sorted(p.stem for p in config_folder().glob("ours-*.yaml")
                      if not p.stem.startswith(("ours-ik-", "ours-symbolic-")))


def test_every_ours_row_is_a_bundled_ours_config():
    assert {row.lower() for row in grid.OURS} <= set(OURS_CONFIGS)


@pytest.mark.parametrize("row", OURS_CONFIGS)
def test_every_ours_config_is_its_papers_row_with_our_options_only(row):
    mode, connectivity, dof = row.split("-")[1:4]
    paper_row = f"{mode}-{connectivity}-{dof}-{'2-32' if dof == '3' else '4-35'}".lower()
    ours = yaml.safe_load(bundled_config(row.lower()).read_text())
    paper = yaml.safe_load(bundled_config(paper_row).read_text())
    assert set(ours) == set(paper) == {"data", "model"}
    for section, allowed in OURS_KEYS.items():
        changed = {k for k in {*ours[section], *paper[section]} if ours[section].get(k) != paper[section].get(k)}
        named = {k for k in changed & OURS_NAMED_SIZES if row.split("-")[-1] == str(ours[section][k])}
        changed -= named
        assert changed and changed <= allowed or section == "data" and not changed, (section, changed)
