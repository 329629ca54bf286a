"""Two CPU-side helpers of the training fast path, each measured in ``docs/performance.md``.

* :func:`onednn_linear`: ``F.linear`` computed by oneDNN. On CPU, ``torch.nn.functional.linear`` in
  float32 calls MKL's ``sgemm``, which on the CPUs measured here (AMD EPYC, AVX-512) runs the narrow
  products of GraphMatic's MLPs (150,000 x 35 x 35) at a third to a half of the rate oneDNN reaches on the
  same product written as a 1x1 convolution over a ``channels_last`` view (in bfloat16 the convolution
  is also faster than oneDNN's own matmul behind ``F.linear``). The view costs no copy (a
  ``(rows, in)`` matrix is exactly the ``channels_last`` layout of a ``(1, in, rows, 1)`` image) and
  autograd differentiates the convolution as usual. Version note: relies on
  ``torch.nn.functional.conv2d`` dispatching a ``channels_last`` float32 input to oneDNN
  (``aten::mkldnn_convolution``), true for torch 2.4 to 2.13; ``tests/models/test_kernels.py`` checks the
  values and gradients, not the speed.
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

__all__ = ["onednn_linear", "keep_freed_memory"]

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
        ``(..., out)``; other dtypes and devices fall back to ``F.linear``.
    """
    if x.device.type != "cpu" or x.dtype not in (torch.float32, torch.bfloat16) or x.numel() == 0:
        return F.linear(x, weight, bias)
    rows = x.reshape(-1, x.shape[-1])
    if not rows.is_contiguous():
        rows = rows.contiguous()
    image = rows.view(1, rows.shape[0], 1, rows.shape[1]).permute(0, 3, 1, 2)  # channels_last, no copy
    out = F.conv2d(image, weight.view(*weight.shape, 1, 1), bias)
    return out.permute(0, 2, 3, 1).reshape(*x.shape[:-1], weight.shape[0])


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
