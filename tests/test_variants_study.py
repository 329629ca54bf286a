"""studies/variants.py over several seeds: every seed's figures, their mean and spread, and the JSON it writes."""

from __future__ import annotations

import json
import math

import pytest

from studies import variants


def _metrics(loss: float, pos: float, geo: float) -> dict:
    return {"loss": loss, "baseline_loss": 2.0, "pos_err_cm_mean": pos, "geo_err_deg_mean": geo,
            "baseline_pos_err_cm_mean": 9.0, "baseline_geo_err_deg_mean": 9.0}


def _seed(name: str, pos: tuple[float, float]) -> dict:
    return {"name": name, "best_epoch": 1, "fit_seconds": 1.0, "validation": _metrics(1.0, pos[0], 4.0),
            "extrapolation": _metrics(1.5, pos[1], 6.0)}


def test_the_spread_is_the_mean_and_sample_std_of_the_seeds():
    summary = variants.spread([_seed("a", (2.0, 3.0)), _seed("a", (4.0, 3.0)), _seed("a", (3.0, 6.0))])
    pos = summary["extrapolation"]["pos_err_cm_mean"]
    assert pos["values"] == [3.0, 3.0, 6.0]
    assert pos["mean"] == pytest.approx(4.0)
    assert pos["std"] == pytest.approx(math.sqrt((1 + 1 + 4) / 2))  # sample std: n - 1 = 2
    assert pos["std_pct"] == pytest.approx(100 * math.sqrt(3) / 4)
    assert summary["validation"]["loss_ratio"]["mean"] == pytest.approx(0.5)  # 1.0 / 2.0
    assert summary["validation"]["geo_err_deg_mean"]["std"] == 0.0
    shares = [_seed("a", (2.0, 3.0)), _seed("a", (4.0, 3.0))]
    for share, r in zip((10.0, 30.0), shares):
        r["extrapolation"]["pos_err_cm_worse_than_ref_pct"] = share
    worse = variants.spread(shares)["extrapolation"]["pos_err_cm_worse_than_ref_pct"]
    assert worse["mean"] == pytest.approx(20.0) and worse["std"] == pytest.approx(math.sqrt(200))
    assert "pos_err_cm_worse_than_ref_pct" not in variants.spread(shares)["validation"]  # only where every seed has it
    one = variants.spread([_seed("a", (2.0, 3.0))])
    assert one["validation"]["pos_err_cm_mean"]["std"] == 0.0
    table = variants.spread_table({"a": summary}, 3)
    assert "| a | extrapolation | 0.750 ± 0.000" in table and "4.000 ± 1.732 (3.000, 3.000, 6.000)" in table
    assert "pos_err_cm_worse_than_ref_pct" not in table  # not in these metrics: no column


def test_seeds_fit_each_variant_once_per_seed_and_write_their_json(tmp_path, monkeypatch):
    calls = []

    def fake_fit(study, name, config, overrides, splits, runs):
        calls.append((name, [o for o in overrides if o.startswith("--seed_everything")]))
        return _seed(name, (2.0 + len(calls), 3.0))

    monkeypatch.setattr(variants, "fit_and_test", fake_fit)
    out = tmp_path / "v.json"
    variants.main(["--variants", "feedback-3", "paper", "--seeds", "2", "--samples", "100", "--epochs", "2",
                   "--json", str(out)])
    # seed 0 keeps the run name it had before --seeds; seed 1 is its own run with its own seed
    assert calls == [("feedback-3-s100-e2", []), ("feedback-3-s100-e2-seed1", ["--seed_everything=1"]),
                     ("paper-s100-e2", []), ("paper-s100-e2-seed1", ["--seed_everything=1"])]
    record = json.loads(out.read_text())
    assert record["seeds"] == 2 and len(record["runs"]) == 4
    assert record["spread"]["feedback-3"]["validation"]["pos_err_cm_mean"]["values"] == [3.0, 4.0]
    assert record["command"].startswith("python studies/variants.py --variants feedback-3 paper --seeds 2")
    assert "cpu" in record["environment"]
    with pytest.raises(SystemExit):
        variants.main(["--seeds", "0"])
