"""The 1-degree L-inf distinctness rule, against an O(n^2) sequential loop."""

import numpy as np
import pytest

from graphmatic_pl.data.distinct import DistinctFilter, circular_linf, joint_space_capacity


def reference(theta_deg, period, threshold=1.0):
    """The paper's rule as written: accept if farther than threshold from every accepted sample."""
    accepted, keep = [], []
    for x in theta_deg:
        ok = all(circular_linf(x, y, period) > threshold for y in accepted)
        keep.append(ok)
        if ok:
            accepted.append(x)
    return np.array(keep)


def full_circle(n):
    return DistinctFilter(np.zeros(n), np.full(n, 360.0), np.ones(n, dtype=bool))


def test_wrap_around_on_the_circle():
    f = full_circle(2)
    keep = f.add(np.array([[359.5, 100.0], [0.2, 100.3], [358.4, 100.0], [1.3, 99.0]]))
    # 359.5 vs 0.2: 0.7 deg apart -> duplicate; 358.4 is 1.1 from 359.5; 1.3 is 1.8 from 359.5 and 1.1 from 0.2
    # on joint 1 and 1.0 from 100 on joint 2 -> it is 1.8 from the first accepted sample: kept.
    assert keep.tolist() == [True, False, True, True]
    assert len(f) == 3


def test_threshold_is_strict():
    f = full_circle(1)
    assert f.add(np.array([[10.0], [11.0], [12.5]])).tolist() == [True, False, True]  # exactly 1 deg: rejected


def test_linf_uses_every_joint():
    f = full_circle(3)
    # Close on two joints but 5 degrees apart on the third: distinct.
    assert f.add(np.array([[10.0, 10.0, 10.0], [10.5, 10.5, 15.0]])).tolist() == [True, True]


@pytest.mark.parametrize("batch", [1, 7, 50, 1000])
def test_any_batching_equals_sequential_rule(batch):
    rng = np.random.default_rng(batch)
    # Crowded: 3 joints within 8 degrees of the wrap-around, so that many candidates conflict.
    theta = np.mod(rng.uniform(-4, 4, size=(1200, 3)), 360.0)
    period = np.full(3, 360.0)
    expected = reference(theta, period)
    assert 0.1 < expected.mean() < 0.9  # the case is not trivial
    f = full_circle(3)
    got = np.concatenate([f.add(theta[i : i + batch]) for i in range(0, len(theta), batch)])
    np.testing.assert_array_equal(got, expected)
    assert len(f) == expected.sum()


def test_non_periodic_joint_does_not_wrap():
    # A joint of range [-90, 90] degrees: -89.6 and 89.8 are 179.4 apart, not 0.6.
    f = DistinctFilter(np.array([-90.0]), np.array([180.0]), np.array([False]))
    assert f.add(np.array([[-89.6], [89.8], [89.9]])).tolist() == [True, True, False]


def test_mixed_joints_match_reference():
    rng = np.random.default_rng(4)
    theta = np.stack([rng.uniform(0, 6, 800), rng.uniform(-5, 5, 800)], axis=1)
    theta[:, 0] = np.mod(theta[:, 0] - 3, 360.0)  # the periodic joint straddles 0
    f = DistinctFilter(np.array([0.0, -5.0]), np.array([360.0, 10.0]), np.array([True, False]))
    got = np.concatenate([f.add(theta[i : i + 64]) for i in range(0, 800, 64)])
    np.testing.assert_array_equal(got, reference(theta, np.array([360.0, np.inf])))


def test_capacity_is_an_upper_bound():
    # Volume bound: cubes of side 1 around the samples are disjoint.
    assert joint_space_capacity([360.0], [True]) == 359
    assert joint_space_capacity([360.0] * 3, [True] * 3) == 360**3 - 1
    assert joint_space_capacity([10.0], [False]) == 10  # 11 unit cubes fit in [-0.5, 10.5], strictly fewer
    assert joint_space_capacity([10.5], [False]) == 11
    # A lattice on the 2-torus beats 359 x 359 = 128,881: the bound must allow it.
    n = 129_239
    k = np.arange(n)
    points = np.stack([k * 360.0 / n, np.mod(359 * k * 360.0 / n, 360.0)], axis=1)
    f = full_circle(2)
    assert f.add(points).all()
    assert joint_space_capacity([360.0, 360.0], [True, True]) >= n
