"""Self- and ground-collision checks of manipulator configurations, with two interchangeable backends.

Geometry (standard D-H, frames from :func:`graphmatic_pl.kinematics.dh_frames`): link i is a capsule of
radius r_i (the family's ``link_radius``, or the row's ``radius``) around the polyline O_(i-1) -> M_i -> O_i
with M_i = O_(i-1) + d_i z_(i-1) (d_i + q_i on a prismatic joint) and O_i = M_i + a_i x_i; zero-length segments are
dropped. A sample collides

* with the ground when any link but the first comes closer than r_i to the ground, the plane z = 0 of the
  robot's base frame (the D-H frame 0 unless the family has a ``base`` transform): the lowest point of a
  segment is one of its ends, so an end point with height < r_i;
* with itself when two non-adjacent links (|i - j| >= 2) come closer than r_i + r_j
  (the distance between their axis segments is below r_i + r_j).

The tool and the base are not links: they carry no capsule.

A family with the robot's own shapes (its ``collision`` key, a URDF's ``<collision>`` elements:
:mod:`graphmatic_pl.kinematics.shapes`) has instead one capsule per shape, containing it, fixed in its body's D-H
frame (body 0 the base, body i the link joint i moves): the same rules with bodies for links (bodies i and j are
checked when |i - j| >= 2, bodies from 2 against the ground), and the base's shapes checked too.

Backends:

* ``vectorized`` (default): exact closest-point distance of segment pairs (Ericson, *Real-Time
  Collision Detection*, 5.1.9), batched in torch float64.
* ``fcl``: python-fcl capsules and a half-space, one sample at a time; the reference the fast
  backend is tested against. ``FclChecker(geometry, exact=True)`` checks a family's own shapes as they are
  (python-fcl's box, cylinder, sphere, capsule) instead of their capsules: the reference the capsules must not
  miss a collision of.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import torch

from graphmatic_pl.kinematics.dh import dh_frame_components, dh_frames
from graphmatic_pl.kinematics.family import DHTable, Family
from graphmatic_pl.kinematics.shapes import Shape, frame_along

__all__ = ["FREE", "GROUND", "SELF", "LinkGeometry", "CollisionChecker", "make_checker", "BACKENDS"]

#: Outcome codes of :meth:`CollisionChecker.check` (ground is reported before self-collision).
FREE, GROUND, SELF = 0, 1, 2
BACKENDS = ("vectorized", "fcl")
#: Random joint vectors that tell a segment pair always in collision (:meth:`LinkGeometry.for_family`).
ALWAYS_SAMPLES = 1000


@dataclass(frozen=True)
class LinkGeometry:
    """The capsule segments of one configuration and the segment pairs and ground checks to test.

    Attributes:
        table: D-H rows of the configuration.
        radius: capsule radius of every link, metres (one number, or one per link, link 1 first).
        segments: ``(link, kind)`` per kept segment; ``kind`` is ``"d"`` (O_(i-1) -> M_i) or
            ``"a"`` (M_i -> O_i), links numbered from 1; or ``(body, "s")`` for a capsule of the robot's own
            shapes (``shapes``), fixed in D-H frame ``body``.
        pairs: (P, 2) indices into ``segments`` of segments of non-adjacent links.
        ground: indices into ``segments`` of the segments checked against the ground (links >= 2).
        ground_plane: ``(n, h)``: the height above the ground of a point x of frame 0 is ``n . x + h``;
            ``None`` for the plane z = 0 of frame 0 (no base transform).
    """

    table: DHTable
    radius: float | tuple[float, ...]
    segments: tuple[tuple[int, str], ...]
    pairs: np.ndarray
    ground: np.ndarray
    ground_plane: tuple[tuple[float, float, float], float] | None = None
    #: The robot's own shapes (the family's), the shape of each ``"s"`` segment (a flat box has a few), and their
    #: capsules: (S, 2, 3) axis end points in their body's D-H frame and (S,) radii; empty and ``None`` for the D-H
    #: segments.
    sources: tuple[Shape, ...] = ()
    shapes: tuple[Shape, ...] = ()
    local: np.ndarray | None = None
    local_radius: np.ndarray | None = None
    #: Body pairs whose capsules meet in every one of :data:`ALWAYS_SAMPLES` random joint vectors though their shapes
    #: do not (a capsule far larger than its shape): checked, so that every sample collides (:meth:`for_family`).
    coarse: tuple[tuple[int, int], ...] = ()

    @classmethod
    def from_shapes(cls, table: DHTable, shapes: Sequence[Shape], base: np.ndarray | None = None) -> LinkGeometry:
        """The geometry of the robot's own ``shapes``, each replaced by the capsules that contain it
        (:meth:`Shape.capsules`)."""
        per_segment, capsules = [], []
        for shape in shapes:
            for capsule in shape.capsules():
                per_segment.append(shape)
                capsules.append(capsule)
        segments = tuple((shape.body, "s") for shape in per_segment)
        return cls(
            table=table, radius=0.0, segments=segments, **_checks(segments, base),
            sources=tuple(shapes), shapes=tuple(per_segment),
            local=np.array([[start, end] for start, end, _ in capsules], dtype=np.float64).reshape(-1, 2, 3),
            local_radius=np.array([radius for _, _, radius in capsules], dtype=np.float64))

    @classmethod
    def from_table(cls, table: DHTable, radius: float | Sequence[float],
                   base: np.ndarray | None = None) -> LinkGeometry:
        """The geometry of a configuration; ``base`` (4x4) places frame 0 in the robot base frame."""
        segments = []
        slides = table.prismatic if table.prismatic is not None else np.zeros(table.dof, dtype=bool)
        for i in range(table.dof):
            if table.d[i] != 0.0 or slides[i]:  # a slide's d_i + q_i: O_(i-1) to the carriage
                segments.append((i + 1, "d"))
            if table.a[i] != 0.0:
                segments.append((i + 1, "a"))
        if not isinstance(radius, int | float):
            radius = tuple(float(r) for r in radius)
            if len(radius) != table.dof:
                raise ValueError(f"{len(radius)} radii for {table.dof} links")
        return cls(
            table=table,
            radius=radius if isinstance(radius, tuple) else float(radius),
            segments=tuple(segments),
            **_checks(segments, base),
        )

    @classmethod
    def for_family(cls, family: Family, table: DHTable) -> LinkGeometry:
        """The geometry of a configuration of ``family``: its link radii, its base's ground plane, and without the
        segment pairs that collide in every one of :data:`ALWAYS_SAMPLES` random joint vectors within the limits.

        Such a pair is held together by a link shorter than the two capsules' radii (a real wrist, whose capsules
        touch through the short link between them): checking it would reject every sample, where the real links
        are shaped not to collide. MoveIt's setup assistant disables the same "always in collision" pairs. No pair
        of the paper's families is dropped (their links are longer than 4 cm, their capsules 2 cm thick; the
        tests check it), so their datasets are unchanged. Of the robot's own shapes, a pair is dropped where the
        shapes themselves (python-fcl) collide in every sample.
        """
        base = family.base_matrix() if family.base else None
        if family.shapes:
            geometry = cls.from_shapes(table, family.shapes, base)
        else:
            radii = family.link_radii
            geometry = cls.from_table(table, radii[0] if len(set(radii)) == 1 else radii, base)
        if not len(geometry.pairs):
            return geometry
        gen = torch.Generator().manual_seed(0)
        low = torch.tensor([j.theta_range[0] for j in family.joints], dtype=torch.float64)
        width = torch.tensor([j.theta_range[1] - j.theta_range[0] for j in family.joints], dtype=torch.float64)
        theta = low + width * torch.rand(ALWAYS_SAMPLES, family.dof, generator=gen, dtype=torch.float64)
        start, end = geometry.endpoint_components(theta)
        one, two = torch.as_tensor(geometry.pairs[:, 0]), torch.as_tensor(geometry.pairs[:, 1])
        dist_sq = segment_distance_sq_components([c[one] for c in start], [c[one] for c in end],
                                                 [c[two] for c in start], [c[two] for c in end], geometry.has_points)
        seg = torch.as_tensor(geometry.segment_radii())
        always = (dist_sq < ((seg[one] + seg[two]) ** 2)[:, None]).all(1).numpy()  # (P,): one verdict per pair
        if geometry.shapes:
            # the robot's own shapes: "always in collision" as the shapes are (python-fcl), not as their capsules,
            # which may be larger; a pair whose capsules always meet but whose shapes do not stays checked, and is
            # named (`coarse`): every sample would be rejected for it
            capsules, always = always, FclChecker(geometry, exact=True).pair_hits(theta).all(1)
            coarse = tuple(sorted({(geometry.segments[s][0], geometry.segments[t][0])
                                   for s, t in geometry.pairs[capsules & ~always].tolist()}))
            geometry = replace(geometry, coarse=coarse)
        if not always.any():
            return geometry
        return replace(geometry, pairs=geometry.pairs[~always])

    @property
    def has_points(self) -> bool:
        """Whether a segment may have zero length (a sphere's capsule): the robot's own shapes (a capsule a hair long
        may put both its ends on one float in the world), and a prismatic joint's segment along its axis (d_i + q_i
        = 0 at some travel); not the other D-H segments (zero ones are dropped)."""
        return self.local is not None or self.table.prismatic is not None

    def skipped_pairs(self) -> list[tuple[int, int]]:
        """The link (or body) pairs (i, j) with a segment pair left unchecked by :meth:`for_family`."""
        full = (LinkGeometry.from_shapes(self.table, self.sources) if self.sources
                else LinkGeometry.from_table(self.table, self.radius))
        kept = {tuple(p) for p in self.pairs.tolist()}
        return sorted({(self.segments[s][0], self.segments[t][0]) for s, t in full.pairs.tolist()
                       if (s, t) not in kept})

    def segment_radii(self) -> np.ndarray:
        """The capsule radius of every segment (its link's, or its shape's capsule's), metres."""
        if self.local_radius is not None:
            return self.local_radius
        if isinstance(self.radius, float):
            return np.full(len(self.segments), self.radius)
        return np.array([self.radius[link - 1] for link, _ in self.segments])

    def height(self, point: list) -> torch.Tensor:
        """Height above the ground of points given as per-coordinate tensors ``[x, y, z]`` of frame 0."""
        if self.ground_plane is None:
            return point[2]
        (nx, ny, nz), h = self.ground_plane
        return nx * point[0] + ny * point[1] + nz * point[2] + h

    def endpoint_components(self, theta: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Segment start and end points as per-coordinate (S, B) tensors: ``([sx, sy, sz], [ex, ey, ez])``."""
        frames = dh_frame_components(theta, self.table)
        size = theta.shape[0]

        def full(value):
            return value if torch.is_tensor(value) else torch.full((size,), float(value), dtype=theta.dtype)

        starts, ends = [], []
        for k, (link, kind) in enumerate(self.segments):
            if kind == "s":  # a capsule of the robot's own shapes, fixed in frame `link` (its body)
                rot, origin = frames[link]
                for out, local in ((starts, self.local[k, 0]), (ends, self.local[k, 1])):
                    # R p + o, without the terms of p's zero coordinates (most shapes sit on a frame's axis)
                    out.append([sum((rot[3 * r + c] * float(local[c]) for c in range(3) if local[c] != 0.0),
                                    origin[r]) for r in range(3)])
                continue
            rot, origin = frames[link - 1]  # frame link-1: origin O_(i-1), z axis z_(i-1) = column 2
            d = float(self.table.d[link - 1])
            if self.table.prismatic is not None and self.table.prismatic[link - 1]:
                d = theta[:, link - 1] + d  # the slide's d_i + q_i
            middle = [origin[r] + d * rot[3 * r + 2] for r in range(3)]
            if kind == "d":
                starts.append(origin), ends.append(middle)
            else:
                starts.append(middle), ends.append(frames[link][1])
        start = [torch.stack([full(p[r]) for p in starts]) for r in range(3)]
        end = [torch.stack([full(p[r]) for p in ends]) for r in range(3)]
        return start, end

    def endpoints(self, theta: torch.Tensor) -> torch.Tensor:
        """Segment end points of every sample.

        Args:
            theta: joint angles, shape (B, n), radians.

        Returns:
            (B, S, 2, 3) tensor: start and end point of every segment in world coordinates (m).
        """
        start, end = self.endpoint_components(theta)
        return torch.stack([torch.stack(start, -1), torch.stack(end, -1)], dim=-2).transpose(0, 1)


def _checks(segments: Sequence[tuple[int, str]], base: np.ndarray | None) -> dict:
    """What a geometry checks, the same for D-H segments and the robot's own shapes: ``pairs`` of segments of links
    (bodies) at least two apart, the ``ground`` checks of links from 2 on, and the ``ground_plane`` of ``base`` (4x4,
    robot base -> frame 0; ``None`` or the identity: z = 0 of frame 0)."""
    pairs = [(s, t) for s in range(len(segments)) for t in range(s + 1, len(segments))
             if abs(segments[s][0] - segments[t][0]) >= 2]
    plane = None
    if base is not None and not np.array_equal(base, np.eye(4)):
        plane = (tuple(float(v) for v in base[2, :3]), float(base[2, 3]))
    return {"pairs": np.array(pairs, dtype=np.int64).reshape(-1, 2),
            "ground": np.array([s for s, (link, _) in enumerate(segments) if link >= 2], dtype=np.int64),
            "ground_plane": plane}


def segment_distance_sq(p1: torch.Tensor, q1: torch.Tensor, p2: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Squared distance between segments [p1, q1] and [p2, q2], all of shape (..., 3); a segment may be a point."""
    return segment_distance_sq_components(p1.unbind(-1), q1.unbind(-1), p2.unbind(-1), q2.unbind(-1), points=True)


def segment_distance_sq_components(p1, q1, p2, q2, points: bool = False) -> torch.Tensor:
    """:func:`segment_distance_sq` on points given as (x, y, z) triples of equally shaped tensors.

    Ericson's closest-point algorithm: the unconstrained minimiser on the first segment is clamped,
    the second parameter recomputed from it and clamped, and the first recomputed once more. Written on
    separate coordinates so that every operation runs on contiguous tensors. ``points=True`` allows segments of
    zero length (a sphere's capsule), which are points: the parameter of a point is 0 and the other's the clamped
    projection onto it (Ericson's degenerate cases). The D-H segments never have one and leave it False, the
    computation they always had.
    """
    d1 = [q - p for p, q in zip(p1, q1)]
    d2 = [q - p for p, q in zip(p2, q2)]
    r = [a - b for a, b in zip(p1, p2)]

    def dot(u, v):
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    a, e, b, c, f = dot(d1, d1), dot(d2, d2), dot(d1, d2), dot(d1, r), dot(d2, r)
    if points:
        # A point (d = 0, so b = 0 and c or f = 0): with its a or e taken as 1, the formulas below give its
        # parameter 0 and the other's the clamped projection onto it, Ericson's degenerate cases.
        a, e = torch.where(a == 0.0, 1.0, a), torch.where(e == 0.0, 1.0, e)
    denom = a * e - b * b
    # Parallel segments (denom ~ 0): any s works; pick s = 0 as Ericson does.
    parallel = denom <= 1e-14 * a * e
    s = torch.where(parallel, 0.0, (b * f - c * e) / torch.where(parallel, 1.0, denom)).clamp_(0.0, 1.0)
    t = (b * s + f) / e
    s = torch.where(t < 0.0, (-c / a).clamp(0.0, 1.0), torch.where(t > 1.0, ((b - c) / a).clamp(0.0, 1.0), s))
    t = t.clamp(0.0, 1.0)
    dist = 0.0
    for k in range(3):
        gap = (p1[k] + d1[k] * s) - (p2[k] + d2[k] * t)
        dist = dist + gap * gap
    return dist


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
        start, end = geo.endpoint_components(theta)  # per coordinate (S, B)
        ground = torch.zeros(theta.shape[0], dtype=torch.bool)
        uniform = isinstance(geo.radius, float) and geo.local_radius is None
        radii = None if uniform else torch.as_tensor(geo.segment_radii())
        if len(geo.ground):
            index = torch.as_tensor(geo.ground)
            lowest = torch.minimum(geo.height([c[index] for c in start]), geo.height([c[index] for c in end]))
            ground = (lowest < (geo.radius if uniform else radii[index, None])).any(0)
        self_hit = torch.zeros_like(ground)
        if len(geo.pairs):
            one, two = torch.as_tensor(geo.pairs[:, 0]), torch.as_tensor(geo.pairs[:, 1])
            dist_sq = segment_distance_sq_components([c[one] for c in start], [c[one] for c in end],
                                                     [c[two] for c in start], [c[two] for c in end], geo.has_points)
            reach = 2.0 * geo.radius if uniform else (radii[one] + radii[two])[:, None]
            self_hit = (dist_sq < reach ** 2).any(0)
        out = torch.where(ground, GROUND, torch.where(self_hit, SELF, FREE))
        return out.to(torch.uint8).numpy()


class FclChecker(CollisionChecker):
    """python-fcl reference: one capsule per segment and the ground half-space, per sample.

    With ``exact=True`` (a geometry of the robot's own shapes), each shape is python-fcl's own primitive of it (box,
    cylinder, sphere, capsule) placed by its body's frame, instead of the capsule that contains it: the collisions
    of the shapes themselves, which the capsules' must include.
    """

    def __init__(self, geometry: LinkGeometry, exact: bool = False) -> None:
        super().__init__(geometry)
        import fcl  # imported here so that the fast path does not pay for it

        if exact and not geometry.shapes:
            raise ValueError("FclChecker(exact=True): the geometry has no shapes of its own (a family's 'collision')")
        self._fcl = fcl
        self._exact = exact
        self._request = fcl.CollisionRequest()
        if exact:
            # one object per shape (a flat box's slabs are one box), each pair of shapes tested once
            unique = list(dict.fromkeys(geometry.shapes))
            member = {shape: k for k, shape in enumerate(unique)}
            self._member = np.array([member[shape] for shape in geometry.shapes], dtype=np.int64)
            self._objects = [fcl.CollisionObject(_fcl_shape(fcl, shape)) for shape in unique]
            self._poses = np.stack([shape.matrix() for shape in unique])
            self._bodies = [shape.body for shape in unique]
        else:
            self._member = np.arange(len(geometry.segments))
            zero = torch.zeros(1, self.geometry.table.dof, dtype=torch.float64)
            ends = geometry.endpoints(zero)[0]  # segment lengths are fixed within a configuration
            lengths = (ends[:, 1] - ends[:, 0]).norm(dim=-1)
            self._objects = [
                fcl.CollisionObject(fcl.Capsule(float(radius), float(length)))
                for radius, length in zip(geometry.segment_radii(), lengths)
            ]
        # The ground {x: n . x + h <= 0} of frame 0 is fcl's half-space {x: n . x <= -h}.
        normal, height = geometry.ground_plane or ((0.0, 0.0, 1.0), 0.0)
        self._ground = fcl.CollisionObject(fcl.Halfspace(np.array(normal), -height))
        # the objects' pairs and ground checks, each once, and which of them each of the geometry's pairs is
        pairs = [(int(self._member[s]), int(self._member[t])) for s, t in geometry.pairs]
        index = {p: k for k, p in enumerate(dict.fromkeys(pairs))}
        self._pairs = list(index)
        self._pair_of = np.array([index[p] for p in pairs], dtype=np.int64)
        self._grounded = list(dict.fromkeys(int(self._member[s]) for s in geometry.ground))

    def _collide(self, one, two) -> bool:
        return self._fcl.collide(one, two, self._request, self._fcl.CollisionResult()) > 0

    def _place(self, theta: torch.Tensor):
        """Per sample, the fcl transform of every object."""
        fcl = self._fcl
        if self._exact:
            poses = dh_frames(theta, self.geometry.table)[:, self._bodies].numpy() @ self._poses  # (B, S, 4, 4)
            for sample in poses:
                yield [fcl.Transform(pose[:3, :3], pose[:3, 3]) for pose in sample]
        else:
            for sample in self.geometry.endpoints(theta).numpy():
                yield [_capsule_transform(fcl, start, end) for start, end in sample]

    def pair_hits(self, theta: np.ndarray | torch.Tensor) -> np.ndarray:
        """(P, B) bool: whether each of the geometry's pairs collides in each sample."""
        theta = torch.as_tensor(theta, dtype=torch.float64)
        out = np.zeros((len(self._pairs), theta.shape[0]), dtype=bool)
        for k, transforms in enumerate(self._place(theta)):
            for obj, transform in zip(self._objects, transforms):
                obj.setTransform(transform)
            for p, (s, t) in enumerate(self._pairs):
                out[p, k] = self._collide(self._objects[s], self._objects[t])
        return out[self._pair_of]

    def check(self, theta: np.ndarray | torch.Tensor) -> np.ndarray:
        theta = torch.as_tensor(theta, dtype=torch.float64)
        out = np.zeros(theta.shape[0], dtype=np.uint8)
        for k, transforms in enumerate(self._place(theta)):
            for obj, transform in zip(self._objects, transforms):
                obj.setTransform(transform)
            if any(self._collide(self._objects[s], self._ground) for s in self._grounded):
                out[k] = GROUND
            elif any(self._collide(self._objects[s], self._objects[t]) for s, t in self._pairs):
                out[k] = SELF
        return out


def _fcl_shape(fcl, shape: Shape):
    """python-fcl's primitive of a shape, centred at its origin as URDF's are."""
    if shape.kind == "box":
        return fcl.Box(*shape.size)
    if shape.kind == "cylinder":
        return fcl.Cylinder(shape.radius, shape.length)
    if shape.kind == "sphere":
        return fcl.Sphere(shape.radius)
    return fcl.Capsule(shape.radius, shape.length)


def _capsule_transform(fcl, start: np.ndarray, end: np.ndarray):
    """fcl transform placing a z-aligned capsule centred at the origin onto segment start -> end."""
    pose = frame_along(start, end)
    return fcl.Transform(pose[:3, :3], pose[:3, 3])


def make_checker(geometry: LinkGeometry, backend: Literal["vectorized", "fcl"] = "vectorized") -> CollisionChecker:
    """The collision checker of ``backend`` (``"vectorized"`` or ``"fcl"``, both on capsules) for one
    configuration."""
    if backend == "vectorized":
        return VectorizedChecker(geometry)
    if backend == "fcl":
        return FclChecker(geometry)
    raise ValueError(f"unknown collision backend {backend!r}: expected one of {', '.join(BACKENDS)}")
