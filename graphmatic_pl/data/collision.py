"""Self- and ground-collision checks of manipulator configurations, with two interchangeable backends.

Geometry (standard D-H, frames from :func:`graphmatic_pl.kinematics.dh_frames`): link i is a capsule of
radius ``link_radius`` around the polyline O_(i-1) -> M_i -> O_i with M_i = O_(i-1) + d_i z_(i-1) and
O_i = M_i + a_i x_i; zero-length segments are dropped. A sample collides

* with the ground when any link but the first comes closer than ``link_radius`` to the plane z = 0
  (the lowest point of a segment is one of its ends, so: an end point with z < radius);
* with itself when two non-adjacent links (|i - j| >= 2) come closer than 2 x ``link_radius``
  (the distance between their axis segments is below 2 x radius).

Backends:

* ``vectorized`` (default): exact closest-point distance of segment pairs (Ericson, *Real-Time
  Collision Detection*, 5.1.9), batched in torch float64.
* ``fcl``: python-fcl capsules and a half-space, one sample at a time; the reference the fast
  backend is tested against.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from graphmatic_pl.kinematics.dh import dh_frames
from graphmatic_pl.kinematics.family import DHTable

__all__ = ["FREE", "GROUND", "SELF", "LinkGeometry", "CollisionChecker", "make_checker", "BACKENDS"]

#: Outcome codes of :meth:`CollisionChecker.check` (ground is reported before self-collision).
FREE, GROUND, SELF = 0, 1, 2
BACKENDS = ("vectorized", "fcl")


@dataclass(frozen=True)
class LinkGeometry:
    """The capsule segments of one configuration and the segment pairs and ground checks to test.

    Attributes:
        table: D-H rows of the configuration.
        radius: capsule radius in metres.
        segments: ``(link, kind)`` per kept segment; ``kind`` is ``"d"`` (O_(i-1) -> M_i) or
            ``"a"`` (M_i -> O_i); links are numbered from 1.
        pairs: (P, 2) indices into ``segments`` of segments of non-adjacent links.
        ground: indices into ``segments`` of the segments checked against the ground (links >= 2).
    """

    table: DHTable
    radius: float
    segments: tuple[tuple[int, str], ...]
    pairs: np.ndarray
    ground: np.ndarray

    @classmethod
    def from_table(cls, table: DHTable, radius: float) -> LinkGeometry:
        segments = []
        for i in range(table.dof):
            if table.d[i] != 0.0:
                segments.append((i + 1, "d"))
            if table.a[i] != 0.0:
                segments.append((i + 1, "a"))
        pairs = [
            (s, t)
            for s in range(len(segments))
            for t in range(s + 1, len(segments))
            if abs(segments[s][0] - segments[t][0]) >= 2
        ]
        ground = [s for s, (link, _) in enumerate(segments) if link >= 2]
        return cls(
            table=table,
            radius=float(radius),
            segments=tuple(segments),
            pairs=np.array(pairs, dtype=np.int64).reshape(-1, 2),
            ground=np.array(ground, dtype=np.int64),
        )

    def endpoints(self, theta: torch.Tensor) -> torch.Tensor:
        """Segment end points of every sample.

        Args:
            theta: joint angles, shape (B, n), radians.

        Returns:
            (B, S, 2, 3) tensor: start and end point of every segment in world coordinates (m).
        """
        frames = dh_frames(theta, self.table)  # (B, n + 1, 4, 4): T_0^0 ... T_0^n
        origin, z_axis = frames[..., :3, 3], frames[..., :3, 2]
        d = torch.as_tensor(self.table.d, dtype=theta.dtype, device=theta.device)
        middle = origin[:, :-1] + d[:, None] * z_axis[:, :-1]  # M_i, i = 1..n
        ends = []
        for link, kind in self.segments:
            if kind == "d":
                ends.append(torch.stack([origin[:, link - 1], middle[:, link - 1]], dim=1))
            else:
                ends.append(torch.stack([middle[:, link - 1], origin[:, link]], dim=1))
        return torch.stack(ends, dim=1)


def segment_distance_sq(p1: torch.Tensor, q1: torch.Tensor, p2: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Squared distance between segments [p1, q1] and [p2, q2], all of shape (..., 3), non-degenerate.

    Ericson's closest-point algorithm: the unconstrained minimiser on the first segment is clamped,
    the second parameter recomputed from it and clamped, and the first recomputed once more.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = (d1 * d1).sum(-1)
    e = (d2 * d2).sum(-1)
    b = (d1 * d2).sum(-1)
    c = (d1 * r).sum(-1)
    f = (d2 * r).sum(-1)
    denom = a * e - b * b
    # Parallel segments (denom ~ 0): any s works; pick s = 0 as Ericson does.
    parallel = denom <= 1e-14 * a * e
    s = torch.where(parallel, torch.zeros_like(a), ((b * f - c * e) / torch.where(parallel, 1.0, denom)))
    s = s.clamp(0.0, 1.0)
    t = (b * s + f) / e
    s = torch.where(t < 0.0, (-c / a).clamp(0.0, 1.0), torch.where(t > 1.0, ((b - c) / a).clamp(0.0, 1.0), s))
    t = t.clamp(0.0, 1.0)
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
    return (diff * diff).sum(-1)


class CollisionChecker:
    """Classifies samples of one configuration as free, ground collision or self-collision."""

    def __init__(self, geometry: LinkGeometry) -> None:
        self.geometry = geometry

    def check(self, theta: np.ndarray | torch.Tensor) -> np.ndarray:
        """Outcome of every sample.

        Args:
            theta: joint angles, shape (B, n), radians.

        Returns:
            (B,) uint8 array of :data:`FREE`, :data:`GROUND` or :data:`SELF`.
        """
        raise NotImplementedError


class VectorizedChecker(CollisionChecker):
    """Batched exact segment distances in torch (float64)."""

    def check(self, theta: np.ndarray | torch.Tensor) -> np.ndarray:
        geo = self.geometry
        theta = torch.as_tensor(theta, dtype=torch.float64)
        ends = geo.endpoints(theta)
        ground = torch.zeros(theta.shape[0], dtype=torch.bool)
        if len(geo.ground):
            ground = (ends[:, geo.ground, :, 2] < geo.radius).flatten(1).any(1)
        self_hit = torch.zeros_like(ground)
        if len(geo.pairs):
            one, two = ends[:, geo.pairs[:, 0]], ends[:, geo.pairs[:, 1]]
            dist_sq = segment_distance_sq(one[:, :, 0], one[:, :, 1], two[:, :, 0], two[:, :, 1])
            self_hit = (dist_sq < (2.0 * geo.radius) ** 2).any(1)
        out = torch.where(ground, GROUND, torch.where(self_hit, SELF, FREE))
        return out.to(torch.uint8).numpy()


class FclChecker(CollisionChecker):
    """python-fcl reference: one capsule per segment and the half-space z <= 0, per sample."""

    def __init__(self, geometry: LinkGeometry) -> None:
        super().__init__(geometry)
        import fcl  # imported here so that the fast path does not pay for it

        self._fcl = fcl
        self._request = fcl.CollisionRequest()
        zero = torch.zeros(1, self.geometry.table.dof, dtype=torch.float64)
        lengths = (geometry.endpoints(zero)[0, :, 1] - geometry.endpoints(zero)[0, :, 0]).norm(dim=-1)
        self._capsules = [
            fcl.CollisionObject(fcl.Capsule(geometry.radius, float(length))) for length in lengths
        ]
        self._ground = fcl.CollisionObject(fcl.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0))

    def _collide(self, one, two) -> bool:
        return self._fcl.collide(one, two, self._request, self._fcl.CollisionResult()) > 0

    def check(self, theta: np.ndarray | torch.Tensor) -> np.ndarray:
        geo = self.geometry
        ends = geo.endpoints(torch.as_tensor(theta, dtype=torch.float64)).numpy()
        out = np.zeros(len(ends), dtype=np.uint8)
        for k, sample in enumerate(ends):
            for capsule, (start, end) in zip(self._capsules, sample):
                capsule.setTransform(_capsule_transform(self._fcl, start, end))
            if any(self._collide(self._capsules[s], self._ground) for s in geo.ground):
                out[k] = GROUND
            elif any(self._collide(self._capsules[s], self._capsules[t]) for s, t in geo.pairs):
                out[k] = SELF
        return out


def _capsule_transform(fcl, start: np.ndarray, end: np.ndarray):
    """fcl transform placing a z-aligned capsule centred at the origin onto segment start -> end."""
    axis = end - start
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return fcl.Transform(np.stack([x, y, z], axis=1), 0.5 * (start + end))


def make_checker(geometry: LinkGeometry, backend: Literal["vectorized", "fcl"] = "vectorized") -> CollisionChecker:
    """The collision checker of ``backend`` (``"vectorized"`` or ``"fcl"``) for one configuration."""
    if backend == "vectorized":
        return VectorizedChecker(geometry)
    if backend == "fcl":
        return FclChecker(geometry)
    raise ValueError(f"unknown collision backend {backend!r}: expected one of {', '.join(BACKENDS)}")
