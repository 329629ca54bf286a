"""Two CPU-side helpers of the training fast path, each measured in ``docs/performance.md``.

* :func:`onednn_linear`: ``F.linear`` computed by oneDNN. On CPU, ``torch.nn.functional.linear`` in
  float32 calls MKL's ``sgemm``, which on the CPUs measured here (AMD EPYC, AVX-512) runs the narrow
  products of GraphMatic's MLPs (150,000 x 35 x 35) at a third to a half of the rate oneDNN reaches on the
  same product written as a 1x1 convolution over a ``channels_last`` view (in bfloat16 the convolution
  is also faster than oneDNN's own matmul behind ``F.linear``). The view costs no copy (a
  ``(rows, in)`` matrix is exactly the ``channels_last`` layout of a ``(1, in, rows, 1)`` image) and
  autograd differentiates the convolution as usual. Version note: relies on
  ``torch.nn.functional.conv2d`` dispatching a ``channels_last`` float32 input to oneDNN
  (``aten::mkldnn_convolution``), true for torch 2.4 to 2.13 with more than one intra-op thread (on one thread
  torch 2.13 takes its own ``thnn_conv2d`` for a single-image 1x1 convolution: ``docs/performance.md``, "One thread
  and two"); ``tests/models/test_kernels.py`` checks the values and gradients, not the speed.
* :func:`chunked_mlp`: the layers of a plain ReLU MLP after its first, run over blocks of rows small enough to
  stay in the CPU's caches, keeping nothing for the backward pass but the input, which the backward pass runs
  forward again block by block. Autograd's MLP writes every layer's activations to memory, reads them back for
  the ReLU, again for the backward products and once more for the ReLU's backward: on a 6-DOF F step of 5000
  graphs (150,000 edge rows of 35 floats, 21 MB a layer) that is about a gigabyte moved per step, which bounds
  the step more than the products do (``docs/performance.md``, the memory roofline). Blocked, the step moves the
  input and the output once each way and computes the forward products twice.
* :func:`keep_freed_memory`: glibc returns large freed blocks to the system (``mmap`` / trimming), so
  every fresh activation of a training step page-faults and zeroes its pages again; on a 3-DOF step of
  5000 graphs that costs as much as the arithmetic. ``mallopt`` makes freed memory stay in the heap.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["onednn_linear", "chunked_mlp", "CHUNK_ROWS", "keep_freed_memory"]

#: Rows of a block of :func:`chunked_mlp` when none is given: 8192 rows of 35 float32 numbers are 1.1 MiB (the
#: training benchmark's ``chunked`` setting uses 4096, under its 1 MiB line; ``docs/performance.md``).
CHUNK_ROWS = 8192

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
_kept = False


def onednn_linear(x: Tensor, weight: Tensor, bias: Tensor | None = None) -> Tensor:
    """``F.linear(x, weight, bias)`` for float32 and bfloat16 CPU tensors, by oneDNN (see the module
    docstring). Under ``torch.autocast`` the convolution is cast like ``F.linear`` would be.

    Args:
        x: ``(..., in)`` inputs.
        weight: ``(out, in)``.
        bias: ``(out,)`` or ``None``.

    Returns:
        ``(..., out)``; other dtypes and devices fall back to ``F.linear``, and so does a layer of one output (the
        MLPs' last layer of phi_v): MKL's matrix-vector product is the faster there (15,000 x 32 -> 1, float32, two
        threads of the AMD EPYC: forward 63 us against 170, forward and backward 274 against 645; one training step
        of RG-N-3-2-32 7 % faster, ``docs/performance.md``).
    """
    if (x.device.type != "cpu" or x.dtype not in (torch.float32, torch.bfloat16) or x.numel() == 0
            or weight.shape[0] == 1):
        return F.linear(x, weight, bias)
    rows = x.reshape(-1, x.shape[-1])
    if not rows.is_contiguous():
        rows = rows.contiguous()
    image = rows.view(1, rows.shape[0], 1, rows.shape[1]).permute(0, 3, 1, 2)  # channels_last, no copy
    out = F.conv2d(image, weight.view(*weight.shape, 1, 1), bias)
    return out.permute(0, 2, 3, 1).reshape(*x.shape[:-1], weight.shape[0])


class _ChunkedMLP(torch.autograd.Function):
    """``relu(h) -> [linear -> relu] * (L - 1) -> linear`` block by block; see :func:`chunked_mlp`."""

    @staticmethod
    def forward(ctx, h: Tensor, chunk: int, *params: Tensor) -> Tensor:
        weights, biases = params[0::2], params[1::2]
        rows = h.reshape(-1, h.shape[-1])
        out = rows.new_empty(rows.shape[0], weights[-1].shape[0])
        for start in range(0, rows.shape[0], chunk):
            a = rows[start:start + chunk].clamp_min(0)
            for w, b in zip(weights[:-1], biases[:-1]):
                a = torch.addmm(b, a, w.t()).clamp_min_(0)
            torch.addmm(biases[-1], a, weights[-1].t(), out=out[start:start + chunk])
        ctx.save_for_backward(h, *params)
        ctx.chunk = chunk
        return out.reshape(*h.shape[:-1], out.shape[-1])

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        h, *params = ctx.saved_tensors
        weights, biases = params[0::2], params[1::2]
        chunk = ctx.chunk
        rows = h.reshape(-1, h.shape[-1])
        grads = grad_out.reshape(-1, grad_out.shape[-1])
        grad_h = torch.empty_like(rows) if ctx.needs_input_grad[0] else None
        grad_w = [torch.zeros_like(w) for w in weights]
        grad_b = [torch.zeros_like(b) for b in biases]
        for start in range(0, rows.shape[0], chunk):
            acts = [rows[start:start + chunk].clamp_min(0)]  # the block's activations, again
            for w, b in zip(weights[:-1], biases[:-1]):
                acts.append(torch.addmm(b, acts[-1], w.t()).clamp_min_(0))
            g = grads[start:start + chunk]
            for k in range(len(weights) - 1, -1, -1):
                grad_w[k].addmm_(g.t(), acts[k])
                grad_b[k].add_(g.sum(0))
                if k == 0 and grad_h is None:
                    break
                # through the ReLU (relu(x) > 0 exactly where x > 0), by the kernel of ReLU's own backward
                g = torch.ops.aten.threshold_backward(g @ weights[k], acts[k], 0)
            if grad_h is not None:
                grad_h[start:start + chunk] = g
        out = [grad_h.reshape(h.shape) if grad_h is not None else None, None]
        for gw, gb in zip(grad_w, grad_b):
            out += [gw, gb]
        return tuple(out)


def chunked_mlp(h: Tensor, weights: list[Tensor], biases: list[Tensor], chunk: int = CHUNK_ROWS) -> Tensor:
    """The rest of a plain ReLU MLP from its first layer's pre-activation ``h``: ``relu(h)``, then every later
    ``Linear`` (ReLU after each but the last), computed over blocks of ``chunk`` rows (see the module docstring).

    The same function as ``torch_geometric.nn.MLP`` after its first layer (no norm, no dropout; the tests check
    values and gradients); products by ``torch.addmm``; float32 or float64, CPU or not (on a GPU it saves memory,
    not time). ``h`` is not modified.

    Args:
        h: ``(..., in)`` the first layer's output before its ReLU.
        weights: ``(out_k, in_k)`` of the later layers, in order.
        biases: ``(out_k,)`` of the later layers.
        chunk: rows per block (default: :data:`CHUNK_ROWS`).

    Returns:
        ``(..., out)``.
    """
    params = [p for pair in zip(weights, biases) for p in pair]
    return _ChunkedMLP.apply(h, chunk, *params)


def keep_freed_memory() -> bool:
    """Keep freed memory in the process's heap instead of returning it to the system (glibc only).

    Called once by the command line and the benchmarks before training; a no-op elsewhere. The cost is
    that the resident memory stays at its peak. Returns whether it took effect.
    """
    global _kept
    if _kept:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int  # int mallopt(int, int)
    # Thresholds far above any tensor of a step: no mmap for large blocks, no trimming of the heap top.
    ok = mallopt(_M_MMAP_THRESHOLD, 1 << 30) == 1 and mallopt(_M_TRIM_THRESHOLD, 2**31 - 1) == 1
    _kept = ok
    return ok
