"""A robot's own collision shapes (a URDF's ``<collision>`` elements), and the capsule that contains each.

A :class:`Shape` sits on one *body* of the chain: body 0 is the base (everything fixed to the base link), body i the
link joint i moves (its child link and everything fixed to it). Its pose is given in that body's D-H frame (frame 0
for the base, frame i for body i: :func:`graphmatic_pl.kinematics.dh_frames`), so it moves as the body does:
``p_world = T_world_frame_i @ pose @ p_shape``. Shapes, as URDF has them, are centred at their own origin:

* ``box``: ``size`` (x, y, z) edge lengths;
* ``cylinder``: ``radius`` and ``length`` along its z axis;
* ``sphere``: ``radius``;
* ``capsule``: ``radius`` and the ``length`` of its cylinder part along z (the URDF extension Drake and Gazebo
  read; python-fcl's ``Capsule(radius, lz)``): the points within ``radius`` of the segment z in [-length/2,
  length/2].

The fast collision backend (:mod:`graphmatic_pl.data.collision`) checks capsules only, so every shape is replaced by
a capsule that contains it (:meth:`Shape.capsule`; a flat box by a few, :meth:`Shape.capsules`): a check on the
capsules finds every collision of the shapes themselves, and may report a few more where the capsule is larger than
the shape (a box's corners, a cylinder's rounded ends). python-fcl checks the shapes as they are
(:class:`~graphmatic_pl.data.collision.FclChecker` with ``exact=True``), the reference the capsules are tested
against. A mesh is turned into a capsule at import (:func:`mesh_capsule`, with the ``mesh`` extra's trimesh), which
is what the family keeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Placed", "Shape", "Visual", "SHAPE_KINDS", "VISUAL_KINDS", "MAX_SLABS", "mesh_capsule",
           "capsule_containing", "frame_along"]

#: A flat box is covered by this many capsules at most (slabs across its middle edge; a cube by one).
MAX_SLABS = 8
#: The shape kinds a family holds, with the size keys each takes.
SHAPE_KINDS = {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",),
               "capsule": ("radius", "length")}


@dataclass(frozen=True)
class Placed:
    """What :class:`Shape` and :class:`Visual` share: a geometry on one body, posed in that body's D-H frame."""

    body: int
    kind: str
    pose: tuple
    size: tuple[float, ...] = ()
    radius: float = 0.0
    length: float = 0.0

    def matrix(self) -> np.ndarray:
        """The pose as a 4x4 float64 array."""
        return np.array(self.pose, dtype=np.float64)


@dataclass(frozen=True)
class Shape(Placed):
    """One collision shape on one body, in that body's D-H frame (metres).

    Attributes:
        body: 0 for the base, i for the link joint i moves.
        kind: ``box``, ``cylinder``, ``sphere`` or ``capsule``.
        size: the box's (x, y, z) edge lengths, else ``()``.
        radius: the radius of a cylinder, sphere or capsule, else 0.
        length: the length (along z) of a cylinder or of a capsule's cylinder part, else 0.
        pose: the shape's 4x4 pose in the body's D-H frame, as nested tuples.
        source: where it came from, such as the mesh file a capsule was fitted to (described only: not in digests).
    """

    source: str | None = None

    def capsules(self) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """Capsules that together contain the shape, ``(start, end, radius)`` each, in the body's frame.

        One (:meth:`capsule`), but for a flat box: its one capsule's radius is the half diagonal of the box's
        cross-section, far more than a plate's thickness, so a box whose middle edge is longer than its shortest is
        cut across the middle edge into ``k = ceil(middle / shortest)`` slabs (at most :data:`MAX_SLABS`), each
        covered by the capsule of a box of its own: a 1.2 x 0.8 x 0.04 m table by 8 capsules of radius 0.054 m
        instead of one of 0.4 m.
        """
        if self.kind != "box":
            return [self.capsule()]
        size = np.asarray(self.size, dtype=np.float64)
        order = np.argsort(-size, kind="stable")  # longest, middle, shortest edge
        count = int(min(MAX_SLABS, max(1, math.ceil(size[order[1]] / size[order[2]] - 1e-9))))
        if count == 1:
            return [self.capsule()]
        slab = size.copy()
        slab[order[1]] /= count
        out = []
        for k in range(count):
            offset = np.zeros(3)
            offset[order[1]] = (k + 0.5) * slab[order[1]] - size[order[1]] / 2
            pose = self.matrix()
            pose[:3, 3] += pose[:3, :3] @ offset  # the slab's centre, moved along the box's own axes
            out.append(Shape(self.body, "box", tuple(map(tuple, pose)), size=tuple(slab)).capsule())
        return out

    def capsule(self) -> tuple[np.ndarray, np.ndarray, float]:
        """``(start, end, radius)``: a capsule containing the shape, its axis's end points in the body's frame.

        A capsule is itself; a sphere a capsule of zero length; a cylinder the capsule of its radius around its
        axis (its flat ends become half-spheres, at most ``radius`` longer); a box the capsule along its longest
        edge direction through its centre, of the radius of its cross-section's half diagonal, its axis as long
        as that edge (the box's corners touch the capsule's surface).
        """
        if self.kind == "box":
            half = np.asarray(self.size, dtype=np.float64) / 2
            axis = int(np.argmax(half))
            local_start, local_end = np.zeros(3), np.zeros(3)
            local_start[axis], local_end[axis] = -half[axis], half[axis]
            radius = float(np.hypot(*np.delete(half, axis)))
        else:
            half = self.length / 2 if self.kind in ("cylinder", "capsule") else 0.0
            local_start, local_end, radius = np.array([0, 0, -half]), np.array([0, 0, half]), self.radius
        pose = self.matrix()
        return pose[:3, :3] @ local_start + pose[:3, 3], pose[:3, :3] @ local_end + pose[:3, 3], float(radius)


#: What a visual may be: a shape, or a mesh file (kept by name, drawn by RViz and MoveIt, never read here).
VISUAL_KINDS = {**SHAPE_KINDS, "mesh": ("file",)}


@dataclass(frozen=True)
class Visual(Placed):
    """One ``<visual>`` of the robot on one body, posed in that body's D-H frame (metres): what ``to-urdf`` writes
    back for RViz and MoveIt to draw. The sizes as :class:`Shape`'s; a mesh's ``file`` as the URDF wrote it (a
    ``package://`` name stays valid wherever the exported URDF lies; a relative one is relative to the URDF's folder)
    and its ``scale``. Materials are not kept."""

    file: str | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


def frame_along(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """A 4x4 pose centred between ``start`` and ``end`` whose z axis points from one to the other (any rotation
    about it; the identity's where the two coincide): where a z-aligned centred capsule or cylinder lies on the
    segment."""
    out = np.eye(4)
    axis = np.asarray(end, dtype=np.float64) - np.asarray(start, dtype=np.float64)
    norm = float(np.linalg.norm(axis))
    if norm > 0.0:
        z = axis / norm
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        out[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    out[:3, 3] = (np.asarray(start, dtype=np.float64) + end) / 2
    return out


def capsule_containing(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule containing ``points`` (N, 3): its axis's end points and radius.

    The axis runs through the points' mean along one of their principal directions, the one whose capsule is the
    smallest (a long link's is its length, a flat disc's its thickness or a sphere); the radius is the largest
    distance of a point from that line; then each end of the axis is pulled in as far as it can go with every point
    still within the radius of the segment (a point at axial position t and distance rho from the line needs an end
    at most sqrt(r^2 - rho^2) before t), so the capsule is the shortest of that axis and radius. Containing the
    vertices of a mesh, it contains the mesh (a capsule is convex).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not len(points) or not np.isfinite(points).all():
        raise ValueError("capsule_containing: expected finite points")
    centre = points.mean(0)
    spread = points - centre
    if np.allclose(spread, 0.0):
        return centre.copy(), centre.copy(), 0.0
    best = None
    for axis in np.linalg.svd(spread, full_matrices=False)[2]:  # each principal direction; the smallest capsule
        t = spread @ axis
        rho_sq = np.maximum((spread * spread).sum(1) - t * t, 0.0)
        radius = math.sqrt(float(rho_sq.max()))
        reach = np.sqrt(np.maximum(radius * radius - rho_sq, 0.0))
        low, high = float((t + reach).min()), float((t - reach).max())
        if low > high:  # every point within the radius of one point of the axis: a sphere there
            low = high = (low + high) / 2
        volume = math.pi * radius * radius * (high - low) + 4.0 / 3.0 * math.pi * radius ** 3
        if best is None or volume < best[0]:
            best = (volume, centre + low * axis, centre + high * axis, radius)
    return best[1], best[2], best[3]


def mesh_capsule(path: str, scale: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> tuple[np.ndarray, np.ndarray,
                                                                                          float]:
    """The capsule (:func:`capsule_containing`) of a mesh file's vertices, in the mesh's own frame, metres.

    Reads the file with trimesh (the ``mesh`` extra: ``pip install 'graphmatic-pl[mesh]'``), STL, OBJ, PLY and the
    other formats trimesh reads without further packages; ``scale`` is the URDF's ``<mesh scale>``.

    Raises:
        ImportError: trimesh is not installed.
        ValueError: the file is not a mesh trimesh reads, or has no vertices.
    """
    import trimesh

    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as err:  # trimesh raises many types (ValueError, KeyError, its own) for a file it cannot read
        raise ValueError(f"not a mesh trimesh reads ({type(err).__name__}: {err})") from None
    vertices = np.asarray(getattr(loaded, "vertices", ()), dtype=np.float64).reshape(-1, 3)
    if not len(vertices):
        raise ValueError("a mesh without vertices")
    return capsule_containing(vertices * np.asarray(scale, dtype=np.float64))
