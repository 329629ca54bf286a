"""Real robots' families: signed and modified D-H, base and tool, the scale sampling, the bundled robots."""

import math

import numpy as np
import pytest
import torch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics import Family, bundled_families, load_family
from graphmatic_pl.kinematics.family import transform_matrix, xyz_rpy
from graphmatic_pl.kinematics.urdf import robot_frames
from tests.closed_form import rot_x, rot_z, trans

ROBOTS = ["iiwa14", "irb120", "panda", "puma560", "ur10", "ur10e", "ur5", "ur5e"]
DEG = math.pi / 180


def _nominal(family: Family):
    return family.dh_table(np.array([j.nominal_length for j in family.joints]))


def _tip(family: Family, table, q) -> np.ndarray:
    return robot_frames(family, table, torch.as_tensor(q, dtype=torch.float64).reshape(-1, family.dof))[:, -1].numpy()


def _tz(v):
    return trans(0, 0, v)


def _tx(v):
    return trans(v, 0, 0)


def test_the_robots_are_bundled():
    assert set(ROBOTS) <= set(bundled_families())
    for name in ROBOTS:
        family = load_family(name)
        assert family.length_sampling == "scale" and all(j.length == "ad" for j in family.joints)


def test_ur5_zero_pose_is_the_published_one():
    # UR's D-H at q = 0: x = a2 + a3, y = -(d4 + d6), z = d1 - d5, the tool's z axis along -y.
    tip = _tip(load_family("ur5"), _nominal(load_family("ur5")), np.zeros(6))[0]
    assert tip[:3, 3] == pytest.approx([-0.425 - 0.39225, -(0.10915 + 0.0823), 0.089159 - 0.09465], abs=1e-12)
    assert tip[:3, 2] == pytest.approx([0, -1, 0], abs=1e-12)


@pytest.mark.parametrize("name, d1, a2, a3, d4, d5, d6", [
    ("ur5", 0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823),
    ("ur5e", 0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    ("ur10", 0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922),
    ("ur10e", 0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
])
def test_each_ur_has_its_own_published_rows(name, d1, a2, a3, d4, d5, d6):
    """UR's published values, typed here again: the zero pose, and one pose against the elementary product."""
    family = load_family(name)
    tip = _tip(family, _nominal(family), np.zeros(6))[0]
    assert tip[:3, 3] == pytest.approx([a2 + a3, -(d4 + d6), d1 - d5], abs=1e-12)
    q = np.array([0.3, -1.1, 0.9, -0.4, 1.3, 2.0])
    rows = [(0, d1, math.pi / 2), (a2, 0, 0), (a3, 0, 0), (0, d4, math.pi / 2), (0, d5, -math.pi / 2), (0, d6, 0)]
    expected = np.eye(4)
    for (a, d, alpha), theta in zip(rows, q):
        expected = expected @ rot_z(theta) @ _tz(d) @ _tx(a) @ rot_x(alpha)
    np.testing.assert_allclose(_tip(family, _nominal(family), q)[0], expected, rtol=0, atol=1e-12)


def _modified_product(rows, q, flange):
    """Craig's modified D-H written out: prod Rx(alpha_(i-1)) Tx(a_(i-1)) Rz(theta_i) Tz(d_i), then the flange."""
    out = np.eye(4)
    for (a, d, alpha), theta in zip(rows, q):
        out = out @ rot_x(alpha) @ _tx(a) @ rot_z(theta) @ _tz(d)
    return out @ _tz(flange)


def test_panda_modified_rows_give_the_modified_product():
    # Franka's published table, typed here again (a, d, alpha in m and rad), independent of the family file
    rows = [(0, 0.333, 0), (0, 0, -math.pi / 2), (0, 0.316, math.pi / 2), (0.0825, 0, math.pi / 2),
            (-0.0825, 0.384, -math.pi / 2), (0, 0, math.pi / 2), (0.088, 0, math.pi / 2)]
    panda = load_family("panda")
    table = _nominal(panda)
    assert _tip(panda, table, np.zeros(7))[0][:3, 3] == pytest.approx([0.088, 0, 0.926], abs=1e-12)
    rng = np.random.default_rng(0)
    for q in rng.uniform(-2.8, 2.8, size=(20, 7)):
        assert _tip(panda, table, q)[0] == pytest.approx(_modified_product(rows, q, 0.107), abs=1e-12)


def test_a_modified_first_row_goes_into_the_base():
    raw = {"name": "m", "convention": "modified", "length_rule": {"sampling": "scale", "scale": [0.5, 2]},
           "joints": [{"theta": [-3, 3], "theta_off": 0, "a": 0.1, "d": 0.2, "alpha": 0.3},
                      {"theta": [-3, 3], "theta_off": 0, "a": 0.4, "d": 0.0, "alpha": -0.5}]}
    family = Family.from_dict(raw)
    assert family.base is not None
    q = np.array([0.7, -1.1])
    expected = _modified_product([(0.1, 0.2, 0.3), (0.4, 0.0, -0.5)], q, 0.0)
    assert _tip(family, _nominal(family), q)[0] == pytest.approx(expected, abs=1e-12)


def test_scale_keeps_signs_and_zeros_and_stays_in_range():
    ur5 = load_family("ur5")
    rng = np.random.default_rng(1)
    for _ in range(200):
        lengths = ur5.sample_link_lengths(rng)
        table = ur5.dh_table(lengths)
        factors = []
        for j, a, d in zip(ur5.joints, table.a, table.d):
            for value, nominal in ((a, j.a[0]), (d, j.d[0])):
                if nominal == 0:
                    assert value == 0
                else:
                    assert np.sign(value) == np.sign(nominal)
                    factors.append(value / nominal)
        assert 0.8 - 1e-12 <= min(factors) and max(factors) <= 1.2 + 1e-12
        # one factor per row: a row's a and d scale together, and U_i = hypot(a_i, d_i)
        assert np.hypot(table.a, table.d) == pytest.approx(lengths, rel=1e-14)


def test_a_row_scale_of_one_stays_fixed():
    raw = {"name": "s", "length_rule": {"sampling": "scale", "scale": [0.5, 2]},
           "joints": [{"theta": [-3, 3], "theta_off": 0, "a": -0.3, "d": 0.1, "alpha": 0, "scale": 1},
                      {"theta": [-3, 3], "theta_off": 0, "a": 0.2, "d": 0, "alpha": 0}]}
    family = Family.from_dict(raw)
    rng = np.random.default_rng(0)
    tables = [family.dh_table(family.sample_link_lengths(rng)) for _ in range(50)]
    assert {(t.a[0], t.d[0]) for t in tables} == {(-0.3, 0.1)}
    assert len({t.a[1] for t in tables}) == 50


@pytest.mark.parametrize("change, expected", [
    ({"length_rule": {"sampling": "scale", "scale": [-0.5, 1.2]}}, "never crosses 0"),
    ({"length_rule": {"sampling": "scale", "scale": [0, 1.2]}}, "never crosses 0"),
    ({"convention": "craig"}, "convention"),
    ({"length_rule": {"sampling": "uniform"}}, "length"),
    ({"base": {"xyz": [0, 0]}}, "base.xyz"),
    ({"tool": {"xyz": [0, 0, 0], "rpy": [0, 0, 0], "scale": 2}}, "tool"),
])
def test_bad_robot_families_are_refused(change, expected):
    raw = {"name": "bad", "length_rule": {"sampling": "scale", "scale": [0.8, 1.2]},
           "joints": [{"theta": [-3, 3], "theta_off": 0, "a": -0.3, "d": 0.1, "alpha": 0}], **change}
    with pytest.raises(UserInputError, match=expected):
        Family.from_dict(raw)


def test_rows_that_name_a_length_refuse_the_scale_sampling_and_vice_versa():
    paper = load_family("dof3").to_dict()
    with pytest.raises(UserInputError, match="scale"):
        Family.from_dict({**paper, "length_rule": {"sampling": "scale"}})
    robot = {"name": "r", "length_rule": {"sampling": "scale"},
             "joints": [{"theta": [-3, 3], "theta_off": 0, "a": [0.1, 0.2], "d": 0, "alpha": 0}]}
    with pytest.raises(UserInputError, match="nominal robot's single value"):
        Family.from_dict(robot)
    with pytest.raises(UserInputError, match="'scale' for a modified"):
        Family.from_dict({**paper, "convention": "modified"})


def test_the_papers_families_keep_their_layout():
    # Only the keys the paper's families always had: their manifests and digests do not change.
    for name in ("dof3", "dof5", "dof6"):
        out = load_family(name).to_dict()
        assert set(out) == {"name", "units", "link_radius", "length_rule", "joints"}
        assert all(set(row) == {"theta", "theta_off", "a", "d", "alpha", "length"} for row in out["joints"])


@pytest.mark.parametrize("name", ROBOTS)
def test_robot_families_round_trip_through_their_dict(name):
    family = load_family(name)
    again = Family.from_dict(family.to_dict())
    assert again == family and again.digest() == family.digest()


def test_base_and_tool_wrap_the_chain():
    xyz, rpy = (0.1, -0.2, 0.3), (0.4, -0.5, 0.6)
    raw = {"name": "bt", "length_rule": {"sampling": "scale"}, "base": {"xyz": list(xyz), "rpy": list(rpy)},
           "tool": {"xyz": [0, 0, 0.1], "rpy": [0, 0, 0]},
           "joints": [{"theta": [-3, 3], "theta_off": 0.2, "a": 0.3, "d": 0.1, "alpha": 0.5}]}
    family = Family.from_dict(raw)
    q = 0.9
    expected = transform_matrix(xyz, rpy) @ rot_z(q + 0.2) @ _tz(0.1) @ _tx(0.3) @ rot_x(0.5) @ _tz(0.1)
    assert _tip(family, _nominal(family), [q])[0] == pytest.approx(expected, abs=1e-12)


def test_xyz_rpy_inverts_transform_matrix():
    rng = np.random.default_rng(0)
    for _ in range(100):
        xyz, rpy = rng.normal(size=3), rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        back = xyz_rpy(transform_matrix(xyz, rpy))
        assert transform_matrix(*back) == pytest.approx(transform_matrix(xyz, rpy), abs=1e-12)
    locked = transform_matrix((0, 0, 0), (0.3, math.pi / 2, 0.2))  # gimbal lock: still the same rotation
    assert transform_matrix(*xyz_rpy(locked)) == pytest.approx(locked, abs=1e-12)
    # and near it, where roll = atan2(R21, R22) loses digits as 1 / cos(pitch): products of transforms carry 1e-16
    for eps in (1e-7, 1e-9, 1e-12):
        for sign in (1, -1):
            near = transform_matrix((0, 0, 0), (0.7, sign * (math.pi / 2 - eps), -0.4)) @ transform_matrix(
                (0.1, 0.2, 0.3), (0.3, 0.2, 0.1))
            assert np.abs(transform_matrix(*xyz_rpy(near)) - near).max() < 1e-14


def test_a_number_yaml_reads_as_text_is_still_a_number():
    raw = {"name": "s", "length_rule": {"sampling": "scale"},
           "joints": [{"theta": [-3, 3], "theta_off": 0, "a": "5e-05", "d": 0.1, "alpha": 0}]}
    assert Family.from_dict(raw).joints[0].a == (5e-05, 5e-05)
    for bad in ("five", "nan", 10 ** 400):
        raw["joints"][0]["a"] = bad
        with pytest.raises(UserInputError, match="joints\\[0\\].a: expected a finite number"):
            Family.from_dict(raw)
