"""The collision model of a robot's own shapes (a family's ``collision``): hand-worked poses of a planar arm, both
backends agreeing on its capsules, the capsules finding every collision python-fcl finds on the shapes themselves
(the example UR5e, 10,000 random configurations), and ``solve --check-collision`` flagging and dropping answers.

The planar arm: row 1 lifts by d1 = 0.5 and turns the plane up (alpha_1 = 90 deg), rows 2 and 3 are links of 0.4 and
0.3 m in the vertical x-z plane (at theta_1 = 0): O_2 = (0.4 cos t2, 0, 0.5 + 0.4 sin t2) and
O_3 = O_2 + 0.3 (cos(t2 + t3), 0, sin(t2 + t3)). Its shapes are spheres of 0.05 m: one on the base at (0, 0, 0.1),
one on body 2 at O_2 (its D-H frame's origin), one on body 3 at O_3.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from graphmatic_pl.data.collision import FREE, GROUND, SELF, FclChecker, LinkGeometry, make_checker, segment_distance_sq
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.family import DH_FIELDS, Family
from graphmatic_pl.kinematics.urdf import family_from_urdf

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "ur5e" / "urdf" / "ur5e.urdf"
RADIUS = 0.05


def _planar(extra_shapes=()) -> Family:
    return Family.from_dict({
        "name": "planar", "units": {"length": "m", "angle": "deg"},
        "length_rule": {"sampling": "scale", "scale": [1, 1]},
        "joints": [{"theta": [-180, 180], "theta_off": 0, "a": 0, "d": 0.5, "alpha": 90},
                   {"theta": [-180, 180], "theta_off": 0, "a": 0.4, "d": 0, "alpha": 0},
                   {"theta": [-180, 180], "theta_off": 0, "a": 0.3, "d": 0, "alpha": 0}],
        "collision": [{"body": 0, "shape": "sphere", "radius": RADIUS, "xyz": [0, 0, 0.1]},
                      {"body": 2, "shape": "sphere", "radius": RADIUS},
                      {"body": 3, "shape": "sphere", "radius": RADIUS}, *extra_shapes]})


def _table(family):
    return family.dh_table(np.array([j.nominal_length for j in family.joints]))


def _poses(*t23) -> torch.Tensor:
    return torch.tensor([[0.0, t2, t3] for t2, t3 in t23], dtype=torch.float64)


def test_point_segments_measure_as_points():
    t = lambda *v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    # point to point, point to a segment's interior and beyond its end, and a segment to a point
    assert float(segment_distance_sq(t(1, 2, 3), t(1, 2, 3), t(1, 2, 5), t(1, 2, 5))) == pytest.approx(4.0)
    assert float(segment_distance_sq(t(0, 1, 0), t(0, 1, 0), t(-1, 0, 0), t(1, 0, 0))) == pytest.approx(1.0)
    assert float(segment_distance_sq(t(3, 1, 0), t(3, 1, 0), t(-1, 0, 0), t(1, 0, 0))) == pytest.approx(5.0)
    assert float(segment_distance_sq(t(-1, 0, 0), t(1, 0, 0), t(3, 1, 0), t(3, 1, 0))) == pytest.approx(5.0)


@pytest.mark.parametrize("backend", ["vectorized", "fcl", "exact"])
def test_the_planar_arm_hand_posed(backend):
    family = _planar()
    geometry = LinkGeometry.for_family(family, _table(family))
    assert [body for body, _ in geometry.segments] == [0, 2, 3]
    assert geometry.pairs.tolist() == [[0, 1], [0, 2]] and geometry.ground.tolist() == [1, 2]
    checker = FclChecker(geometry, exact=True) if backend == "exact" else make_checker(geometry, backend)
    # t2 = -90, t3 = 90 deg: O_2 = (0, 0, 0.1), on the base's sphere, O_3 = (0.3, 0, 0.1) clear of the ground;
    # t2 = 0: the arm out straight; t2 = -60, t3 = -30 deg: O_3 = (0.2, 0, 0.5 - 0.4 sin 60 - 0.3) = (0.2, 0, -0.146),
    # below the ground, O_2 0.207 from the base's sphere
    theta = _poses((-math.pi / 2, math.pi / 2), (0.0, 0.0), (-math.pi / 3, -math.pi / 6))
    assert checker.check(theta).tolist() == [SELF, FREE, GROUND]


@pytest.mark.parametrize("backend", ["vectorized", "exact"])
def test_the_planar_arm_at_the_threshold(backend):
    """Spheres of bodies 0 and 2 touch where |O_2 - (0, 0, 0.1)| = 0.1: (0.4 c)^2 + (0.4 + 0.4 s)^2 = 0.01, so
    0.32 (1 + s) = 0.01, s = 0.01 / 0.32 - 1; t3 = 90 deg keeps O_3 up, at O_2 + 0.3 (-sin t2, 0, cos t2)."""
    family = _planar()
    geometry = LinkGeometry.for_family(family, _table(family))
    checker = FclChecker(geometry, exact=True) if backend == "exact" else make_checker(geometry)
    touch = math.asin(0.01 / 0.32 - 1)  # about -75.6 deg, the side t2 > -90 deg
    eps = 1e-7
    outcome = checker.check(_poses((touch - eps, math.pi / 2), (touch + eps, math.pi / 2)))
    assert outcome.tolist() == [SELF, FREE]


def test_a_pair_the_shapes_always_collide_in_is_left_out():
    """A base sphere of 2 m around the arm holds body 2's and body 3's spheres in every pose (their centres stay within
    0.5 + 0.4 + 0.3 = 1.2 m of the base): the pairs (0, 2) and (0, 3) are always in collision, as the shapes are,
    and are not checked; body 2 and 3's own pair is not one (adjacent)."""
    family = Family.from_dict({**_planar().to_dict(), "collision": [
        {"body": 0, "shape": "sphere", "radius": 2.0},
        {"body": 2, "shape": "sphere", "radius": RADIUS}, {"body": 3, "shape": "sphere", "radius": RADIUS}]})
    geometry = LinkGeometry.for_family(family, _table(family))
    assert geometry.skipped_pairs() == [(0, 2), (0, 3)] and len(geometry.pairs) == 0


def test_a_pair_only_the_capsules_always_collide_in_is_kept_and_named():
    """A 0.2 m cube on body 1 (its capsule: radius 0.141 m) and a 2 cm sphere on body 3, 0.13 m along body 3's z
    (the planar arm's joint axes, 1 cm from body 1's origin at most): the cube's faces are 0.1 m from its centre, so
    the shapes never meet (0.13 - 0.01 - 0.02 > 0.1 along z is their gap's lower bound), but the capsules always do.
    The pair stays checked (pruning it would miss real collisions elsewhere) and is named in ``coarse``."""
    family = Family.from_dict({
        "name": "p", "units": {"length": "m", "angle": "deg"}, "length_rule": {"sampling": "scale"},
        "joints": [{"theta": [-180, 180], "theta_off": 0, "a": 0, "d": 0.5, "alpha": 90},
                   {"theta": [-180, 180], "theta_off": 0, "a": 0.06, "d": 0, "alpha": 0},
                   {"theta": [-180, 180], "theta_off": 0, "a": 0.01, "d": 0, "alpha": 0}],
        "collision": [{"body": 1, "shape": "box", "size": [0.2, 0.2, 0.2]},
                      {"body": 3, "shape": "sphere", "radius": 0.02, "xyz": [0, 0, 0.13]}]})
    geometry = LinkGeometry.for_family(family, _table(family))
    assert geometry.coarse == ((1, 3),) and geometry.pairs.tolist() == [[0, 1]]
    assert LinkGeometry.for_family(_planar(), _table(_planar())).coarse == ()


def test_the_capsule_of_a_box_finds_more_than_the_box():
    """A cube of 0.1 m on body 3 at O_3: its capsule (radius 0.0707, around an edge-long axis) reaches further than
    the cube's faces. Straight out along x (t2 = t3 = 0, O_3 = (0.7, 0, 0.5)) a sphere on the base at (0.7, 0, 0.39)
    is 0.11 from O_3: 0.06 beyond the cube's lower face (0.05), within the capsule's 0.0707 + 0.05, not of the cube."""
    family = _planar([{"body": 3, "shape": "box", "size": [0.1, 0.1, 0.1], "xyz": [0, 0, 0]},
                      {"body": 0, "shape": "sphere", "radius": 0.05, "xyz": [0.7, 0, 0.39]}])
    geometry = LinkGeometry.for_family(family, _table(family))
    theta = _poses((0.0, 0.0))
    assert make_checker(geometry).check(theta).tolist() == [SELF]
    assert FclChecker(geometry, exact=True).check(theta).tolist() == [FREE]


@pytest.fixture(scope="module")
def example():
    pytest.importorskip("trimesh")
    family = family_from_urdf(EXAMPLE, "base", "tool0")
    geometry = LinkGeometry.for_family(family, _table(family))
    rng = np.random.default_rng(7)
    low = np.array([j.theta_range[0] for j in family.joints])
    high = np.array([j.theta_range[1] for j in family.joints])
    return family, geometry, torch.from_numpy(rng.uniform(low, high, (10_000, family.dof)))


def test_both_backends_agree_on_the_robots_own_capsules(example):
    _, geometry, theta = example
    assert len(geometry.sources) == 9 and len(geometry.shapes) == 10  # the gripper box in two slabs
    assert len(geometry.pairs) > 20
    vectorized = make_checker(geometry).check(theta[:1000])
    assert np.array_equal(vectorized, make_checker(geometry, "fcl").check(theta[:1000]))
    assert set(np.unique(vectorized)) == {FREE, GROUND, SELF}


def test_the_capsules_find_every_collision_of_the_shapes(example):
    """The issue's target: on 10,000 random configurations, every one python-fcl finds in collision on the robot's
    own primitives (box, cylinders, spheres, the Drake capsule; the meshes' capsules) is in collision by the capsules
    too, with the same kind where the shapes reach the ground."""
    _, geometry, theta = example
    capsules = make_checker(geometry).check(theta)
    shapes = FclChecker(geometry, exact=True).check(theta)
    assert (shapes != FREE).sum() > 1000 and (shapes == SELF).sum() > 100
    assert not ((shapes != FREE) & (capsules == FREE)).any()
    assert not ((shapes == GROUND) & (capsules != GROUND)).any()
    # what the capsules add over the shapes (their larger corners and ends): a few percent
    extra = ((capsules != FREE) & (shapes == FREE)).mean()
    assert 0 < extra < 0.05


def test_a_table_plate_is_covered_tightly_and_pruned_by_its_shape():
    """The example on a 1.2 x 0.8 x 0.04 m table (a box on the base, its top 2 cm below the robot's base): one capsule
    would have a radius of 0.4 m and meet the upper arm's in every sample, so pairs would be pruned as "always in
    collision" by the capsules though the shapes are not; in 8 slabs of 0.054 m the capsules stay close to the box,
    no pair is pruned, and they find every collision python-fcl finds on the shapes."""
    pytest.importorskip("trimesh")
    family = family_from_urdf(EXAMPLE, "base", "tool0")
    table_box = {"body": 0, "shape": "box", "size": [1.2, 0.8, 0.04], "xyz": [0.3, 0, -0.04]}
    raw = family.to_dict()
    raw["collision"].append(table_box)
    with_table = Family.from_dict(raw)
    geometry = LinkGeometry.for_family(with_table, _table(with_table))
    plate = [r for shape, r in zip(geometry.shapes, geometry.local_radius) if shape.size == (1.2, 0.8, 0.04)]
    assert len(plate) == 8 and max(plate) == pytest.approx(math.hypot(0.05, 0.02), abs=1e-12)
    assert geometry.skipped_pairs() == []
    rng = np.random.default_rng(3)
    low = np.array([j.theta_range[0] for j in with_table.joints])
    high = np.array([j.theta_range[1] for j in with_table.joints])
    theta = torch.from_numpy(rng.uniform(low, high, (2000, 6)))
    capsules, shapes = make_checker(geometry).check(theta), FclChecker(geometry, exact=True).check(theta)
    assert not ((shapes != FREE) & (capsules == FREE)).any()
    assert ((capsules != FREE) & (shapes == FREE)).mean() < 0.05


def _solved(family, theta: np.ndarray) -> pa.Table:
    """A table as ``solve`` writes it: the arm's D-H columns and theta_i."""
    table = _table(family)
    columns = {f"{k}_{i + 1}": np.full(len(theta), getattr(table, k)[i]) for i in range(family.dof)
               for k in DH_FIELDS}
    columns.update({f"theta_{i + 1}": theta[:, i] for i in range(family.dof)})
    columns["converged"] = np.ones(len(theta), dtype=bool)
    return pa.table(columns)


def test_check_collisions_flags_and_drops():
    from graphmatic_pl.ik.table import check_collisions

    family = _planar()
    theta = _poses((-math.pi / 2, math.pi / 2), (0.0, 0.0), (-math.pi / 3, -math.pi / 6)).numpy()
    flagged, outcome = check_collisions(_solved(family, theta), family, family.dof)
    assert flagged.column("collision").to_pylist() == ["self", "free", "ground"]
    assert outcome.tolist() == [SELF, FREE, GROUND]
    dropped, _ = check_collisions(_solved(family, theta), family, family.dof, drop=True)
    assert dropped.num_rows == 1 and dropped.column("theta_2").to_pylist() == [0.0]
    empty, outcome = check_collisions(_solved(family, theta[:0]), family, family.dof)
    assert empty.num_rows == 0 and len(outcome) == 0
    # the shapes fit the planar arm alone: a row of a longer arm is refused, not checked with shapes that do not fit
    other = _solved(family, theta).to_pydict()
    other["a_2"] = [0.4, 0.4, 0.8]
    with pytest.raises(UserInputError, match="row 2's D-H columns are not the arm of family 'planar'"):
        check_collisions(pa.table(other), family, family.dof)


def test_check_collisions_takes_each_rows_arm():
    """Rows of two configurations of the paper's dof3, each checked by its own arm's capsules. In tests/data/
    test_collision.py's plane, t2 = -90 deg lays link 2 level at height d1 and t3 = -90 deg hangs link 3 straight
    down from its end: with d1 = 0.4 its lowest point is 0.4 - a3, clear of the ground for a3 = 0.2 (0.2 m up, 0.3 m
    from link 1) and below it for a3 = 0.5."""
    from graphmatic_pl.ik.table import check_collisions
    from graphmatic_pl.kinematics import load_family

    family = load_family("dof3")
    arms = [family.dh_table(np.array(lengths)) for lengths in ([0.4, 0.3, 0.2], [0.4, 0.3, 0.5])]
    columns = {f"{k}_{i + 1}": [float(getattr(arm, k)[i]) for arm in arms] for i in range(3) for k in DH_FIELDS}
    columns.update({"theta_1": [0.0, 0.0], "theta_2": [-math.pi / 2] * 2, "theta_3": [-math.pi / 2] * 2})
    _, outcome = check_collisions(pa.table(columns), family, 3)
    assert outcome.tolist() == [FREE, GROUND]


def test_solve_check_collision_on_the_example(tmp_path, capsys, example):
    """``solve --method analytic --check-collision`` on the example's family: every exact solution flagged as the
    capsules say, each one python-fcl finds colliding on the shapes among them; ``drop`` keeps the free ones."""
    pytest.importorskip("eaik")
    from graphmatic_pl.kinematics.dh import dh_frames
    from graphmatic_pl.kinematics.pose import matrix_to_quat
    from graphmatic_pl.kinematics.urdf import family_yaml
    from tests.conftest import run_main

    family, geometry, theta = example
    (tmp_path / "ur5e.yaml").write_text(family_yaml(family))
    table = _table(family)
    poses = dh_frames(theta[:40], table)[:, -1]
    columns = {f"{k}_{i + 1}": np.full(40, getattr(table, k)[i]) for i in range(6) for k in DH_FIELDS}
    columns.update(x=poses[:, 0, 3].numpy(), y=poses[:, 1, 3].numpy(), z=poses[:, 2, 3].numpy())
    columns.update(zip(("qw", "qx", "qy", "qz"), matrix_to_quat(poses[:, :3, :3]).numpy().T))
    pq.write_table(pa.table(columns), tmp_path / "targets.parquet")
    args = ["solve", "--method", "analytic", "--family", str(tmp_path / "ur5e.yaml"), "--input",
            str(tmp_path / "targets.parquet")]
    code, _, out = run_main([*args, "--output", str(tmp_path / "flagged.parquet"), "--check-collision"], capsys)
    assert code == 0 and "answers collide" in out and "(the robot's own shapes)" in out
    flagged = pq.read_table(tmp_path / "flagged.parquet")
    angles = np.stack([flagged.column(f"theta_{i}").to_numpy() for i in range(1, 7)], 1)
    labels = np.array(flagged.column("collision").to_pylist())
    shapes = FclChecker(geometry, exact=True).check(angles)
    assert set(labels) == {"free", "ground", "self"}
    assert np.array_equal(labels, np.array(["free", "ground", "self"])[make_checker(geometry).check(angles)])
    assert not ((shapes != FREE) & (labels == "free")).any()
    code, _, _ = run_main([*args, "--output", str(tmp_path / "free.parquet"), "--check-collision", "drop",
                           "--quiet"], capsys)
    free = pq.read_table(tmp_path / "free.parquet")
    assert code == 0 and free.num_rows == (labels == "free").sum() and "collision" not in free.column_names
    # without a family (no checkpoint, no --family) there is no collision model: one line, exit 2, nothing written
    code, line, _ = run_main(["solve", "--method", "analytic", "--input", str(tmp_path / "targets.parquet"),
                              "--output", str(tmp_path / "none.parquet"), "--check-collision"], capsys)
    assert code == 2 and "--check-collision needs the arms' family" in line
    assert not (tmp_path / "none.parquet").exists()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5", "ur5e", "ur10", "ur10e", "panda", "iiwa14", "puma560", "irb120"])
def test_the_capsules_find_every_collision_of_each_bundled_robots_export(tmp_path, name):
    """Every bundled robot through to-urdf and from-urdf (its capsules become shapes, cylinders and spheres merged
    back), on 10,000 random configurations: python-fcl on the shapes as they are finds nothing the capsules miss."""
    from graphmatic_pl.kinematics import load_family
    from graphmatic_pl.kinematics.urdf import write_urdf

    bundled = load_family(name)
    path = write_urdf(bundled, _table(bundled), tmp_path / f"{name}.urdf", name)
    family = family_from_urdf(path, "base_link", "tool0")
    geometry = LinkGeometry.for_family(family, _table(family))
    rng = np.random.default_rng(11)
    low = np.array([j.theta_range[0] for j in family.joints])
    high = np.array([j.theta_range[1] for j in family.joints])
    theta = torch.from_numpy(rng.uniform(low, high, (10_000, family.dof)))
    capsules = make_checker(geometry).check(theta)
    shapes = FclChecker(geometry, exact=True).check(theta)
    assert (shapes != FREE).any() and not ((shapes != FREE) & (capsules == FREE)).any()
