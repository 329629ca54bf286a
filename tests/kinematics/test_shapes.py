"""Tests of graphmatic_pl.kinematics.shapes and the family's ``collision`` key: every capsule contains its shape
(points sampled inside it, by hand-worked bounds), is tight where it can be, and a family file reads its shapes in its
units and refuses malformed ones by name."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.family import Family, load_family, transform_matrix
from graphmatic_pl.kinematics.shapes import Shape, capsule_containing, frame_along, mesh_capsule
from tests.conftest import fixed_family


def _distance_to_segment(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Distances of (N, 3) points to a segment, by projection (a point segment: to the point)."""
    axis = end - start
    length_sq = float(axis @ axis)
    t = np.zeros(len(points)) if length_sq == 0 else np.clip((points - start) @ axis / length_sq, 0.0, 1.0)
    return np.linalg.norm(points - (start + t[:, None] * axis), axis=1)


def _inside(kind: str, rng: np.random.Generator, count: int = 4000, **size) -> np.ndarray:
    """Points inside a centred primitive, its boundary's extremes (corners, rims) included."""
    if kind == "box":
        half = np.asarray(size["size"]) / 2
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        return np.vstack([rng.uniform(-half, half, (count, 3)), corners])
    if kind == "sphere":
        v = rng.normal(size=(count, 3))
        return v / np.linalg.norm(v, axis=1, keepdims=True) * size["radius"] * rng.uniform(0, 1, (count, 1))
    angle = rng.uniform(0, 2 * math.pi, count)
    rho = size["radius"] * np.sqrt(rng.uniform(0, 1, count))
    rho[: count // 4] = size["radius"]  # the rim
    z = rng.uniform(-size["length"] / 2, size["length"] / 2, count)
    z[: count // 8] = size["length"] / 2
    points = np.stack([rho * np.cos(angle), rho * np.sin(angle), z], 1)
    if kind == "capsule":  # and the half-spheres at its ends
        v = rng.normal(size=(count, 3))
        v = v / np.linalg.norm(v, axis=1, keepdims=True) * size["radius"]
        v[:, 2] = np.abs(v[:, 2]) + size["length"] / 2
        points = np.vstack([points, v])
    return points


@pytest.mark.parametrize("kind, size", [
    ("box", {"size": (0.3, 0.1, 0.05)}),
    ("box", {"size": (0.04, 0.04, 0.2)}),
    ("cylinder", {"radius": 0.05, "length": 0.4}),
    ("cylinder", {"radius": 0.2, "length": 0.02}),
    ("sphere", {"radius": 0.07}),
    ("capsule", {"radius": 0.03, "length": 0.25}),
])
def test_every_capsule_contains_its_shape_and_touches_it(kind, size):
    rng = np.random.default_rng(0)
    pose = transform_matrix((0.1, -0.2, 0.3), (0.4, -1.1, 2.0))
    shape = Shape(body=1, kind=kind, pose=tuple(map(tuple, pose)), **size)
    start, end, radius = shape.capsule()
    local = _inside(kind, rng, **size)
    world = local @ pose[:3, :3].T + pose[:3, 3]
    distance = _distance_to_segment(world, start, end)
    assert distance.max() <= radius + 1e-12
    # tight: a box's corners, a cylinder's rim and a sphere's or capsule's surface reach the capsule's surface
    assert distance.max() == pytest.approx(radius, abs=1e-9 if kind in ("box", "cylinder") else 2e-3 * radius)
    expected_radius = {"box": math.hypot(*sorted(np.asarray(size.get("size", (0, 0, 0))) / 2)[:2])}.get(
        kind, size.get("radius"))
    assert radius == pytest.approx(expected_radius, rel=1e-12)


@pytest.mark.parametrize("size, count", [((1.2, 0.8, 0.04), 8), ((0.3, 0.1, 0.05), 2), ((0.1, 0.1, 0.1), 1),
                                         ((0.02, 0.5, 0.2), 8), ((0.3, 0.2, 0.07), 3)])
def test_a_flat_box_is_covered_by_slabs(size, count):
    rng = np.random.default_rng(4)
    pose = transform_matrix((0.2, 0.0, -0.1), (0.3, 0.2, -0.7))
    shape = Shape(body=0, kind="box", pose=tuple(map(tuple, pose)), size=size)
    capsules = shape.capsules()
    assert len(capsules) == count
    local = _inside("box", rng, count=20000, size=size)
    world = local @ pose[:3, :3].T + pose[:3, 3]
    # every point of the box in one of the capsules
    inside = np.zeros(len(world), dtype=bool)
    for start, end, radius in capsules:
        inside |= _distance_to_segment(world, start, end) <= radius + 1e-12
    assert inside.all()
    # each slab's radius: the half diagonal of its cross-section, the middle edge cut in `count`
    edges = sorted(size, reverse=True)
    assert max(r for _, _, r in capsules) == pytest.approx(math.hypot(edges[1] / count / 2, edges[2] / 2))


def test_the_capsule_of_points_contains_them_with_its_ends_pulled_in():
    rng = np.random.default_rng(1)
    # a long cloud along a tilted axis: the first principal direction's capsule
    along = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    points = rng.normal(size=(3000, 3)) * 0.02 + rng.uniform(-0.3, 0.3, (3000, 1)) * along + [0.5, 0.1, -0.2]
    start, end, radius = capsule_containing(points)
    distance = _distance_to_segment(points, start, end)
    assert distance.max() <= radius + 1e-12 and distance.max() == pytest.approx(radius, abs=1e-12)
    assert abs(abs((end - start) @ along) / np.linalg.norm(end - start) - 1) < 1e-3
    # neither end can move in: 1e-6 shorter at either end leaves a point outside
    axis = (end - start) / np.linalg.norm(end - start)
    for shorter in ((start + 1e-6 * axis, end), (start, end - 1e-6 * axis)):
        assert _distance_to_segment(points, *shorter).max() > radius


def test_a_flat_disc_gets_the_smaller_capsule_and_a_point_a_sphere():
    # a disc of radius 0.1, 0.01 thick: along its normal the capsule is about the disc's radius and thickness (the
    # axis runs through the sampled points' mean, a hair off the centre), not the in-plane axis's (a length of
    # about 0.2)
    rng = np.random.default_rng(2)
    disc = _inside("cylinder", rng, radius=0.1, length=0.01)
    start, end, radius = capsule_containing(disc)
    assert _distance_to_segment(disc, start, end).max() <= radius + 1e-12
    assert radius == pytest.approx(0.1, rel=0.02) and np.linalg.norm(end - start) <= 0.011
    start, end, radius = capsule_containing(np.ones((4, 3)))
    assert radius == 0 and np.array_equal(start, end)
    with pytest.raises(ValueError, match="finite"):
        capsule_containing(np.array([[np.nan, 0, 0]]))


def test_frame_along_points_z_from_start_to_end():
    start, end = np.array([0.1, 0.2, 0.3]), np.array([-0.4, 0.5, 0.9])
    pose = frame_along(start, end)
    assert np.allclose(pose[:3, 2], (end - start) / np.linalg.norm(end - start), atol=1e-15)
    assert np.allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-15)
    assert np.allclose(pose[:3, 3], (start + end) / 2) and np.linalg.det(pose[:3, :3]) == pytest.approx(1)
    assert np.array_equal(frame_along(start, start)[:3, :3], np.eye(3))


def test_a_mesh_becomes_the_capsule_of_its_vertices(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.cylinder(radius=0.05, height=0.4, sections=48)
    mesh.apply_transform(transform_matrix((0.1, 0, 0), (0, math.pi / 2, 0)))  # along x, centred at x = 0.1
    path = tmp_path / "link.stl"
    mesh.export(path)
    start, end, radius = mesh_capsule(str(path), (1.0, 1.0, 2.0))  # the URDF's scale: z doubled
    vertices = np.asarray(mesh.vertices) * [1.0, 1.0, 2.0]
    assert _distance_to_segment(vertices, start, end).max() <= radius + 1e-12
    # the rim's vertices sit on the cylinder's ends: the capsule's axis is the cylinder's (STL stores float32), its
    # radius the scaled cross-section's largest, 2 x 0.05 along z (48 sections put a vertex there)
    assert sorted([start[0], end[0]]) == pytest.approx([-0.1, 0.3], abs=1e-6)
    assert radius == pytest.approx(0.1, abs=1e-6)
    (tmp_path / "bad.stl").write_text("not a mesh")
    with pytest.raises(ValueError, match="mesh"):
        mesh_capsule(str(tmp_path / "bad.stl"))


def test_a_family_reads_its_shapes_in_its_units():
    raw = fixed_family()
    raw["units"] = {"length": "cm", "angle": "deg"}
    for row in raw["joints"]:  # the rows in cm and degrees too
        row.update(theta=[math.degrees(v) for v in row["theta"]], theta_off=math.degrees(row["theta_off"]),
                   a=row["a"] * 100, d=row["d"] * 100, alpha=math.degrees(row["alpha"]))
    raw["collision"] = [{"body": 2, "shape": "cylinder", "radius": 6, "length": 40, "xyz": [-20, 0, 13],
                         "rpy": [0, 90, 0]},
                        {"body": 0, "shape": "box", "size": [10, 20, 30]},
                        {"body": 6, "shape": "capsule", "radius": 4, "length": 0, "source": "meshes/w3.stl"}]
    family = Family.from_dict(raw)
    cylinder, box, capsule = family.shapes
    assert (cylinder.radius, cylinder.length, box.size) == (0.06, 0.4, (0.1, 0.2, 0.3))
    assert np.allclose(cylinder.matrix(), transform_matrix((-0.2, 0, 0.13), (0, math.pi / 2, 0)), atol=1e-15)
    assert capsule.source == "meshes/w3.stl" and capsule.length == 0
    again = Family.from_dict(family.to_dict())  # the manifest's form: metres and radians
    assert again.shapes == family.shapes
    # the shapes change the samples (the digest), where they came from does not
    plain = Family.from_dict(fixed_family())
    assert family.digest() != plain.digest()
    raw["collision"][2]["source"] = "elsewhere.stl"
    assert Family.from_dict(raw).digest() == family.digest()
    assert "collision" not in load_family("ur5e").to_dict()  # the bundled files: no shapes, digests unchanged


@pytest.mark.parametrize("collision, expected", [
    ([{"body": 1, "shape": "cone", "radius": 1}], r"collision\[0\].shape: expected one of box, cylinder"),
    ([{"body": 1, "shape": "box", "radius": 1}], r"collision\[0\]: expected the keys body, shape, size"),
    ([{"body": 7, "shape": "sphere", "radius": 0.1}], r"collision\[0\].body: expected a body 0 \(the base\) to 6"),
    ([{"body": 1, "shape": "sphere", "radius": -0.1}], r"collision\[0\].radius: expected sizes > 0"),
    ([{"body": 1, "shape": "box", "size": [1, 2]}], r"collision\[0\].size: expected three edge lengths"),
    ([{"body": 1, "shape": "sphere", "radius": 0.1, "xyz": [0, 0]}], r"collision\[0\].xyz: expected a list of 3"),
    ([], "collision: expected a non-empty list of shapes"),
])
def test_malformed_shapes_are_refused_by_name(collision, expected):
    with pytest.raises(UserInputError, match=expected):
        Family.from_dict(fixed_family(collision=collision))


def test_shapes_need_one_robot():
    raw = load_family("ur5e").to_dict()  # scale [0.8, 1.2]: the links vary
    raw["collision"] = [{"body": 1, "shape": "sphere", "radius": 0.1}]
    with pytest.raises(UserInputError, match="the robot's own shapes fit one robot, and its link lengths vary"):
        Family.from_dict(raw)
