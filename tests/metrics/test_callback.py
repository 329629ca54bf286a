"""Split metrics of predicted joint angles, worked out by hand on a planar arm."""

import math

import pytest
import torch

from graphmatic_pl.kinematics import DHTable, dh_chain, pose_from_matrix
from graphmatic_pl.metrics.callback import format_table, forward_poses, pose_metrics

PLANAR = {  # two configurations of a planar 2-link arm (lengths in m)
    "config_ids": torch.tensor([4, 9]),
    "a": torch.tensor([[0.3, 0.2], [0.5, 0.5]], dtype=torch.float64),
    "d": torch.zeros(2, 2, dtype=torch.float64),
    "alpha": torch.zeros(2, 2, dtype=torch.float64),
    "theta_off": torch.zeros(2, 2, dtype=torch.float64),
}


def poses(theta, config_id):
    return forward_poses(torch.tensor(theta, dtype=torch.float64), torch.tensor(config_id), PLANAR)


def test_forward_poses_use_each_samples_configuration():
    out = poses([[0.0, 0.0], [0.0, 0.0], [math.pi / 2, 0.0]], [4, 9, 9])
    torch.testing.assert_close(out[:, :3], torch.tensor([[0.5, 0, 0], [1.0, 0, 0], [0, 1.0, 0]],
                                                        dtype=torch.float64), atol=1e-12, rtol=0)
    table = DHTable(*(PLANAR[k][1].numpy() for k in ("a", "d", "alpha", "theta_off")))
    theta = torch.tensor([[math.pi / 2, 0.0]], dtype=torch.float64)
    torch.testing.assert_close(out[2:], pose_from_matrix(dh_chain(table).forward_kinematics(theta).get_matrix()))


def test_metrics_by_hand():
    target = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    pred = torch.tensor([[0.0, math.pi / 2], [0.0, 0.0]])
    target_pose = poses(target.tolist(), [4, 4])
    m = pose_metrics(pred, target, target_pose, torch.tensor([4, 4]), PLANAR)
    # Sample 1: tip at (0.3, 0.2) instead of (0.5, 0): 28.28 cm; yaw off by 90 deg -> Euler 30, geodesic 90.
    assert m["pos_err_cm_max"] == pytest.approx(100 * math.hypot(0.2, 0.2))
    assert m["pos_err_cm_mean"] == pytest.approx(50 * math.hypot(0.2, 0.2))
    assert m["orn_err_deg_max"] == pytest.approx(30.0)
    assert m["geo_err_deg_max"] == pytest.approx(90.0)
    assert m["geo_err_deg_median"] == pytest.approx(45.0)
    # R² over all angles: targets all 0 -> SS_tot = 0; torchmetrics returns 0 there, so use a varied case.
    target = torch.tensor([[0.1, 0.2], [0.3, 0.4]])
    pred = target + torch.tensor([[0.1, 0.0], [0.0, -0.1]])
    m = pose_metrics(pred, target, poses(target.tolist(), [4, 9]), torch.tensor([4, 9]), PLANAR)
    ss_res, ss_tot = 0.02, sum((v - 0.25) ** 2 for v in (0.1, 0.2, 0.3, 0.4))
    assert m["r2"] == pytest.approx(1 - ss_res / ss_tot, rel=1e-5)


def test_perfect_prediction():
    target = torch.rand(50, 2, dtype=torch.float64) * 6
    ids = torch.tensor([4, 9] * 25)
    m = pose_metrics(target.float(), target.float(), poses(target.tolist(), ids.tolist()), ids, PLANAR)
    assert m["r2"] == pytest.approx(1.0, abs=1e-6)
    assert m["pos_err_cm_max"] < 1e-4 and m["geo_err_deg_max"] < 1e-3
    table = format_table("validation", {**m, "samples": 50})
    assert "validation: 50 samples" in table and "pos_err_cm" in table and "geo_err_deg" in table
