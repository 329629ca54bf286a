"""The fast path's CPU helpers: oneDNN products equal F.linear, in values and gradients."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from graphmatic_pl.models.kernels import keep_freed_memory, onednn_linear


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


def test_keep_freed_memory_is_idempotent():
    first = keep_freed_memory()
    assert keep_freed_memory() == first
