"""The paper's distinctness rule: accept a sample only if it is more than 1 degree (L-inf) from all
samples accepted before it in the same configuration, angles compared on the circle.

The rule is sequential (which sample survives depends on the order), so :class:`DistinctFilter` is
fed the candidate stream in order, in batches of any size, and gives the same answer as the O(n^2)
loop over the stream whatever the batching. It is exact and sub-quadratic: scipy's ``cKDTree`` with a
periodic ``boxsize`` finds every pair within the threshold.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["DistinctFilter", "joint_space_capacity", "circular_linf"]

#: Candidates per run when a batch is crowded (see :meth:`DistinctFilter.add`).
_RUN = 1024


def circular_linf(x: np.ndarray, y: np.ndarray, period: np.ndarray) -> np.ndarray:
    """L-inf distance of (..., n) angle arrays with per-dimension ``period`` (``inf``: no wrap-around)."""
    diff = np.abs(x - y)
    wrapped = np.where(np.isfinite(period), np.minimum(diff, np.abs(period - diff)), diff)
    return wrapped.max(axis=-1)


def joint_space_capacity(widths_deg: np.ndarray, periodic: np.ndarray, threshold_deg: float = 1.0) -> int:
    """An upper bound on the number of samples pairwise more than ``threshold_deg`` apart (L-inf).

    Open cubes of side t = ``threshold_deg`` around such samples are disjoint. On a full-turn joint of
    w degrees they fit in a circle of w, on an interval joint in w + t (half a cube may stick out at
    each end), so N t^n < prod(L_i): N <= ceil(prod(L_i) / t^n) - 1. A necessary condition only: random
    sequential sampling jams well below it, which the generator detects while sampling.
    """
    volume = 1.0
    for width, wraps in zip(np.asarray(widths_deg, dtype=float), np.asarray(periodic, dtype=bool)):
        volume *= (width if wraps else width + threshold_deg) / threshold_deg
    return max(math.ceil(volume) - 1, 1)


class DistinctFilter:
    """Streaming, exact L-inf distinctness filter of joint-angle samples (degrees).

    Args:
        low_deg: (n,) lower end of each joint's range, degrees.
        width_deg: (n,) width of each joint's range, degrees.
        periodic: (n,) whether each joint wraps around (a full 360-degree turn).
        threshold_deg: samples must be more than this apart (default: 1.0).
        workers: threads of the k-d tree queries (default: 1).
    """

    def __init__(
        self,
        low_deg: np.ndarray,
        width_deg: np.ndarray,
        periodic: np.ndarray,
        threshold_deg: float = 1.0,
        workers: int = 1,
    ) -> None:
        self.low = np.asarray(low_deg, dtype=np.float64)
        self.periodic = np.asarray(periodic, dtype=bool)
        width = np.asarray(width_deg, dtype=np.float64)
        self.threshold = float(threshold_deg)
        # Non-periodic joints get a box wide enough that no wrapped distance is within threshold.
        self.boxsize = np.where(self.periodic, width, width + 2.0 * self.threshold + 1.0)
        self.period = np.where(self.periodic, width, np.inf)
        self.workers = workers
        # Accepted samples, as a list of k-d trees merged like a binary counter so that both the number
        # of trees and the total rebuild work stay logarithmic in the number of batches.
        self._trees: list[cKDTree] = []
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def _to_box(self, theta_deg: np.ndarray) -> np.ndarray:
        x = np.asarray(theta_deg, dtype=np.float64) - self.low
        x = np.where(self.periodic, np.mod(x, self.boxsize), x)
        # np.mod can return the period itself for values a hair below it; cKDTree needs [0, box).
        return np.where(x >= self.boxsize, x - self.boxsize, x)

    def _tree(self, x: np.ndarray) -> cKDTree:
        return cKDTree(x, boxsize=self.boxsize, balanced_tree=False, compact_nodes=False)

    def add(self, theta_deg: np.ndarray) -> np.ndarray:
        """Feed the next candidates of the stream, in order; the accepted ones join the set.

        Args:
            theta_deg: (B, n) candidate joint angles, degrees.

        Returns:
            (B,) bool mask of the accepted candidates.
        """
        theta_deg = np.asarray(theta_deg, dtype=np.float64)
        x = self._to_box(theta_deg)
        keep = np.ones(len(x), dtype=bool)
        if len(x) == 0:
            return keep
        # A bound a hair above the threshold: cKDTree's bound is strict, the rule keeps `<= threshold`.
        bound = self.threshold * (1.0 + 1e-9)
        for tree in self._trees:
            dist, _ = tree.query(x, k=1, p=np.inf, distance_upper_bound=bound, workers=self.workers)
            keep &= ~(dist <= self.threshold)
        alive = np.flatnonzero(keep)  # only these can still clash with each other
        if len(alive) > 1:
            sub = x[alive]
            tree = self._tree(sub)
            dist, _ = tree.query(sub, k=2, p=np.inf, distance_upper_bound=bound, workers=self.workers)
            close = np.flatnonzero(dist[:, 1] <= self.threshold)
            if len(alive) > _RUN and len(close) > 0.25 * len(alive):
                # A crowded joint space: nearly every candidate neighbours many others, and resolving the
                # pairs is quadratic. Shorter runs, each checked against the samples the runs before it
                # accepted, give the same answer for the cost of a few more tree queries.
                return np.concatenate([self.add(theta_deg[i : i + _RUN]) for i in range(0, len(x), _RUN)])
            if len(close):
                sub_keep = np.ones(len(alive), dtype=bool)
                self._resolve_within(sub, tree, close, sub_keep)
                keep[alive] = sub_keep
            if keep[alive].all():
                self._push(tree, len(alive))
            else:
                self._push(self._tree(x[keep]), int(keep.sum()))
        elif len(alive) == 1:
            self._push(self._tree(x[alive]), 1)
        return keep

    def _resolve_within(self, x: np.ndarray, tree: cKDTree, close: np.ndarray, keep: np.ndarray) -> None:
        """Sequential rule inside one batch: j is dropped if an earlier kept i is within threshold."""
        neighbours = tree.query_ball_point(x[close], r=self.threshold, p=np.inf, workers=self.workers)
        firsts, seconds = [], []
        for j, found in zip(close, neighbours):
            earlier = [i for i in found if i < j]
            firsts.extend(earlier)
            seconds.extend([j] * len(earlier))
        if not firsts:
            return
        firsts, seconds = np.asarray(firsts), np.asarray(seconds)
        order = np.lexsort((firsts, seconds))
        for i, j in zip(firsts[order].tolist(), seconds[order].tolist()):
            # i < j: keep[i] is final once every pair ending in i (all sorted before) was seen.
            if keep[i] and keep[j]:
                keep[j] = False

    def _push(self, tree: cKDTree, size: int) -> None:
        self._trees.append(tree)
        self._count += size
        while len(self._trees) > 1 and self._trees[-2].n <= 2 * self._trees[-1].n:
            last, before = self._trees.pop(), self._trees.pop()
            self._trees.append(self._tree(np.concatenate([before.data, last.data])))
