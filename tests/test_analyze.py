"""``analyze``: the paper's figures of the 5 % worst samples, from a predictions file built by hand."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from graphmatic_pl.analyze import analyze, worst
from graphmatic_pl.cli import main


@pytest.fixture()
def run_folder(tmp_path):
    """2000 samples of a 3-DOF run: the 100 with theta_2 + theta_3 near 180 deg have Euler errors of 120 deg."""
    rng = np.random.default_rng(0)
    n = 2000
    theta = rng.uniform(0, 2 * math.pi, (n, 3))
    near = np.arange(n) < 100
    theta[near, 2] = math.pi - theta[near, 1] + rng.uniform(-0.02, 0.02, 100)
    frame = pd.DataFrame({f"theta_true_{i + 1}": theta[:, i] for i in range(3)})
    frame["x"], frame["y"], frame["z"] = rng.normal(size=(3, n))
    frame["pitch"] = np.where(near, math.radians(89.0), rng.uniform(-1, 1, n))
    frame["pos_err_cm"] = np.arange(n, dtype=float)  # sample k has k cm
    frame["orn_err_deg"] = np.where(near, 120.0, 3.0)
    frame["geo_err_deg"] = np.where(near, 5.0, 3.0)
    frame.to_parquet(tmp_path / "predictions.parquet")
    return tmp_path


def test_worst_picks_the_largest_share():
    assert worst(np.array([3.0, 9.0, 1.0, 7.0]), 0.5).tolist() == [1, 3]
    assert worst(np.array([1.0, 2.0]), 0.01).tolist() == [1]  # at least one


def test_figures_and_their_numbers(run_folder):
    summary = analyze(run_folder)
    assert summary["worst_position"] == {"threshold_cm": 1900.0, "mean_cm": pytest.approx(1949.5)}
    assert summary["worst_orientation"]["euler_mean_deg"] == 120.0
    assert summary["worst_orientation"]["geodesic_mean_deg"] == 5.0
    assert summary["theta23"]["median_distance_to_n_pi_deg_worst"] < 1.2
    assert summary["theta23"]["median_distance_to_n_pi_deg_all"] > 20
    assert summary["euler_over_60"] == {"samples": 100, "max_geodesic_deg": 5.0, "min_abs_pitch_deg": 89.0}
    for name in ("worst_position_hist", "worst_orientation_hist", "worst_positions", "worst_orientation_theta23",
                 "euler_vs_geodesic"):
        assert (run_folder / "analysis" / f"{name}.png").stat().st_size > 1000
    assert json.loads((run_folder / "analysis" / "analysis.json").read_text())["samples"] == 2000
    assert summary["folder"] == str(run_folder / "analysis")
    # Every one of the 5 % worst (100 of 2000) is drawn, not every 100th (which would leave one point).
    assert set(summary["worst_positions_plotted"].values()) == {100}
    assert set(analyze(run_folder, every=100)["worst_positions_plotted"].values()) == {1}
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = list((run_folder / "analysis").glob("events.out.tfevents.*"))
    acc = EventAccumulator(str(events[0]))
    acc.Reload()
    assert "analysis/worst_orientation_theta23" in acc.Tags()["images"]


def test_bad_folders_are_one_line(tmp_path, capsys):
    (tmp_path / "damaged").mkdir()
    (tmp_path / "damaged" / "predictions.parquet").write_bytes(b"not parquet")
    for folder, fragment in ((tmp_path, "has no predictions.parquet"), (tmp_path / "none", "is not a folder"),
                             (tmp_path / "damaged", "is not a readable Parquet file")):
        with pytest.raises(SystemExit) as info:
            main(["analyze", str(folder)])
        err = capsys.readouterr().err.strip().splitlines()
        assert info.value.code == 2 and len(err) == 1 and fragment in err[0]
    with pytest.raises(SystemExit) as info:
        main(["analyze", str(tmp_path), "--every", "0"])
    assert info.value.code == 2
