"""Tests of graphmatic_pl.data.collision: segment distances, link geometry, posed arms, backend agreement.

Hand-worked geometry of the ``dof3`` family (paper Table III, standard D-H): link 1 is the vertical
segment (0, 0, 0) -> (0, 0, d1). Frame 1 has x1 = (cos t1, sin t1, 0) and, because alpha_1 = 90 deg,
y1 = (0, 0, 1) (straight up) and z1 horizontal. Links 2 and 3 turn about z1 / z2, which are parallel,
so they stay in the vertical plane spanned by x1 and the world z axis, which also holds link 1. In
that plane (horizontal coordinate h along x1, height z):

* link 2 runs from (0, d1) at the angle beta = t2 + 90 deg (from x1 towards up) for a2;
* link 3 continues at the angle gamma = beta + t3 for a3.

So t2 = t3 = 0 is the upright arm, and every pose below is a pair (beta, gamma).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.optimize import minimize

from graphmatic_pl.data.collision import (
    BACKENDS,
    FREE,
    GROUND,
    SELF,
    FclChecker,
    LinkGeometry,
    VectorizedChecker,
    make_checker,
    segment_distance_sq,
)
from graphmatic_pl.kinematics.family import DHTable, Family, load_family

FAMILIES = ("dof3", "dof5", "dof6")


def _dist_sq(p1, q1, p2, q2) -> float:
    as_t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    return float(segment_distance_sq(as_t(p1), as_t(q1), as_t(p2), as_t(q2)))


# --- segment_distance_sq: hand-worked cases -----------------------------------------------------------


@pytest.mark.parametrize("h", [0.0, 0.01, 0.5, 3.0])
def test_crossing_perpendicular_segments(h):
    assert _dist_sq((-1, 0, 0), (1, 0, 0), (0, -1, h), (0, 1, h)) == pytest.approx(h * h, abs=1e-15)


def test_perpendicular_segments_crossing_off_centre():
    # Closest points (0.5, 0, 0) on the first and (0.5, 0, 2) on the second: both interior.
    assert _dist_sq((0, 0, 0), (2, 0, 0), (0.5, -3, 2), (0.5, 1, 2)) == pytest.approx(4.0, abs=1e-14)


def test_parallel_overlapping_segments():
    # Overlap on x in [1, 2]; the lines are sqrt(0.3^2 + 0.4^2) = 0.5 apart.
    d = _dist_sq((0, 0, 0), (2, 0, 0), (1, 0.3, 0.4), (5, 0.3, 0.4))
    assert d == pytest.approx(0.25, abs=1e-14)
    # The same pair given in the other orders and directions.
    assert _dist_sq((1, 0.3, 0.4), (5, 0.3, 0.4), (0, 0, 0), (2, 0, 0)) == pytest.approx(0.25, abs=1e-14)
    assert _dist_sq((2, 0, 0), (0, 0, 0), (5, 0.3, 0.4), (1, 0.3, 0.4)) == pytest.approx(0.25, abs=1e-14)
    # One segment inside the other.
    assert _dist_sq((0, 0, 0), (10, 0, 0), (3, 0, 1), (4, 0, 1)) == pytest.approx(1.0, abs=1e-14)


def test_parallel_disjoint_collinear_segments():
    # Gap between the end points (1, 0, 0) and (3, 0, 0).
    assert _dist_sq((0, 0, 0), (1, 0, 0), (3, 0, 0), (5, 0, 0)) == pytest.approx(4.0, abs=1e-14)
    assert _dist_sq((5, 0, 0), (3, 0, 0), (1, 0, 0), (0, 0, 0)) == pytest.approx(4.0, abs=1e-14)
    assert _dist_sq((3, 0, 0), (5, 0, 0), (0, 0, 0), (1, 0, 0)) == pytest.approx(4.0, abs=1e-14)


def test_parallel_disjoint_offset_segments():
    # Parallel, not collinear, not overlapping: end points (1, 0, 0) and (2, 1, 0).
    assert _dist_sq((0, 0, 0), (1, 0, 0), (2, 1, 0), (4, 1, 0)) == pytest.approx(2.0, abs=1e-14)
    # Antiparallel.
    assert _dist_sq((0, 0, 0), (1, 0, 0), (4, 1, 0), (2, 1, 0)) == pytest.approx(2.0, abs=1e-14)


def test_endpoint_to_interior():
    # The end (0, 0, 1) of the first segment lies above the middle of the second.
    assert _dist_sq((0, 0, 5), (0, 0, 1), (-1, 0, 0), (1, 0, 0)) == pytest.approx(1.0, abs=1e-14)
    # The other way round: the interior of the first, the start of the second.
    assert _dist_sq((-1, 0, 0), (1, 0, 0), (0.3, 0.4, 0), (0.3, 7, 0)) == pytest.approx(0.16, abs=1e-14)
    # An end point lying on the other segment.
    assert _dist_sq((0, 0, 0), (2, 0, 0), (1, 0, 0), (1, 1, 1)) == pytest.approx(0.0, abs=1e-14)
    # A T-junction in a plane: end (0, 0.5, 0) is 0.5 from the middle of the x segment.
    assert _dist_sq((-1, 0, 0), (1, 0, 0), (0, 3, 0), (0, 0.5, 0)) == pytest.approx(0.25, abs=1e-14)


def test_skew_segments_closest_at_both_ends():
    # The infinite lines (x axis, and the line through (0, 0, 1) along y) are closest at the
    # origin / (0, 0, 1), outside both segments: the answer is end (2, 0, 0) to end (0, 3, 1).
    assert _dist_sq((2, 0, 0), (5, 0, 0), (0, 3, 1), (0, 6, 1)) == pytest.approx(4 + 9 + 1, abs=1e-13)
    assert _dist_sq((5, 0, 0), (2, 0, 0), (0, 6, 1), (0, 3, 1)) == pytest.approx(14.0, abs=1e-13)
    # Skew, not perpendicular: the first end of one against the second end of the other.
    p1, q1 = np.array([1.0, 1.0, 0.0]), np.array([3.0, 2.0, 0.0])
    p2, q2 = np.array([-2.0, 0.0, 1.0]), np.array([0.0, 0.5, 2.0])
    assert _dist_sq(p1, q1, p2, q2) == pytest.approx(float(((p1 - q2) ** 2).sum()), abs=1e-13)


def test_batched_shapes():
    p1 = torch.zeros(4, 7, 3, dtype=torch.float64)
    q1 = p1 + torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    p2 = p1 + torch.tensor([0.5, -1.0, 2.0], dtype=torch.float64)
    q2 = p1 + torch.tensor([0.5, 1.0, 2.0], dtype=torch.float64)
    out = segment_distance_sq(p1, q1, p2, q2)
    assert out.shape == (4, 7)
    torch.testing.assert_close(out, torch.full((4, 7), 4.0, dtype=torch.float64))


def _brute_force_dist(p1, q1, p2, q2, grid: int = 201) -> float:
    """Minimum distance over a fine (s, t) grid, refined by a bounded local minimisation."""
    s = np.linspace(0.0, 1.0, grid)
    a = p1 + s[:, None] * (q1 - p1)  # (grid, 3)
    b = p2 + s[:, None] * (q2 - p2)
    dist = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    i, j = np.unravel_index(np.argmin(dist), dist.shape)

    def f(x):
        diff = p1 + x[0] * (q1 - p1) - p2 - x[1] * (q2 - p2)
        return float(diff @ diff)

    best = minimize(f, x0=[s[i], s[j]], bounds=[(0.0, 1.0), (0.0, 1.0)], method="L-BFGS-B",
                    options={"ftol": 1e-15, "gtol": 1e-12})
    return math.sqrt(min(best.fun, float(dist[i, j])))


def test_segment_distance_matches_brute_force():
    rng = np.random.default_rng(1234)
    pairs = []
    for k in range(300):
        p1, q1, p2, q2 = rng.uniform(-1.0, 1.0, (4, 3))
        if k % 3 == 1:  # nearly parallel
            q2 = p2 + (q1 - p1) * rng.uniform(-2, 2) + rng.normal(0, 1e-3, 3)
        elif k % 3 == 2:  # short against long
            q2 = p2 + rng.normal(0, 0.05, 3)
        pairs.append((p1, q1, p2, q2))
    arrays = [torch.tensor(np.stack(x), dtype=torch.float64) for x in zip(*pairs, strict=True)]
    got = segment_distance_sq(*arrays).sqrt().numpy()
    want = np.array([_brute_force_dist(*pair) for pair in pairs])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    # The exact answer is a lower bound of every sampled distance (up to rounding).
    assert np.all(got <= want + 1e-12)


def test_segment_distance_exactly_parallel_random():
    rng = np.random.default_rng(99)
    pairs = []
    for _ in range(100):
        p1, q1, p2 = rng.uniform(-1.0, 1.0, (3, 3))
        q2 = p2 + (q1 - p1) * rng.choice([-1.5, -0.5, 0.7, 2.0])
        pairs.append((p1, q1, p2, q2))
    arrays = [torch.tensor(np.stack(x), dtype=torch.float64) for x in zip(*pairs, strict=True)]
    got = segment_distance_sq(*arrays).sqrt().numpy()
    want = np.array([_brute_force_dist(*pair) for pair in pairs])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


# --- LinkGeometry ------------------------------------------------------------------------------------


def _geometry(name: str, seed: int = 0) -> LinkGeometry:
    family = load_family(name)
    table = family.dh_table(family.sample_link_lengths(np.random.default_rng(seed)))
    return LinkGeometry.from_table(table, family.link_radius)


def test_geometry_dof3():
    geo = _geometry("dof3")
    # Table III: link 1 is d (a = 0), links 2 and 3 are a (d = 0).
    assert geo.segments == ((1, "d"), (2, "a"), (3, "a"))
    assert geo.pairs.tolist() == [[0, 2]]  # link 1 against link 3
    assert geo.ground.tolist() == [1, 2]  # links 2 and 3
    assert geo.radius == pytest.approx(0.02)


def test_geometry_dof5():
    geo = _geometry("dof5")
    # Table IV: d, a, a, a, d.
    assert geo.segments == ((1, "d"), (2, "a"), (3, "a"), (4, "a"), (5, "d"))
    assert geo.pairs.tolist() == [[0, 2], [0, 3], [0, 4], [1, 3], [1, 4], [2, 4]]
    assert geo.ground.tolist() == [1, 2, 3, 4]


def test_geometry_dof6():
    geo = _geometry("dof6")
    # Table V: d, a, a, d, a, d (d6 = 5 cm fixed).
    assert geo.segments == ((1, "d"), (2, "a"), (3, "a"), (4, "d"), (5, "a"), (6, "d"))
    assert geo.pairs.tolist() == [[i, j] for i in range(6) for j in range(i + 2, 6)]
    assert geo.ground.tolist() == [1, 2, 3, 4, 5]


def _table(a, d, alpha=None, theta_off=None) -> DHTable:
    n = len(a)
    return DHTable(a=np.array(a, dtype=float), d=np.array(d, dtype=float),
                   alpha=np.array(alpha if alpha is not None else [math.pi / 2] * n, dtype=float),
                   theta_off=np.array(theta_off if theta_off is not None else [0.0] * n, dtype=float))


def test_geometry_link_with_both_a_and_d():
    geo = LinkGeometry.from_table(_table(a=[0.0, 0.3, 0.2], d=[0.5, 0.1, 0.0]), 0.02)
    assert geo.segments == ((1, "d"), (2, "d"), (2, "a"), (3, "a"))
    assert geo.pairs.tolist() == [[0, 3]]  # only link 1 against link 3; both segments of link 2 are adjacent
    assert geo.ground.tolist() == [1, 2, 3]
    theta = torch.tensor([[0.3, -1.1, 2.0]], dtype=torch.float64)
    ends = geo.endpoints(theta)[0]
    assert ends.shape == (4, 2, 3)
    # The polyline is continuous: each segment starts where the previous one ends.
    torch.testing.assert_close(ends[1:, 0], ends[:-1, 1])
    torch.testing.assert_close(ends[:, 1].sub(ends[:, 0]).norm(dim=-1),
                               torch.tensor([0.5, 0.1, 0.3, 0.2], dtype=torch.float64))


def test_geometry_drops_zero_length_segment():
    geo = LinkGeometry.from_table(_table(a=[0.0, 0.3, 0.0, 0.2], d=[0.5, 0.0, 0.0, 0.0]), 0.02)
    assert geo.segments == ((1, "d"), (2, "a"), (4, "a"))
    assert all(link != 3 for link, _ in geo.segments)
    assert geo.pairs.tolist() == [[0, 2], [1, 2]]  # link 1-4 and link 2-4
    assert geo.ground.tolist() == [1, 2]


# --- hand-posed dof3 arms ----------------------------------------------------------------------------

D1, A2, A3 = 0.40, 0.30, 0.20  # within Table III's ranges (cm: 40-60, 24-36, 15-20)


def _dof3_geometry() -> LinkGeometry:
    family = load_family("dof3")
    return LinkGeometry.from_table(family.dh_table(np.array([D1, A2, A3])), family.link_radius)


def _pose(t1_deg: float, beta_deg: float, gamma_deg: float) -> list[float]:
    """Joint angles (rad, in [0, 2 pi)) of the dof3 pose with link 2 at beta and link 3 at gamma."""
    t2, t3 = beta_deg - 90.0, gamma_deg - beta_deg
    return [math.radians(x % 360.0) for x in (t1_deg, t2, t3)]


# Upright: links 2 and 3 straight up -> free.
# Link 2 60 deg below horizontal, link 3 straight down: its end is at
#   z = 0.4 - 0.3 sin 60 - 0.2 = -0.06 < r, 0.15 m out from link 1 -> ground only.
# Link 2 60 deg below horizontal, link 3 horizontal back towards the base: it runs from h = 0.15 to
#   h = -0.05 at z = 0.4 - 0.26 = 0.14, crossing link 1 (h = 0, z in [0, 0.4]) -> self.
# Link 2 horizontal, link 3 straight down: end at z = 0.2, 0.3 m out -> free.
# Link 2 straight down (onto link 1, adjacent: not checked), link 3 continuing down: end at
#   z = 0.4 - 0.3 - 0.2 = -0.1 -> ground, reported before the self-collision of link 3 with link 1.
POSES = [
    (_pose(0.0, 90.0, 90.0), FREE),
    (_pose(37.0, 90.0, 90.0), FREE),
    (_pose(0.0, -60.0, -90.0), GROUND),
    (_pose(123.0, -60.0, -90.0), GROUND),
    (_pose(0.0, -60.0, 180.0), SELF),
    (_pose(250.0, -60.0, 180.0), SELF),
    (_pose(0.0, 0.0, -90.0), FREE),
    (_pose(10.0, -90.0, -90.0), GROUND),
]


def test_dof3_pose_geometry():
    geo = _dof3_geometry()
    theta = torch.tensor([_pose(0.0, -60.0, -90.0)], dtype=torch.float64)
    ends = geo.endpoints(theta)[0].numpy()
    s = math.sin(math.radians(60.0))
    np.testing.assert_allclose(ends[0], [[0, 0, 0], [0, 0, D1]], atol=1e-12)
    np.testing.assert_allclose(ends[1], [[0, 0, D1], [A2 / 2, 0, D1 - A2 * s]], atol=1e-12)
    np.testing.assert_allclose(ends[2], [[A2 / 2, 0, D1 - A2 * s], [A2 / 2, 0, D1 - A2 * s - A3]], atol=1e-12)
    up = geo.endpoints(torch.tensor([_pose(0.0, 90.0, 90.0)], dtype=torch.float64))[0].numpy()
    np.testing.assert_allclose(up[2, 1], [0, 0, D1 + A2 + A3], atol=1e-12)


@pytest.mark.parametrize("backend", ["vectorized", "fcl"])
def test_dof3_hand_posed(backend):
    checker = make_checker(_dof3_geometry(), backend)
    theta = np.array([pose for pose, _ in POSES])
    assert checker.check(theta).tolist() == [code for _, code in POSES]


def _threshold_geometry(eps: float, kind: str) -> tuple[LinkGeometry, np.ndarray]:
    """A dof3-like arm whose margin to the ``kind`` threshold is exactly ``eps`` metres, and its pose.

    Link 2 is horizontal (beta = 0). ``ground``: link 3 points straight down, its end at
    z = d1 - a3 = r + eps. ``self``: link 3 points back towards link 1, its end at h = a2 - a3 = 2 r + eps
    at the height of link 1's top end, so the segment distance is 2 r + eps.
    """
    base = load_family("dof3").dh_table(np.array([D1, A2, A3]))
    a3 = D1 - 0.02 - eps if kind == "ground" else A2 - 0.04 - eps
    table = DHTable(a=np.array([0.0, A2, a3]), d=base.d, alpha=base.alpha, theta_off=base.theta_off)
    gamma = -90.0 if kind == "ground" else 180.0
    return LinkGeometry.from_table(table, 0.02), np.array([_pose(0.3, 0.0, gamma)])


@pytest.mark.parametrize("kind,code", [("ground", GROUND), ("self", SELF)])
def test_vectorized_exact_at_threshold(kind, code):
    for eps in (1e-3, 1e-6, 1e-9):
        geo, theta = _threshold_geometry(eps, kind)
        assert make_checker(geo).check(theta).tolist() == [FREE], eps
        geo, theta = _threshold_geometry(-eps, kind)
        assert make_checker(geo).check(theta).tolist() == [code], -eps


@pytest.mark.parametrize("kind,code", [("ground", GROUND), ("self", SELF)])
def test_fcl_near_threshold(kind, code):
    # python-fcl's capsule-capsule test has a tolerance of about 1e-6 m (it misses a 3e-7 m
    # penetration), so the reference is only compared this far from the threshold.
    for eps in (1e-3, 1e-5):
        geo, theta = _threshold_geometry(eps, kind)
        assert make_checker(geo, "fcl").check(theta).tolist() == [FREE], eps
        geo, theta = _threshold_geometry(-eps, kind)
        assert make_checker(geo, "fcl").check(theta).tolist() == [code], -eps


def test_make_checker_backends():
    geo = _dof3_geometry()
    assert isinstance(make_checker(geo), VectorizedChecker)
    assert isinstance(make_checker(geo, "fcl"), FclChecker)
    with pytest.raises(ValueError, match="unknown collision backend"):
        make_checker(geo, "bullet")  # type: ignore[arg-type]


def test_check_returns_uint8_codes():
    out = make_checker(_dof3_geometry()).check(np.zeros((5, 3)))
    assert out.dtype == np.uint8 and out.shape == (5,)


# --- backend agreement -------------------------------------------------------------------------------

AGREEMENT_SAMPLES = 100_000
AGREEMENT_CONFIGS = 4
THRESHOLD_TOL = 1e-9  # m: decisions this close to a threshold are not compared


def _margins(geo: LinkGeometry, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance to the ground threshold and to the self-collision threshold of every sample (m)."""
    ends = geo.endpoints(torch.as_tensor(theta, dtype=torch.float64))
    ground = (ends[:, geo.ground, :, 2] - geo.radius).flatten(1).min(1).values.numpy()
    one, two = ends[:, geo.pairs[:, 0]], ends[:, geo.pairs[:, 1]]
    dist_sq = segment_distance_sq(one[:, :, 0], one[:, :, 1], two[:, :, 0], two[:, :, 1])
    self_margin = (dist_sq.sqrt() - 2.0 * geo.radius).min(1).values.numpy()
    return ground, self_margin


def _decisions(geo: LinkGeometry, theta: np.ndarray, margins) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both backends' decisions and the samples too near a threshold to compare; checks that the margins (worked
    out again by ``margins``) reproduce the fast backend's decision everywhere else."""
    fast = make_checker(geo, "vectorized").check(theta)
    reference = make_checker(geo, "fcl").check(theta)
    ground, self_margin = margins(geo, theta)
    # The decision is GROUND iff ground < 0, else SELF iff self_margin < 0: it can only flip by
    # rounding when one of the two margins is within the tolerance of zero.
    near = (np.abs(ground) < THRESHOLD_TOL) | (np.abs(self_margin) < THRESHOLD_TOL)
    # The margins themselves reproduce the fast backend's decision.
    expected = np.where(ground < 0, GROUND, np.where(self_margin < 0, SELF, FREE))
    np.testing.assert_array_equal(fast[~near], expected[~near])
    return fast, reference, near


@pytest.mark.slow
@pytest.mark.parametrize("name", FAMILIES)
def test_backends_agree(name):
    family = load_family(name)
    rng = np.random.default_rng(20240 + len(name) + family.dof)
    per_config = AGREEMENT_SAMPLES // AGREEMENT_CONFIGS
    compared, excluded, tally = 0, 0, np.zeros(3, dtype=np.int64)
    for _ in range(AGREEMENT_CONFIGS):
        geo = LinkGeometry.from_table(family.dh_table(family.sample_link_lengths(rng)), family.link_radius)
        theta = rng.uniform(0.0, 2.0 * math.pi, (per_config, family.dof))
        fast, reference, near = _decisions(geo, theta, _margins)
        mismatch = np.flatnonzero((fast != reference) & ~near)
        assert len(mismatch) == 0, (
            f"{name}: {len(mismatch)} of {per_config} decisions differ, "
            f"e.g. theta={theta[mismatch[0]].tolist()} "
            f"vectorized={fast[mismatch[0]]} fcl={reference[mismatch[0]]} margins (ground, self)="
            f"{[float(m[mismatch[0]]) for m in _margins(geo, theta)]}"
        )
        compared += int((~near).sum())
        excluded += int(near.sum())
        tally += np.bincount(reference[~near], minlength=3)
    assert compared + excluded == per_config * AGREEMENT_CONFIGS >= AGREEMENT_SAMPLES
    assert excluded <= 10, f"{excluded} samples within {THRESHOLD_TOL} m of a threshold"
    # Every outcome occurs often, so the comparison exercises all three decisions.
    assert np.all(tally > 1000), tally.tolist()


# --- real robots: per-link radii, a base's ground plane, always-colliding pairs ---------------------------------

ROBOTS = ["iiwa14", "irb120", "panda", "puma560", "ur10", "ur5"]


def _robot_margins(geo: LinkGeometry, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`_margins`, with every segment's own radius and the ground plane of the base, written out again."""
    ends = geo.endpoints(torch.as_tensor(theta, dtype=torch.float64))
    radii = torch.as_tensor(geo.segment_radii())
    normal, height = geo.ground_plane or ((0.0, 0.0, 1.0), 0.0)
    above = ends @ torch.tensor(normal, dtype=torch.float64) + height  # (B, S, 2)
    ground = (above[:, geo.ground] - radii[geo.ground, None]).flatten(1).min(1).values.numpy()
    one, two = ends[:, geo.pairs[:, 0]], ends[:, geo.pairs[:, 1]]
    dist = segment_distance_sq(one[:, :, 0], one[:, :, 1], two[:, :, 0], two[:, :, 1]).sqrt()
    self_margin = (dist - radii[geo.pairs[:, 0]] - radii[geo.pairs[:, 1]]).min(1).values.numpy()
    return ground, self_margin


def _with(name: str, **changes):
    raw = load_family(name).to_dict()
    raw.update(changes)
    return Family.from_dict(raw)


def _robot_tallies(name: str, samples: int) -> list[np.ndarray]:
    """Both backends decide alike on ``samples`` postures of each of 2 link-length draws of the robot as bundled,
    then with a radius per link and a tilted, raised base (the ground plane moves); FCL's outcome counts of each."""
    radii = {"joints": [{**row, "radius": 0.02 + 0.01 * (i % 3)}
                        for i, row in enumerate(load_family(name).to_dict()["joints"])],
             "base": {"xyz": [0.05, 0.0, 0.1], "rpy": [0.2, -0.1, 0.3]}}
    tallies = []
    for family in (load_family(name), _with(name, **radii)):
        rng = np.random.default_rng(7)
        tally = np.zeros(3, dtype=np.int64)
        for _ in range(2):
            geo = LinkGeometry.for_family(family, family.dh_table(family.sample_link_lengths(rng)))
            low = np.array([j.theta_range[0] for j in family.joints])
            high = np.array([j.theta_range[1] for j in family.joints])
            theta = rng.uniform(low, high, (samples, family.dof))
            fast, reference, near = _decisions(geo, theta, _robot_margins)
            np.testing.assert_array_equal(fast[~near], reference[~near])
            assert near.sum() <= 2
            tally += np.bincount(reference, minlength=3)
        tallies.append(tally)
    return tallies


@pytest.mark.parametrize("name", ROBOTS)
def test_backends_agree_on_the_robots(name):
    # 100 postures a draw here (python-fcl takes about 1 ms a posture); the slow test below checks 800 a draw
    # and that every outcome occurs among them
    _robot_tallies(name, 100)


@pytest.mark.slow
@pytest.mark.parametrize("name", ROBOTS)
def test_backends_agree_on_the_robots_in_every_outcome(name):
    for tally in _robot_tallies(name, 800):
        # free and ground outcomes on every robot; self-collisions where the limits let the links meet (the
        # iiwa's +-120 degree elbow and the PUMA's wrist keep its capsules apart in these samples)
        assert tally[FREE] > 20 and tally[GROUND] > 20, (name, tally.tolist())
        assert tally[SELF] > 5 or name in ("iiwa14", "puma560"), (name, tally.tolist())


def test_a_raised_base_lifts_the_arm_off_the_ground():
    # one link of 0.4 m pointing down from joint 2 at 0.3 m: below the floor, unless the base stands 0.5 m higher
    raw = {"name": "stand", "link_radius": 0.01, "length_rule": {"sampling": "scale"},
           "joints": [{"theta": [-3, 3], "theta_off": 0, "a": 0, "d": 0.3, "alpha": math.pi / 2},
                      {"theta": [-3, 3], "theta_off": 0, "a": 0.4, "d": 0, "alpha": 0}]}
    down = np.array([[0.0, -math.pi / 2]])  # link 2 along -z
    family = Family.from_dict(raw)
    table = family.dh_table(np.array([j.nominal_length for j in family.joints]))
    for backend in BACKENDS:
        assert make_checker(LinkGeometry.for_family(family, table), backend).check(down)[0] == GROUND
        raised = Family.from_dict({**raw, "base": {"xyz": [0, 0, 0.5]}})
        assert make_checker(LinkGeometry.for_family(raised, table), backend).check(down)[0] == FREE
        # upside down, hanging from a ceiling 1 m up: the arm is 0.3 + 0.4 m below it, and never hits the floor
        hanging = Family.from_dict({**raw, "base": {"xyz": [0, 0, 1.0], "rpy": [math.pi, 0, 0]}})
        assert make_checker(LinkGeometry.for_family(hanging, table), backend).check(down)[0] == FREE
        up = np.array([[0.0, math.pi / 2]])  # link 2 along +z of frame 0: down to 1 - 0.3 - 0.4 = 0.3 m
        assert make_checker(LinkGeometry.for_family(hanging, table), backend).check(up)[0] == FREE
        low = Family.from_dict({**raw, "base": {"xyz": [0, 0, 0.65], "rpy": [math.pi, 0, 0]}})
        assert make_checker(LinkGeometry.for_family(low, table), backend).check(up)[0] == GROUND


def test_always_colliding_pairs_are_left_out():
    from graphmatic_pl.data.generate import GenerationSpec, plan_configurations

    skipped = {}
    for name in ("dof3", "dof5", "dof6", "ur5", "iiwa14"):
        family = load_family(name)
        pairs = set()
        for plan in plan_configurations(GenerationSpec(family=family, samples_per_config=1)):
            geo = LinkGeometry.for_family(family, family.dh_table(np.array(plan.lengths)))
            pairs |= set(geo.skipped_pairs())
            assert len(geo.pairs) == len(LinkGeometry.from_table(geo.table, geo.radius).pairs) - sum(
                1 for s, t in LinkGeometry.from_table(geo.table, geo.radius).pairs.tolist()
                if (geo.segments[s][0], geo.segments[t][0]) in geo.skipped_pairs())
        skipped[name] = sorted(pairs)
    # the paper's families check every pair as before; the UR5's wrist links 4 and 6 are 9.5 cm apart through
    # link 5 (7.6 cm at scale 0.8) and 8 cm thick together; the iiwa's links meet at its spherical joints
    assert skipped == {"dof3": [], "dof5": [], "dof6": [], "ur5": [(4, 6)], "iiwa14": [(1, 3), (3, 5), (5, 7)]}
