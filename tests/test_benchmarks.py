"""The training benchmark on a tiny dataset: the keys the docs and the issue name, and figures that add up."""

from __future__ import annotations

import json

import pytest

from benchmarks import _common, train
from graphmatic_pl._compat import cpu_has_native_bf16


@pytest.mark.slow
def test_train_benchmark_reports_rates_flops_and_peak_shares(tmp_path):
    out = tmp_path / "train.json"
    result = train.main(["--models", "rg_n_3_2_32", "--variants", "eager", "split_first", "reference", "default",
                         "--samples-per-config", "300",
                         "--configs", "3", "--steps", "2", "--warmup", "1", "--repeats", "1", "--batch-size", "100",
                         "--gemm-sizes", "256", "--root", str(tmp_path / "data"), "--json", str(out)])
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    for key in ("gemm_fp32_gflops", "gemm_bf16_gflops", "gemm_fp32_onednn_gflops", "gemm_fp32_narrow_gflops"):
        assert result[key] > 0, key
    name = "rg_n_3_2_32"
    for variant in ("eager", "default"):
        rate, gflops = result[f"{name}_{variant}_graphs_per_s"], result[f"{name}_{variant}_gflops"]
        steps_per_s = rate / 100
        flops = result[f"{name}_{variant}_flops_per_step"]
        assert flops > 0 and abs(gflops - flops * steps_per_s / 1e9) <= 1e-6 * gflops
        step_ms = result[f"{name}_{variant}_step_ms"]
        assert abs(step_ms - 1000 / steps_per_s) <= 1e-6 * step_ms
    assert result[f"{name}_graphs_per_s"] == result[f"{name}_default_graphs_per_s"]
    assert result[f"{name}_gflops"] == result[f"{name}_default_gflops"]
    # the default's share is of the peak of its dtype: message_precision "auto" resolves per CPU
    assert result[f"{name}_default_settings"]["fused"] is True  # defaults.yaml's AdamW
    precision = result[f"{name}_default_settings"]["message_precision"]
    assert precision == ("bf16" if cpu_has_native_bf16() else "32")
    peak = result["gemm_bf16_gflops" if precision == "bf16" else "gemm_fp32_gflops"]
    assert result[f"{name}_peak_share"] == result[f"{name}_gflops"] / peak
    assert result[f"{name}_speedup"] == result[f"{name}_graphs_per_s"] / result[f"{name}_eager_graphs_per_s"]
    # against the plain eager reference, overall and repeat by repeat
    reference = result[f"{name}_reference_graphs_per_s"]
    assert result[f"{name}_speedup_reference"] == result[f"{name}_graphs_per_s"] / reference
    assert result[f"{name}_speedup_reference_all"] == [
        d / r for d, r in zip(result[f"{name}_default_all_graphs_per_s"], result[f"{name}_reference_all_graphs_per_s"])]
    # the memory roofline: the large operands' bytes per step over the step's time, against the measured bandwidth
    assert result["memory_copy_gbs"] > 0 and result["memory_add_gbs"] > 0
    for variant in ("eager", "default"):
        key = f"{name}_{variant}"
        assert result[f"{key}_bytes_per_step"] >= result[f"{key}_large_bytes_per_step"] >= 0
        gbs = result[f"{key}_large_bytes_per_step"] / (result[f"{key}_step_ms"] / 1000) / 1e9
        assert result[f"{key}_large_gbs"] == pytest.approx(gbs)
        assert result[f"{key}_bandwidth_share"] == pytest.approx(gbs / result["memory_add_gbs"])
    # The eager setting counts the products of PyG's per-edge propagate; the default's first layer on the gathered
    # edges runs the same ones, and the split first layer fewer for the same function.
    assert result[f"{name}_default_flops_per_step"] == result[f"{name}_eager_flops_per_step"]
    assert result[f"{name}_split_first_flops_per_step"] < result[f"{name}_eager_flops_per_step"]


def test_train_benchmark_steps_the_modules_own_optimizer_and_schedule():
    """What ``fit`` builds (defaults.yaml through the module's configure_optimizers), with only ``fused`` set."""
    import torch

    from graphmatic_pl.models.module import OneCycleThenHold

    for fused in (True, False):
        module = _common.configured_module(hidden_units=8, optimizer_fused=fused)
        step = _common.TrainStep(module, steps_per_epoch=3)
        assert type(step.optimizer) is torch.optim.AdamW and step.optimizer.defaults["fused"] is fused
        assert step.optimizer.defaults["lr"] == 0.002 and step.optimizer.defaults["weight_decay"] == 0.01
        # defaults.yaml's one-cycle over 200 epochs of 3 steps
        assert type(step.scheduler) is OneCycleThenHold and step.scheduler.total_steps == 600


def test_operand_bytes_counts_inputs_and_outputs_and_the_large_ones_apart():
    import torch

    small, large = torch.ones(10), torch.ones(1000)
    with train.OperandBytes(large=1000) as moved:
        torch.add(small, small)  # 3 x 40 bytes
        torch.mul(large, 2.0)  # 2 x 4000 bytes (the scalar is no tensor)
    assert moved.total == 3 * 40 + 2 * 4000 and moved.large == 2 * 4000
