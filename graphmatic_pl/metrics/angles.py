"""Joint-angle measures: the paper's (plain MSE and R² of the angles as numbers) and a wrapped one (angles on the
circle), each with the constant that is best under it.

The paper trains and scores on "the joint angles theta" with "Mean Squared Error" and "R²" (Section IV,
Table VI) and reads R² near 0 as "not better than always predicting the mean of the target variable": the
angles taken as plain numbers in [0, 2 pi). That measure counts 359 deg against 1 deg as an error of 358 deg;
the wrapped measure counts it as 2 deg. Every split is scored under both (``docs/metrics.md``), each beside
its own baseline, the constant that is best under it:

* paper measure: the per-joint arithmetic mean (the least-squares constant);
* wrapped measure: the per-joint least-squares constant on the circle (:func:`wrapped_mean`), which is
  neither the arithmetic nor the circular mean ``atan2(mean sin, mean cos)`` (that one minimises the
  chord, ``1 - cos``, not the squared arc).

R² follows torchmetrics' ``R2Score`` on the flattened angles (the module logs that during training):
``1 - SS_res / SS_tot`` with ``SS_tot`` about the best constant of all evaluated angles pooled.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["wrap_angle", "angle_mse", "angle_r2", "wrapped_mean", "MEASURES"]

#: Measures of joint-angle error by name: whether it wraps differences onto the circle.
MEASURES = {"paper": False, "wrapped": True}
_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: Tensor) -> Tensor:
    """Angles wrapped into [-pi, pi), elementwise (radians)."""
    return torch.remainder(angle + math.pi, _TWO_PI) - math.pi


def _residual(pred: Tensor, target: Tensor, wrapped: bool | Tensor) -> Tensor:
    diff = pred.double() - target.double()
    if isinstance(wrapped, Tensor):  # per joint: a sliding joint's travel is never wrapped
        return torch.where(wrapped.to(diff.device), wrap_angle(diff), diff)
    return wrap_angle(diff) if wrapped else diff


def angle_mse(pred: Tensor, target: Tensor, wrapped: bool | Tensor = False) -> float:
    """Mean squared joint-angle error over all joints and samples, rad².

    Args:
        pred, target: (B, n) joint angles, radians (``pred`` may also be (n,), a constant).
        wrapped: difference on the circle (``True``) or as plain numbers (``False``, the paper's); or (n,) bool,
            per joint (the wrapped measure of a family with sliding joints: their travels, metres, as numbers).
    """
    return float(torch.mean(_residual(pred, target, wrapped) ** 2))


def angle_r2(pred: Tensor, target: Tensor, wrapped: bool = False) -> float:
    """R² of the joint angles, all joints pooled: ``1 - SS_res / SS_tot``.

    ``SS_tot`` is the squared error of the best constant of the pooled ``target`` under the same measure: the
    arithmetic mean (as torchmetrics' ``r2_score`` on flattened tensors), or :func:`wrapped_mean` when
    ``wrapped``.

    Args:
        pred, target: (B, n) joint angles, radians.
        wrapped: see :func:`angle_mse`.
    """
    target = target.double()
    ss_res = torch.sum(_residual(pred, target, wrapped) ** 2)
    if isinstance(wrapped, Tensor):  # per joint: the turning joints pooled on the circle, the sliding ones as numbers
        ss_tot = sum(_pooled_ss(target[:, wrapped == turn], bool(turn)) for turn in (True, False)
                     if bool((wrapped == turn).any()))
    else:
        ss_tot = _pooled_ss(target, wrapped)
    return float(1.0 - ss_res / ss_tot)


def _pooled_ss(target: Tensor, wrapped: bool) -> Tensor:
    """The squared error of ``target``'s columns pooled, around their best constant under the measure."""
    flat = target.reshape(-1, 1)
    centre = wrapped_mean(flat) if wrapped else flat.mean(0)
    return torch.sum(_residual(centre, flat, wrapped) ** 2)


def wrapped_mean(theta: Tensor, wrapped: Tensor | None = None) -> Tensor:
    """Per-column constant ``c`` that minimises ``sum_i wrap(theta_i - c)²``: the least-squares mean on the
    circle (the Fréchet mean under arc length), in [0, 2 pi).

    Exact, in O(N log N) a column: ``f(c)`` is a sum of quadratics whose branch (which samples wrap by
    ``+- 2 pi``) changes only where ``c`` passes a sample's antipode, and it has a concave kink there, so every
    minimum is the stationary point of one branch, ``c = mean(theta) + 2 pi k / N`` for an integer ``k``, that
    lies inside its own branch. All ``2N + 1`` branches are tried with prefix sums.

    Args:
        theta: (N, n) angles, radians (any range).
        wrapped: (n,) bool, the columns on the circle (default: ``None``, all); the others (a sliding joint's
            travel) get their arithmetic mean.

    Returns:
        (n,) float64, radians in [0, 2 pi) (the arithmetic means as they are).
    """
    plain = theta.double()
    theta = torch.remainder(plain, _TWO_PI)
    return torch.stack([_wrapped_mean_1d(theta[:, j]) if wrapped is None or bool(wrapped[j]) else plain[:, j].mean()
                        for j in range(theta.shape[1])])


def _wrapped_mean_1d(theta: Tensor) -> Tensor:
    x = torch.sort(theta).values
    n = len(x)
    total, total_sq = x.sum(), (x * x).sum()
    prefix = torch.cat([x.new_zeros(1), torch.cumsum(x, 0)])  # prefix[m] = sum of the m smallest
    m = torch.arange(n + 1, dtype=x.dtype)
    best_c, best_f = x.new_tensor(0.0), x.new_tensor(math.inf)
    # Branch "top m shifted by -2 pi" (c in [0, pi)) and "bottom m shifted by +2 pi" (c in [pi, 2 pi)).
    for sign in (-1.0, 1.0):
        shifted = (total - prefix[n - m.long()]) if sign < 0 else prefix[m.long()]
        s = total + sign * _TWO_PI * m
        sq = total_sq + 2 * sign * _TWO_PI * shifted + (_TWO_PI ** 2) * m
        c = s / n
        f = sq - n * c * c
        # The branch is consistent if exactly the m samples it shifts lie beyond c's antipode.
        if sign < 0:
            antipode = c + math.pi
            below = torch.searchsorted(x, antipode, right=False)  # samples < antipode
            valid = (n - below == m) & (c >= 0) & (c < math.pi + 1e-12)
        else:
            antipode = c - math.pi
            below = torch.searchsorted(x, antipode, right=False)
            valid = (below == m) & (c >= math.pi - 1e-12) & (c < _TWO_PI)
        if valid.any():
            fv = torch.where(valid, f, torch.full_like(f, math.inf))
            k = int(torch.argmin(fv))
            if fv[k] < best_f:
                best_f, best_c = fv[k], c[k]
    best_c = torch.remainder(best_c, _TWO_PI)
    return torch.where(best_c >= _TWO_PI - 1e-12, best_c - _TWO_PI, best_c)  # remainder(-1e-17, 2 pi) is 2 pi
