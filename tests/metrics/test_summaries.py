"""The share of samples a model made worse than its reference (RG's theta_ref), by hand."""

import math

import pytest
import torch

from graphmatic_pl.metrics import format_table, split_errors, worse_than_reference
from graphmatic_pl.metrics.summaries import WORSE

PLANAR = {  # one planar 2-link arm, links 0.3 m and 0.2 m: reach 0.5 m
    "config_ids": torch.tensor([0]),
    "a": torch.tensor([[0.3, 0.2]], dtype=torch.float64),
    "d": torch.zeros(1, 2, dtype=torch.float64),
    "alpha": torch.zeros(1, 2, dtype=torch.float64),
    "theta_off": torch.zeros(1, 2, dtype=torch.float64),
    "length": torch.tensor([[0.3, 0.2]], dtype=torch.float64),
}


def test_worse_than_reference_by_hand():
    # Four samples: the model worse in position on samples 1 and 3, tied on sample 2 (not worse), better on 0;
    # Euler worse on 0 only, geodesic worse on all four.
    model = {"pos_err_cm": torch.tensor([1.0, 5.0, 2.0, 7.0]), "orn_err_deg": torch.tensor([3.0, 1.0, 1.0, 1.0]),
             "geo_err_deg": torch.tensor([9.0, 9.0, 9.0, 9.0])}
    reference = {"baseline_pos_err_cm": torch.tensor([2.0, 4.0, 2.0, 6.0]),
                 "baseline_orn_err_deg": torch.tensor([2.0, 2.0, 2.0, 2.0]),
                 "baseline_geo_err_deg": torch.tensor([1.0, 1.0, 1.0, 1.0])}
    shares = worse_than_reference(model, reference)
    assert shares == {"pos_err_cm_worse_than_ref_pct": 50.0, "orn_err_deg_worse_than_ref_pct": 25.0,
                      "geo_err_deg_worse_than_ref_pct": 100.0}
    # The reference's errors keyed without the prefix give the same.
    assert worse_than_reference(model, {k.removeprefix("baseline_"): v for k, v in reference.items()}) == shares


def test_worse_than_reference_from_the_poses_of_a_planar_arm():
    # Target: both joints at 0 (the arm stretched along x). The reference is off by 0.1 rad at joint 1 on every
    # sample; the model is exact on sample 0, off by 0.2 rad on sample 1 and by -0.05 rad on sample 2: worse than
    # the reference on sample 1 only, in position (a longer chord), Euler (yaw) and geodesic angle alike.
    reference = torch.tensor([[0.1, 0.0]] * 3, dtype=torch.float64)
    model = torch.tensor([[0.0, 0.0], [0.2, 0.0], [-0.05, 0.0]], dtype=torch.float64)
    pose = torch.zeros(3, 10, dtype=torch.float64)
    pose[:, 0], pose[:, 6] = 0.5, 1.0  # x = 0.5 m, identity rotation
    config_id = torch.zeros(3, dtype=torch.long)
    ours = split_errors(model, pose, config_id, PLANAR)
    ref = split_errors(reference, pose, config_id, PLANAR)
    assert float(ours["pos_err_cm"][1]) == pytest.approx(100 * 2 * 0.5 * math.sin(0.1), rel=1e-9)
    assert float(ref["pos_err_cm"][1]) == pytest.approx(100 * 2 * 0.5 * math.sin(0.05), rel=1e-9)
    assert worse_than_reference(ours, ref) == {f"{e}_worse_than_ref_pct": pytest.approx(100 / 3) for e in WORSE}
    empty = worse_than_reference({k: v[:0] for k, v in ours.items()}, {k: v[:0] for k, v in ref.items()})
    assert all(math.isnan(v) for v in empty.values())


def test_the_table_prints_the_shares_where_the_baseline_is_the_reference():
    stats = ("mean", "std", "median", "p95", "max")
    metrics = {"samples": 4, "r2": 0.9, "loss": 0.1, "baseline_r2": 0.8, "baseline_loss": 0.2}
    metrics.update({f"{p}{e}_{s}": 1.0 for p in ("", "baseline_") for e in
                    ("pos_err_cm", "pos_err_reach_pct", "orn_err_deg", "geo_err_deg") for s in stats})
    assert "worse than" not in format_table("extrapolation", metrics, baseline="best constant of the training split")
    metrics.update({f"{e}_worse_than_ref_pct": v for e, v in zip(WORSE, (50.0, 25.0, 100.0))})
    table = format_table("extrapolation", metrics, baseline="theta_ref")
    assert table.splitlines()[-1] == ("worse than theta_ref: position 50.0 %, Euler 25.0 %, geodesic 100.0 % of the "
                                      "samples")
