"""The fast path's CPU helpers: oneDNN products equal F.linear, in values and gradients."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch
import torch.nn.functional as F

from graphmatic_pl.models.kernels import onednn_linear


@pytest.mark.parametrize("shape", [(7, 5), (3, 4, 5), (2, 3, 4, 5)])
@pytest.mark.parametrize("bias", [True, False])
def test_onednn_linear_is_f_linear(shape, bias):
    torch.manual_seed(0)
    x = torch.randn(*shape, requires_grad=True)
    w = torch.randn(6, shape[-1], requires_grad=True)
    b = torch.randn(6, requires_grad=True) if bias else None
    out = onednn_linear(x, w, b)
    ref = F.linear(x, w, b)
    assert out.shape == ref.shape == (*shape[:-1], 6)
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)
    g = torch.randn_like(ref)
    grads = torch.autograd.grad(out, [x, w] + ([b] if bias else []), g)
    expected = torch.autograd.grad(ref, [x, w] + ([b] if bias else []), g)
    for got, want in zip(grads, expected):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-4)


def test_onednn_linear_leaves_a_layer_of_one_output_to_f_linear(monkeypatch):
    """A single output (phi_v's last layer) by F.linear (measured faster there, docs/performance.md), the others by
    the convolution; the same values either way."""
    import graphmatic_pl.models.kernels as kernels

    convolutions = []
    monkeypatch.setattr(kernels.F, "conv2d", lambda *a, f=F.conv2d: convolutions.append(a[1].shape[0]) or f(*a))
    x = torch.randn(50, 8)
    for outputs in (1, 2):
        w, b = torch.randn(outputs, 8), torch.randn(outputs)
        torch.testing.assert_close(onednn_linear(x, w, b), F.linear(x, w, b), rtol=1e-5, atol=1e-5)
    assert convolutions == [2]


def test_onednn_linear_takes_non_contiguous_and_other_dtypes():
    x = torch.randn(5, 4, 3).transpose(0, 1)  # (4, 5, 3), not contiguous
    w = torch.randn(2, 3)
    torch.testing.assert_close(onednn_linear(x, w), F.linear(x, w), rtol=1e-5, atol=1e-5)
    x64, w64 = x.double(), w.double()  # float64: F.linear itself
    torch.testing.assert_close(onednn_linear(x64, w64), F.linear(x64, w64))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = onednn_linear(x, w)
    assert out.dtype == torch.bfloat16
    torch.testing.assert_close(out.float(), F.linear(x, w), rtol=0.02, atol=0.05)


_RSS_AFTER_FREE = """
import sys, torch
from graphmatic_pl.models.kernels import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory() and keep_freed_memory()
def rss_mib():
    return int(next(l for l in open("/proc/self/status") if l.startswith("VmRSS")).split()[1]) / 1024
before = rss_mib()
x = torch.ones(64 << 18)  # 64 MiB, touched
del x
print(rss_mib() - before)
"""


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_keep_freed_memory_keeps_a_freed_block_in_the_heap():
    """glibc gives a freed 64 MiB block back to the system (it was mmapped); kept, it stays resident."""
    grown = {}
    for mode in ("default", "keep"):
        out = subprocess.run([sys.executable, "-c", _RSS_AFTER_FREE, mode], capture_output=True, text=True, check=True)
        grown[mode] = float(out.stdout.strip().splitlines()[-1])
    assert grown["default"] < 16 and grown["keep"] > 48, grown


@pytest.mark.parametrize(("capability", "gemm", "bf16"), [("AVX512", "onednn", None), ("AVX2", "aten", False),
                                                           ("DEFAULT", "aten", False)])
def test_gemm_auto_is_onednn_where_avx512_runs_and_aten_elsewhere(monkeypatch, capability, gemm, bf16):
    """The rule of docs/performance.md, keyed on the ISA ATen dispatches: an AVX2-only CPU (or one capped to AVX2 by
    ATEN_CPU_CAPABILITY) trains with ATen's products and float32 messages; a given gemm is kept."""
    from graphmatic_pl import _compat
    from graphmatic_pl.models.module import GraphMaticModule

    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: capability)
    assert _compat.cpu_gemm() == (gemm if torch.backends.mkldnn.is_available() else "aten")
    if bf16 is not None:
        assert _compat.cpu_has_native_bf16() is bf16
    assert GraphMaticModule(hidden_units=8).conv.gemm == _compat.cpu_gemm()
    assert GraphMaticModule(hidden_units=8, gemm="onednn").conv.gemm == "onednn"
    assert GraphMaticModule(hidden_units=8, gemm="aten").conv.gemm == "aten"
