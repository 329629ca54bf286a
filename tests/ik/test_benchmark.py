"""``benchmarks/ik.py`` on a tiny fit: every method's keys, figures that add up, and one independent scoring."""

import json

import numpy as np
import torch

from benchmarks import ik
from graphmatic_pl.ik import LearnedIK, solve
from graphmatic_pl.run_folder import best_checkpoint
from tests.closed_form import dof3_pose


def test_the_benchmark_reports_every_method_with_the_issues_keys(rg_fit, de_fit, tmp_path):
    out = tmp_path / "ik.json"
    result = ik.main(["--models", f"dof3={best_checkpoint(rg_fit)}", f"dof3_de={best_checkpoint(de_fit)}",
                      "--targets", "60", "--repeats", "1", "--latency", "3", "--kinematics-sizes", "1", "300",
                      "--json", str(out)])
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    for label, methods in (("dof3", ik.METHODS), ("dof3_de", [m for m in ik.METHODS if m != "dls_reference"])):
        for method in methods:
            key = f"{label}_{method}"
            for suffix in ("success", "solves_per_s", "pos_err_mm_median", "iterations_mean"):
                assert np.isfinite(result[f"{key}_{suffix}"]), (key, suffix)
            assert 0 <= result[f"{key}_success"] <= 1
            assert abs(result[f"{key}_solves_per_s"] * result[f"{key}_seconds"] - 60) < 1e-6
            assert result[f"{key}_pos_err_mm_median"] <= result[f"{key}_pos_err_mm_p95"]
        assert f"{label}_dls_reference_success" not in result or label == "dof3"
        assert result[f"{label}_learned_iterations_mean"] == 0
        for method in ("refined", "pk_pinv"):
            assert result[f"{label}_{method}_latency_ms_median"] > 0
    assert result["dof3_settings"]["mode"] == "rg" and result["dof3_de_settings"]["mode"] == "de"
    # from theta_ref (within 10 degrees) the refinement solves every target
    assert result["dof3_dls_reference_success"] == 1.0
    for path in ("matrices", "entrywise"):
        assert result[f"kinematics_{path}_us_per_call_300"] > 0
    assert 0 < result["kinematics_peak_share"] < 1


def test_the_independent_scoring_agrees_with_the_closed_form(rg_fit):
    targets = ik.load_targets(best_checkpoint(rg_fit), 40, 0, None)
    sol = solve(LearnedIK.from_checkpoint(best_checkpoint(rg_fit)), targets["pose"], targets["dh"],
                targets["theta_ref"])
    pos_err, rot_err = ik.score(sol.theta, targets["table"], targets["pose"])
    table = targets["table"]
    p, _ = dof3_pose(sol.theta.numpy(), table.d[0], table.a[1], table.a[2])
    np.testing.assert_allclose(pos_err.numpy(), np.linalg.norm(p - targets["pose"][:, :3].numpy(), axis=1),
                               atol=1e-12)
    torch.testing.assert_close(pos_err, sol.pos_err, atol=1e-9, rtol=0)
    torch.testing.assert_close(rot_err, sol.rot_err, atol=1e-6, rtol=0)
