"""The training benchmark on a tiny dataset: the keys the docs and the issue name, and figures that add up."""

from __future__ import annotations

import json

from benchmarks import train
from graphmatic_pl.models.module import cpu_has_native_bf16


def test_train_benchmark_reports_rates_flops_and_peak_shares(tmp_path):
    out = tmp_path / "train.json"
    result = train.main(["--models", "rg_n_3_2_32", "--variants", "eager", "default", "--samples-per-config", "300",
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
    precision = result[f"{name}_default_settings"]["message_precision"]
    assert precision == ("bf16" if cpu_has_native_bf16() else "32")
    peak = result["gemm_bf16_gflops" if precision == "bf16" else "gemm_fp32_gflops"]
    assert result[f"{name}_peak_share"] == result[f"{name}_gflops"] / peak
    assert result[f"{name}_speedup"] == result[f"{name}_graphs_per_s"] / result[f"{name}_eager_graphs_per_s"]
    # The eager setting counts the products of PyG's per-edge propagate; the fast path's split first layer
    # computes fewer of them for the same function.
    assert result[f"{name}_default_flops_per_step"] < result[f"{name}_eager_flops_per_step"]
