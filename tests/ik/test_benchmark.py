"""``benchmarks/ik.py`` on a tiny fit: every method's keys, figures that add up, and one independent scoring."""

import json

import numpy as np
import pytest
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
    de_methods = [m for m in ik.METHODS if not m.startswith("dls_reference") and m != "pk_pinv_reference"]
    for label, methods in (("dof3", ik.METHODS), ("dof3_de", de_methods)):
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
    # from theta_ref (within 10 degrees) the refinement solves every target; further off, fewer
    assert result["dof3_dls_reference_success"] == 1.0
    assert result["dof3_dls_reference_60_success"] <= result["dof3_dls_reference_30_success"] <= 1.0
    for path in ("matrices", "entrywise"):
        assert result[f"kinematics_{path}_us_per_call_300"] > 0
    assert 0 < result["kinematics_peak_share"] < 1
    for label in ("dof3", "dof3_de"):  # the forward pass against the float32 product peak
        assert result[f"{label}_learned_flops_per_target"] > 0
        assert 0 < result[f"{label}_learned_peak_share"] < 1
        assert result[f"{label}_learned_floor_us_per_target"] < result[f"{label}_learned_us_per_target"]
        assert result[f"{label}_learned_unblocked_us_per_target"] > 0
        assert result[f"{label}_learned_split_first_us_per_target"] > 0


def test_the_forward_floor_counts_the_products_a_prediction_runs(monkeypatch):
    """forward_floor on a stand-in model whose prediction is one (B, 7) x (7, 5) product: 70 FLOPs a target,
    whatever else it computes; the blocked and whole-tensor forwards timed in turn, the blocks given back; and the
    figures derived from them and from the refinement's time."""
    class Model:
        module = torch.nn.Module()
        module.chunk_rows, module.first_layer = 5, "gather"
        seen = []

        def predict(self, pose, dh, reference):
            self.seen.append((len(pose), self.module.chunk_rows, self.module.first_layer))
            return torch.sin(pose[:, :7]) @ torch.ones(7, 5, dtype=pose.dtype)

    monkeypatch.setattr(ik, "gemm_gflops", lambda dtype=torch.float64, size=2048: 35.0)
    targets = {"pose": torch.rand(300, 7, dtype=torch.float64), "dh": None}
    r = ik.forward_floor(Model(), targets, None, refine_seconds=0.015, rows=100, repeats=2)
    # counted on 100 rows, then one warm-up each, then blocked, whole and split first layer in turn
    settings = [(300, 5, "gather"), (300, None, "gather"), (300, 5, "split")]
    assert Model.seen == [(100, 5, "gather"), *settings * 3]
    assert (Model.module.chunk_rows, Model.module.first_layer) == (5, "gather")
    assert r["learned_flops_per_target"] == 70
    assert r["learned_gflops"] == pytest.approx(70 * 300 / (r["learned_us_per_target"] * 300 * 1e-6) / 1e9)
    assert r["learned_peak_share"] == pytest.approx(r["learned_gflops"] / 35.0)
    assert r["learned_floor_us_per_target"] == pytest.approx(70 / 35e9 * 1e6)
    assert r["learned_us_per_target"] > 0 and r["learned_unblocked_us_per_target"] > 0
    assert r["learned_split_first_us_per_target"] > 0
    assert r["refinement_us_per_target"] == pytest.approx(50.0)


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


def test_the_every_solution_benchmark_reports_the_issues_keys(ik_fit, tmp_path):
    out = tmp_path / "solutions.json"
    result = ik.main(["--models", f"dof3={best_checkpoint(ik_fit)}", "--solutions", "2", "4", "--tenfold", "2",
                      "--solution-targets", "12", "--oracle-starts", "40", "--pk-targets", "4", "--pk-chunk", "2",
                      "--latency-targets", "2", "--kinematics-sizes", "--oracle-cache", str(tmp_path / "oracle"),
                      "--json", str(out)])
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    for split in ("extrapolation", "validation"):
        oracle = result[f"dof3_{split}_oracle"]
        assert oracle["kind"].startswith("random-union") and oracle["solutions_mean"] == 1.0  # one per 3-DOF pose
        for method, ks in (("learned_multi", (2, 4)), ("dls_random", (2, 4, 20)), ("pk_pinv", (2, 4))):
            for k in ks:
                key = f"dof3_{split}_{method}_k{k}"
                for figure in ("success", "coverage", "distinct_mean", "solves_per_s"):
                    assert np.isfinite(result[f"{key}_{figure}"]), (key, figure)
                assert 0 <= result[f"{key}_coverage"] <= 1 and 0 <= result[f"{key}_success"] <= 1
                # a 3-DOF pose has one solution: a merge that kept repeats would count more
                assert result[f"{key}_distinct_mean"] <= 1.0
        for method in ("learned_multi", "dls_random"):
            assert result[f"dof3_{split}_{method}_k4_best_pos_cm_mean"] >= 0
            assert result[f"dof3_{split}_{method}_k4_latency_ms_median"] > 0
    assert len(list((tmp_path / "oracle").glob("*.pt"))) == 2  # cached: a rerun reads them
    again = ik.main(["--models", f"dof3={best_checkpoint(ik_fit)}", "--solutions", "2", "--tenfold", "0",
                     "--solution-targets", "12", "--oracle-starts", "40", "--pk-targets", "0", "--latency-targets",
                     "1", "--kinematics-sizes", "--oracle-cache", str(tmp_path / "oracle"), "--splits", "validation"])
    assert again["dof3_validation_oracle"]["kind"].endswith("cached)")


def test_draws_per_solution_reaches_a_sampling_head_only():
    """--draws-per-solution M: M x K candidates for a head whose candidates are draws (the flow's); solve's own rule
    (None) for ranked hypotheses, a single head, or without the option."""
    from types import SimpleNamespace

    from benchmarks._solutions import _draws

    def model(head):
        return SimpleNamespace(module=SimpleNamespace(head=head))

    flow, wta = SimpleNamespace(draws=True), SimpleNamespace(draws=False)
    assert _draws(model(flow), 32, SimpleNamespace(draws_per_solution=8)) == 256
    assert _draws(model(flow), 32, SimpleNamespace(draws_per_solution=None)) is None
    assert _draws(model(flow), 32, SimpleNamespace()) is None
    assert _draws(model(wta), 32, SimpleNamespace(draws_per_solution=8)) is None
    assert _draws(model(None), 32, SimpleNamespace(draws_per_solution=8)) is None


@pytest.mark.slow  # a benchmark's wiring (3.4 s): the whole suite, not the fast set
def test_the_benchmark_refines_the_draws_it_counts(ik_fit, tmp_path, monkeypatch):
    """With --draws-per-solution, the batch solve, the single-pose latency solve and the starts the best-of-K figure
    scores all take the same number of draws (here forced onto the tiny WTA fit, whose head ignores the option)."""
    from benchmarks import _solutions

    seen = []
    monkeypatch.setattr(_solutions, "_draws", lambda model, k, args: args.draws_per_solution * k)
    monkeypatch.setattr(_solutions, "solve",
                        lambda *a, f=_solutions.solve, **kw: seen.append(kw["draws"]) or f(*a, **kw))
    spread = LearnedIK.spread_candidates
    monkeypatch.setattr(LearnedIK, "spread_candidates",
                        lambda self, *a, **kw: seen.append(("starts", a[3])) or spread(self, *a, **kw))
    result = ik.main(["--models", f"dof3={best_checkpoint(ik_fit)}", "--solutions", "2", "--tenfold", "0",
                      "--solution-targets", "4", "--oracle-starts", "10", "--pk-targets", "0", "--latency-targets",
                      "1", "--oracle-cache", str(tmp_path / "oracle"), "--splits", "validation",
                      "--draws-per-solution", "3"])
    # the benchmark's own starts first, then the batch solve and the latency solves (each spreading its draws itself)
    assert seen[:2] == [("starts", 6), 6] and seen.count(6) >= 2
    assert all((x[1] if isinstance(x, tuple) else x) == 6 for x in seen)
    assert result["dof3_solutions_settings"]["draws_per_solution"] == 3
    with pytest.raises(SystemExit):
        ik.main(["--models", f"dof3={best_checkpoint(ik_fit)}", "--solutions", "2", "--draws-per-solution", "0"])


@pytest.mark.slow
def test_the_speed_benchmark_reports_the_issues_figures_beside_its_peers(tmp_path):
    """``--speed`` on small sizes: every figure finite, the compiled and torch paths solving the same targets, the
    peers' figures present, and the table the JSON keeps."""
    pytest.importorskip("eaik")
    out = tmp_path / "speed.json"
    result = ik.main(["--speed", "--speed-rows", "300", "--speed-poses", "40", "--repeats", "1", "--json", str(out)])
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    assert result["refine_dof6_compiled_success"] == result["refine_dof6_torch_success"] > 0.9
    assert result["refine_dof6_compiled_iterations_mean"] == result["refine_dof6_torch_iterations_mean"] > 1
    for key in ("refine_dof6_compiled_row_iterations_per_s", "ur5_eaik_batched_1t_us_per_pose", "ur5_eaik_single_us",
                "ur5_analytic_batched_us_per_pose", "ur5_auto_single_us", "ur5_refiner_single_us",
                "compile_seconds_fresh", "compile_seconds_cached"):
        assert np.isfinite(result[key]) and result[key] > 0, key
    # the analytic sets are EAIK's exact answers: as many solutions per pose on average
    assert abs(result["ur5_analytic_solutions_mean"] - result["ur5_eaik_solutions_mean"]) < 0.1
    assert result["ur5_refine_near_success"] == 1.0 and "| refine, compiled, dof6" in result["table"]
