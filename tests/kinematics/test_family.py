"""Family files (the paper's Tables III-V) and the link-length rule."""

import math

import numpy as np
import pytest

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics import Family, bundled_families, load_family

DEG = math.pi / 180


def test_bundled_families_are_the_papers_tables():
    assert {"dof3", "dof5", "dof6"} <= set(bundled_families())
    dof6 = load_family("dof6")
    assert dof6.dof == 6 and dof6.link_radius == pytest.approx(0.02)
    expected = [  # theta_off (deg), a (m), d (m), alpha (deg), length  -- Table V
        (0, (0, 0), (0.40, 0.60), 90, "d"),
        (90, (0.24, 0.36), (0, 0), 0, "a"),
        (-90, (0.15, 0.20), (0, 0), -90, "a"),
        (0, (0, 0), (0.09, 0.13), 90, "d"),
        (0, (0.05, 0.08), (0, 0), -90, "a"),
        (0, (0, 0), (0.05, 0.05), 0, "d"),
    ]
    for joint, (off, a, d, alpha, length) in zip(dof6.joints, expected):
        assert joint.theta_range == pytest.approx((0, 2 * math.pi))
        assert joint.is_periodic
        assert joint.theta_off == pytest.approx(off * DEG)
        assert joint.a == pytest.approx(a) and joint.d == pytest.approx(d)
        assert joint.alpha == pytest.approx(alpha * DEG) and joint.length == length
    assert [j.theta_off for j in load_family("dof5").joints] == pytest.approx([0, 90 * DEG, 0, -90 * DEG, 0])
    assert [j.length_range for j in load_family("dof3").joints] == [
        pytest.approx((0.40, 0.60)), pytest.approx((0.24, 0.36)), pytest.approx((0.15, 0.20))]


def _draws(name: str, sampling: str, count: int = 2000, seed: int = 0) -> np.ndarray:
    fam = load_family(name).with_length_sampling(sampling)
    rng = np.random.default_rng(seed)
    return np.stack([fam.sample_link_lengths(rng) for _ in range(count)])


# Table ranges of U_1..U_n in metres, written from the paper's Tables III-V (not read from the package).
TABLE_RANGES = {
    "dof3": [(0.40, 0.60), (0.24, 0.36), (0.15, 0.20)],
    "dof5": [(0.40, 0.60), (0.24, 0.36), (0.15, 0.20), (0.09, 0.13), (0.05, 0.08)],
    "dof6": [(0.40, 0.60), (0.24, 0.36), (0.15, 0.20), (0.09, 0.13), (0.05, 0.08), (0.05, 0.05)],
}


def test_bundled_families_read_the_rule_as_written():
    for name in ("dof3", "dof5", "dof6"):  # the paper's; the bundled robots read the scale sampling
        assert load_family(name).length_sampling == "rule"


@pytest.mark.parametrize("name", ["dof3", "dof5", "dof6"])
def test_rule_as_written_only_floors(name):
    u = _draws(name, "rule")
    ranges = TABLE_RANGES[name]
    assert ((u[:, 0] >= 0.40) & (u[:, 0] <= 0.60)).all()
    fixed = [i for i, (lo, hi) in enumerate(ranges) if lo == hi]
    for i in fixed:
        assert (u[:, i] == ranges[i][0]).all()  # d_6 = 5 cm stays fixed
    for i in range(1, len(ranges)):
        if i in fixed:
            continue
        ratio = u[:, i] / u[:, i - 1]
        floored = np.isclose(u[:, i], 0.05, rtol=0, atol=1e-15)
        # 0.75 U_i +- 0.15 U_i: the ratio lies in [0.6, 0.9] unless the 5 cm floor lifted it.
        assert ((ratio >= 0.6 - 1e-12) & (ratio <= 0.9 + 1e-12) | floored).all()
        assert (u[:, i] >= 0.05 - 1e-15).all()
        assert ratio[~floored].max() > 0.89 and ratio[~floored].min() < 0.61
    # Not clipped: U_3 of every bundled family leaves its 15-20 cm table range in most draws.
    assert (u[:, 2] > 0.20).mean() > 0.5


@pytest.mark.parametrize("name", ["dof3", "dof6"])
def test_clipped_reading_stays_in_the_tables_and_piles_up_at_the_maximum(name):
    u = _draws(name, "clipped")
    for i, (lo, hi) in enumerate(TABLE_RANGES[name]):
        assert ((u[:, i] >= lo - 1e-15) & (u[:, i] <= hi + 1e-15)).all()
    # U_2 = min(max(U_1 u, 0.24), 0.36) is at its maximum when U_1 u >= 0.36 (u ~ U(0.6, 0.9)). By hand:
    # P = E[(0.9 - 0.36 / U_1) / 0.3] over U_1 ~ U(0.4, 0.6) = 3 - 1.2 / 0.2 ln(1.5) = 0.5672.
    assert np.isclose(u[:, 1], 0.36).mean() == pytest.approx(0.562, abs=0.03)
    # U_3 >= 0.6 x 0.24 = 0.144 and reaches its 0.20 maximum unless U_2 u < 0.2: nearly always.
    assert np.isclose(u[:, 2], 0.20).mean() > 0.9


def test_uniform_reading_is_independent_and_uniform_in_the_tables():
    u = _draws("dof5", "uniform", count=4000)
    for i, (lo, hi) in enumerate(TABLE_RANGES["dof5"]):
        assert ((u[:, i] >= lo) & (u[:, i] <= hi)).all()
        assert u[:, i].mean() == pytest.approx((lo + hi) / 2, abs=0.02 * (hi - lo) + 1e-4)
    correlation = np.corrcoef(u.T)
    assert np.abs(correlation[np.triu_indices(5, 1)]).max() < 0.06  # the rule makes neighbours correlate
    rule = np.corrcoef(_draws("dof5", "rule", count=4000).T)
    assert rule[0, 1] > 0.5


def test_length_sampling_in_a_family_file(tmp_path):
    path = tmp_path / "arm.yaml"
    row = "  - {theta: [0, 360], theta_off: 0, a: [10, 20], d: 0, alpha: 0, length: a}\n"
    path.write_text("units: {length: cm, angle: deg}\nlength_rule: {sampling: uniform}\njoints:\n" + row * 2)
    fam = load_family(str(path))
    assert fam.length_sampling == "uniform"
    assert fam.with_length_sampling("clipped").length_sampling == "clipped"
    assert fam.with_length_sampling(None) is fam
    assert fam.digest() != fam.with_length_sampling("rule").digest()
    path.write_text("units: {length: cm, angle: deg}\njoints:\n" + row * 2)
    assert load_family(str(path)).length_sampling == "rule"  # the default reading


def _wide_family(u1_range):
    joint = {"theta": [0, 360], "theta_off": 0, "d": 0, "alpha": 0, "length": "a"}
    rows = [dict(joint, a=list(u1_range))] + [dict(joint, a=[0.0001, 10.0]) for _ in range(3)]
    return Family.from_dict({"name": "wide", "units": {"length": "m", "angle": "deg"}, "joints": rows})


def test_link_length_ratio_without_clipping():
    fam = _wide_family([0.4, 0.6])
    rng = np.random.default_rng(1)
    ratios = []
    for _ in range(2000):
        u = fam.sample_link_lengths(rng)
        for i in range(1, 4):
            if u[i] > 0.05:
                ratios.append(u[i] / u[i - 1])
            else:
                assert u[i] == pytest.approx(0.05) and 0.6 * u[i - 1] <= 0.05 + 1e-12
    ratios = np.array(ratios)
    assert ratios.min() >= 0.6 and ratios.max() <= 0.9
    # uniform u in [0.6, 0.9]: mean 0.75 (the paper's 0.75 U_i +- 0.15 U_i)
    assert ratios.mean() == pytest.approx(0.75, abs=0.01)


def test_five_centimetre_floor():
    fam = _wide_family([0.06, 0.06])
    u = fam.sample_link_lengths(np.random.default_rng(2))
    # 0.06 * [0.6, 0.9] < 0.055: every later link is floored to 5 cm.
    np.testing.assert_allclose(u, [0.06, 0.05, 0.05, 0.05])


def test_same_seed_same_lengths():
    fam = load_family("dof6")
    a = [fam.sample_link_lengths(np.random.default_rng(7)) for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])


def test_user_family_file(tmp_path):
    path = tmp_path / "arm.yaml"
    path.write_text("units: {length: mm, angle: deg}\nlink_radius: 10\njoints:\n"
                    "  - {theta: [-90, 90], theta_off: 0, a: 0, d: [100, 200], alpha: 90, length: d}\n"
                    "  - {theta: [0, 360], theta_off: 0, a: [50, 80], d: 20, alpha: 0, length: a}\n")
    fam = load_family(str(path))
    assert fam.name == "arm" and fam.dof == 2 and fam.link_radius == pytest.approx(0.01)
    assert not fam.joints[0].is_periodic and fam.joints[1].is_periodic
    assert fam.joints[1].d == pytest.approx((0.02, 0.02))
    assert fam.joints[0].theta_range == pytest.approx((-math.pi / 2, math.pi / 2))


BAD_FAMILIES = {
    "not YAML": ("joints: [a, b\n", "not valid YAML"),
    "not a mapping": ("- 1\n- 2\n", "top level"),
    "unknown key": ("joints: []\ncolour: red\n", "top level"),
    "no joints": ("name: x\njoints: []\n", "joints"),
    "missing key": ("joints:\n  - {theta: [0, 360], a: 0, d: 1, alpha: 0, length: d}\n", "joints[0]"),
    "zero length": ("joints:\n  - {theta: [0, 360], theta_off: 0, a: 0, d: 0, alpha: 0, length: d}\n", "> 0"),
    "negative length": ("joints:\n  - {theta: [0, 360], theta_off: 0, a: [-2, 3], d: 0, alpha: 0, length: a}\n",
                        "> 0"),
    "min above max": ("joints:\n  - {theta: [0, 360], theta_off: 0, a: [3, 2], d: 0, alpha: 0, length: a}\n",
                      "min <= max"),
    "range on the other": ("joints:\n  - {theta: [0, 360], theta_off: 0, a: [1, 2], d: [1, 2], alpha: 0, length: a}\n",
                           "joints[0].d"),
    "bad length name": ("joints:\n  - {theta: [0, 360], theta_off: 0, a: 1, d: 0, alpha: 0, length: b}\n",
                        "'a' or 'd'"),
    "too wide": ("units: {angle: deg}\njoints:\n  - {theta: [0, 1500], theta_off: 0, a: 1, d: 0, alpha: 0, "
                 "length: a}\n",
                 "4 full turns"),
    "text number": ("joints:\n  - {theta: [0, 360], theta_off: zero, a: 1, d: 0, alpha: 0, length: a}\n", "theta_off"),
    "bad unit": ("units: {length: inch}\njoints: []\n", "units.length"),
    "bad sampling": ("units: {angle: deg}\nlength_rule: {sampling: table}\njoints:\n  - {theta: [0, 360], "
                     "theta_off: 0, a: 1, d: 0, alpha: 0, length: a}\n", "length_rule.sampling"),
}


@pytest.mark.parametrize("case", sorted(BAD_FAMILIES))
def test_bad_family_files_are_named(tmp_path, case):
    text, fragment = BAD_FAMILIES[case]
    if text.startswith("joints:\n"):
        text = "units: {angle: deg}\n" + text
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(UserInputError) as info:
        load_family(str(path))
    message = str(info.value)
    assert str(path) in message and fragment in message and "\n" not in message


def test_unknown_family_name():
    with pytest.raises(UserInputError, match="unknown family 'dof7'.*dof3, dof5, dof6"):
        load_family("dof7")
    with pytest.raises(UserInputError, match="does not exist"):
        load_family("no/such/file.yaml")
