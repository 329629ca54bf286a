"""Prismatic joints: the family file's ``travel``, the forward kinematics of every path against a closed form, the
Jacobian's sliding column, the refinement's two backends, limits that never wrap a slide, and URDF in and out."""

import math
from pathlib import Path

import numpy as np
import pytest
import pytorch_kinematics as pk
import torch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics import dh_chain, dh_frames
from graphmatic_pl.kinematics.dh import chain_frames, dh_matrices
from graphmatic_pl.kinematics.family import DHTable, Family
from graphmatic_pl.kinematics.jacobian import _kinematics_entrywise, _kinematics_matrices
from graphmatic_pl.kinematics.urdf import family_from_urdf, read_urdf, robot_frames, write_urdf

ROBOTS = Path(__file__).parent / "robots"
SCARA = Path(__file__).parents[2] / "examples" / "scara" / "scara.urdf"

#: A polar arm: joint 1 turns about z_0 (d_1 = 0.4, alpha_1 = 90 deg), joint 2 slides along z_1 by q_2 (d_2 = 0.1
#: is added to it), then a fixed reach a_2 = 0.05 along x_2.
POLAR = DHTable(a=[0.0, 0.05], d=[0.4, 0.1], alpha=[math.pi / 2, 0.0], theta_off=[0.0, 0.3],
                prismatic=[False, True])


def _polar_tip(theta1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """The polar arm's tip by hand: z_1 = (sin t1, -cos t1, 0), x_1 = (cos t1, sin t1, 0); frame 2 is frame 1 turned
    by theta_off_2 = 0.3 about z_1, moved by d_2 + q_2 along z_1 and by a_2 along its own x."""
    s, c = torch.sin(theta1), torch.cos(theta1)
    z1 = torch.stack([s, -c, torch.zeros_like(s)], -1)
    x1 = torch.stack([c, s, torch.zeros_like(s)], -1)
    y1 = torch.linalg.cross(z1, x1, dim=-1)
    x2 = math.cos(0.3) * x1 + math.sin(0.3) * y1
    base = torch.tensor([0.0, 0.0, 0.4], dtype=torch.float64)
    return base + (0.1 + q2)[:, None] * z1 + 0.05 * x2


def _joints():
    gen = torch.Generator().manual_seed(0)
    return torch.rand(64, 2, generator=gen, dtype=torch.float64) * torch.tensor([6.0, 0.5]) - torch.tensor([3.0, 0])


def test_every_forward_path_slides_as_the_closed_form():
    theta = _joints()
    expected = _polar_tip(theta[:, 0], theta[:, 1])
    assert (dh_frames(theta, POLAR)[:, -1, :3, 3] - expected).abs().max() < 1e-15
    assert (chain_frames(dh_chain(POLAR), theta)[:, -1, :3, 3] - expected).abs().max() < 1e-15  # pytorch_kinematics
    rows = {k: torch.as_tensor(getattr(POLAR, k)) for k in ("a", "d", "alpha", "theta_off")}
    product = dh_matrices(theta, **rows, prismatic=POLAR.prismatic)
    assert ((product[:, 0] @ product[:, 1])[:, :3, 3] - expected).abs().max() < 1e-15
    for path in (_kinematics_entrywise, _kinematics_matrices):
        position, rotation, _ = path(theta, **rows, prismatic=torch.as_tensor(POLAR.prismatic))
        assert (position - expected).abs().max() < 1e-15
        assert (rotation - dh_frames(theta, POLAR)[:, -1, :3, :3]).abs().max() < 1e-15
    # a revolute reading of the same rows would turn joint 2 instead: the flag is what the paths read
    assert (dh_frames(theta, DHTable(POLAR.a, POLAR.d, POLAR.alpha, POLAR.theta_off))[:, -1, :3, 3]
            - expected).abs().max() > 0.01


@pytest.mark.parametrize("path", [_kinematics_entrywise, _kinematics_matrices])
def test_the_sliding_column_of_the_jacobian_is_its_axis_and_no_turn(path):
    theta = _joints()[:8]
    rows = {k: torch.as_tensor(getattr(POLAR, k)) for k in ("a", "d", "alpha", "theta_off")}
    kinds = torch.as_tensor(POLAR.prismatic)
    _, _, jacobian = path(theta, **rows, prismatic=kinds)
    step = 1e-6
    for i in range(2):
        up, down = theta.clone(), theta.clone()
        up[:, i] += step
        down[:, i] -= step
        p_up, r_up, _ = path(up, **rows, prismatic=kinds)
        p_down, r_down, _ = path(down, **rows, prismatic=kinds)
        assert ((p_up - p_down) / (2 * step) - jacobian[:, :3, i]).abs().max() < 1e-8
    z1 = dh_frames(theta, POLAR)[:, 1, :3, 2]
    assert (jacobian[:, :3, 1] - z1).abs().max() < 1e-15 and jacobian[:, 3:, 1].abs().max() == 0


def _scara_family() -> Family:
    return family_from_urdf(SCARA, "base_link", "tool0")


def _scara_problem(count: int, noise: float, seed: int):
    """The SCARA's table and limits, ``count`` true joint vectors within the limits, their tip poses and starts
    ``noise`` (rad or m) from them."""
    from graphmatic_pl.ik.refine import JointLimits

    family = _scara_family()
    table, limits = family.nominal_table(), JointLimits.of_family(family)
    gen = torch.Generator().manual_seed(seed)
    truth = limits.sample(count, gen)
    target = dh_frames(truth, table)[:, -1]
    start = truth + noise * torch.randn(count, 4, generator=gen, dtype=torch.float64)
    return table, limits, truth, target, start


@pytest.mark.parametrize("backend", ["compiled", "torch"])
def test_refinement_solves_a_scara_within_its_travel(backend):
    from graphmatic_pl.ik.refine import refine

    table, limits, truth, target, start = _scara_problem(300, 0.2, seed=1)
    out = refine(start, target[:, :3, 3], target[:, :3, :3], table, limits, backend=backend, pos_tol=1e-9,
                 rot_tol=1e-9, max_iterations=60)
    assert out.converged.float().mean() > 0.95
    assert bool(((out.theta[:, 2] >= 0) & (out.theta[:, 2] <= 0.18)).all())  # the travel, clamped
    # the quill's value is the reach's height: every converged answer slides as the truth does
    assert (out.theta[out.converged, 2] - truth[out.converged, 2]).abs().max() < 1e-8


def test_the_two_refinement_backends_agree_on_a_slide():
    from graphmatic_pl.ik.refine import Refiner, refine

    table, limits, truth, target, start = _scara_problem(40, 0.3, seed=2)
    args = (start, target[:, :3, 3], target[:, :3, :3], table, limits)
    compiled, eager = refine(*args, backend="compiled"), refine(*args, backend="torch")
    assert (compiled.theta - eager.theta).abs().max() < 1e-12
    one = Refiner(table, limits)(start[0].numpy(), target[0, :3, 3].numpy(), target[0, :3, :3].numpy())
    assert np.abs(one.theta - compiled.theta[0].numpy()).max() < 1e-12


def test_a_long_travel_is_never_a_turn():
    from graphmatic_pl.ik.refine import JointLimits

    family = Family.from_dict({"name": "rail", "length_rule": {"sampling": "scale"}, "joints": [
        {"type": "prismatic", "travel": [0, 7.0], "theta_off": 0, "a": 0, "d": 0, "alpha": -90},
        {"theta": [-360, 360], "theta_off": 0, "a": 0.4, "d": 0, "alpha": 0}], "units": {"angle": "deg"}})
    limits = JointLimits.of_family(family)
    assert limits.full_turn().tolist() == [False, True] and limits.periodic.tolist() == [False, False]
    theta = torch.tensor([[6.5, 0.1]], dtype=torch.float64)
    # the slide stays where it is; the multi-turn joint moves to the copy nearest the current joints
    assert limits.nearest_turn(theta, torch.tensor([[0.2, -6.0]])).tolist() == [[6.5, 0.1 - 2 * math.pi]]


def test_family_file_travel_and_its_refusals():
    row = {"type": "prismatic", "travel": [0, 20], "theta_off": 0, "a": 0, "d": 5, "alpha": 0}
    base = {"name": "p", "units": {"length": "cm", "angle": "deg"}, "length_rule": {"sampling": "scale"}}
    family = Family.from_dict({**base, "joints": [row]})
    assert family.joints[0].theta_range == (0.0, 0.2) and family.joints[0].prismatic
    assert family.nominal_table().prismatic.tolist() == [True]
    assert Family.from_dict(family.to_dict()).digest() == family.digest()
    turning = Family.from_dict({**base, "joints": [{**{k: v for k, v in row.items() if k not in ("type", "travel")},
                                                     "theta": [0, 20]}]})
    assert turning.digest() != family.digest()  # a slide changes every sample: its type is in the digest
    for bad, message in (({**row, "theta": [0, 1]}, "no theta for a prismatic joint"),
                         ({k: v for k, v in row.items() if k != "travel"}, "travel"),
                         ({**row, "travel": [3, 3]}, "max > min"),
                         ({**{k: v for k, v in row.items() if k != "type"}, "theta": [0, 9]}, "travel only on")):
        with pytest.raises(UserInputError, match=message):
            Family.from_dict({**base, "joints": [bad]})
    with pytest.raises(UserInputError, match="revolute joints in a modified"):
        Family.from_dict({**base, "convention": "modified", "joints": [row]})


def test_a_scara_round_trips_through_the_urdf_within_1e_9(tmp_path):
    family = _scara_family()  # raises unless its FK matches the URDF walk within 1e-9 on 1,000 samples
    assert [j.joint_type for j in family.joints] == ["revolute", "revolute", "prismatic", "revolute"]
    assert family.joints[2].theta_range == (0.0, 0.18) and family.joints[2].name == "quill_joint"
    path = write_urdf(family, family.nominal_table(), tmp_path / "scara.urdf", "scara")
    exported = read_urdf(path)
    quill = next(j for j in exported.joints if j.name == "quill_joint")
    assert (quill.type, quill.lower, quill.upper, quill.effort) == ("prismatic", 0.0, 0.18, 200.0)
    again = family_from_urdf(path, "base_link", "tool0")
    gen = torch.Generator().manual_seed(4)
    from graphmatic_pl.ik.refine import JointLimits

    q = JointLimits.of_family(family).sample(500, gen)
    walk = read_urdf(SCARA).chain("base_link", "tool0").forward(q)
    for fam in (family, again):
        assert (robot_frames(fam, fam.nominal_table(), q)[:, -1] - walk).abs().max() < 1e-9
    # pytorch_kinematics' own URDF parser reads the export's slide the same way (float32 origins: 1e-6)
    chain = pk.build_serial_chain_from_urdf(path.read_text(), "tool0", "base_link").to(dtype=torch.float64)
    assert (chain.forward_kinematics(q).get_matrix() - walk).abs().max() < 1e-6


def test_a_ur5_with_its_sliding_finger_is_one_chain():
    family = family_from_urdf(ROBOTS / "ur5_ros.urdf", "base_link", "finger_left")
    assert family.dof == 7 and family.joints[-1].prismatic and family.joints[-1].theta_range == (0.0, 0.04)


def test_the_analytic_path_refuses_a_slide_by_name():
    from graphmatic_pl.ik.analytic import why_not

    reason = why_not(_scara_family().nominal_table())
    assert reason is not None and "prismatic" in reason


def test_a_slides_capsule_follows_its_travel():
    from graphmatic_pl.data.collision import LinkGeometry

    geometry = LinkGeometry.from_table(POLAR, 0.02)
    assert (2, "d") in geometry.segments  # kept although it could be of zero length
    theta = torch.tensor([[0.0, 0.25]], dtype=torch.float64)
    ends = geometry.endpoints(theta)[0]
    k = geometry.segments.index((2, "d"))
    # O_1 = (0, 0, 0.4); z_1 = (0, -1, 0) at theta_1 = 0: the carriage at d_2 + q_2 = 0.35 along it
    assert torch.allclose(ends[k], torch.tensor([[0.0, 0.0, 0.4], [0.0, -0.35, 0.4]], dtype=torch.float64))


def _lift() -> Family:
    """A turning arm of 0.3 m, then a slide straight up its base axis (d_2 = 0.2 plus q_2 in [-0.5, 0.5]) carrying a
    sphere of 5 cm at its origin: the sphere is below the ground where 0.2 + q_2 < 0.05."""
    return Family.from_dict({"name": "lift", "length_rule": {"sampling": "scale"}, "joints": [
        {"theta": [-3.14159, 3.14159], "theta_off": 0, "a": 0.3, "d": 0, "alpha": 0},
        {"type": "prismatic", "travel": [-0.5, 0.5], "theta_off": 0, "a": 0, "d": 0.2, "alpha": 0}],
        "collision": [{"body": 2, "shape": "sphere", "radius": 0.05, "xyz": [0, 0, 0], "rpy": [0, 0, 0]}]})


@pytest.mark.parametrize("backend", ["vectorized", "fcl"])
def test_a_shape_on_a_slide_rides_it_into_the_ground(backend):
    import pyarrow as pa

    from graphmatic_pl.data.collision import GROUND, LinkGeometry, make_checker
    from graphmatic_pl.ik.table import check_collisions

    family = _lift()
    travel = np.array([-0.4, -0.16, -0.14, 0.3])
    theta = np.stack([np.full(4, 0.7), travel], 1)
    expected = ["ground", "ground", "free", "free"]  # by hand: 0.2 + q against the radius 0.05
    checker = make_checker(LinkGeometry.for_family(family, family.nominal_table()), backend)
    assert (checker.check(torch.from_numpy(theta)) == GROUND).tolist() == [e == "ground" for e in expected]
    nominal = family.nominal_table()
    columns = {f"{k}_{i + 1}": np.full(4, getattr(nominal, k)[i]) for i in range(2) for k in ("a", "d", "alpha",
                                                                                               "theta_off")}
    columns.update(theta_1=theta[:, 0], theta_2=theta[:, 1])
    flagged, _ = check_collisions(pa.table(columns), family, 2)  # solve --check-collision's rows
    assert flagged.column("collision").to_pylist() == expected


def test_the_symbolic_paths_refuse_a_slide():
    from graphmatic_pl.symbolic.exact import symbolic_fk

    with pytest.raises(UserInputError, match="joint 3 slides"):
        symbolic_fk(_scara_family())


def test_the_analytic_entry_points_refuse_a_slide_named_by_rows_or_limits():
    from graphmatic_pl.ik.analytic import AVAILABLE, AnalyticIK, solve_analytic
    from graphmatic_pl.ik.refine import JointLimits
    from graphmatic_pl.kinematics import load_family

    if not AVAILABLE:
        pytest.skip("EAIK not installed")
    ur5 = load_family("ur5").nominal_table()
    sliding = DHTable(ur5.a, ur5.d, ur5.alpha, ur5.theta_off, prismatic=[False] * 5 + [True])
    limits = JointLimits.of_family(load_family("ur5"))
    pose = dh_frames(torch.tensor([[0.3, -0.5, 0.7, 0.2, 0.4, 0.05]], dtype=torch.float64), sliding)[:, -1]
    with pytest.raises(ValueError, match="prismatic joint"):  # EAIK would answer as if joint 6 turned
        solve_analytic(pose[:, :3, 3], pose[:, :3, :3], sliding, limits)
    held = JointLimits(limits.lower, limits.upper, limits.periodic, torch.tensor([0, 0, 0, 0, 0, 1]))
    assert held.prismatic.dtype == torch.bool  # an integer mask is taken as flags
    rows = {k: getattr(ur5, k) for k in ("a", "d", "alpha", "theta_off")}
    for call in (lambda: solve_analytic(pose[:, :3, 3], pose[:, :3, :3], rows, held),
                 lambda: AnalyticIK(rows, held), lambda: AnalyticIK(sliding, limits)):
        with pytest.raises(ValueError, match="prismatic joint"):
            call()


def test_a_slide_at_zero_length_is_still_checked():
    from graphmatic_pl.data.collision import LinkGeometry, segment_distance_sq_components

    # the SCARA in D-H capsules: the quill's segment along its axis has d_3 + q_3 = 0 at the top of its travel
    family = family_from_urdf(SCARA, "base_link", "tool0", collision="capsules", link_radius=0.07)
    geometry = LinkGeometry.from_table(family.nominal_table(), family.link_radii)
    start, end = geometry.endpoint_components(torch.tensor([[0.0, 2.61, 0.0, 0.0], [0.0, 2.61, 1e-9, 0.0]],
                                                           dtype=torch.float64))
    i, j = geometry.segments.index((1, "a")), geometry.segments.index((3, "d"))
    distance = segment_distance_sq_components([c[i] for c in start], [c[i] for c in end], [c[j] for c in start],
                                              [c[j] for c in end], geometry.has_points)
    assert torch.isfinite(distance).all() and distance[0] == pytest.approx(float(distance[1]), abs=1e-12)


def test_the_plot_draws_a_slide_as_a_slide(tmp_path, monkeypatch):
    import pyarrow as pa

    from graphmatic_pl.ik import plot

    family = _scara_family()
    nominal = family.nominal_table()
    seen = []
    monkeypatch.setattr(plot, "joint_origins", lambda theta, table, fam=None: seen.append(table) or
                        np.zeros((len(theta), 5, 3)))
    targets = pa.table({**{f"{k}_{i + 1}": [float(getattr(nominal, k)[i])] for i in range(4)
                           for k in ("a", "d", "alpha", "theta_off")}, "x": [0.5], "y": [0.0], "z": [0.2]})
    solutions = pa.table({"target": [0], "converged": [True], **{f"theta_{i}": [0.1] for i in range(1, 5)}})
    plot.plot_solutions(solutions, targets, 4, 0, tmp_path / "p.png", family=family)
    assert seen[0].prismatic.tolist() == [False, False, True, False] and (tmp_path / "p.png").is_file()


def test_solve_and_its_table_take_the_familys_slides_where_the_rows_do_not_name_them():
    import pyarrow as pa

    from graphmatic_pl.ik.analytic import AVAILABLE
    from graphmatic_pl.ik.solver import solve
    from graphmatic_pl.ik.table import table_method

    if not AVAILABLE:
        pytest.skip("EAIK not installed")
    family = _scara_family()
    nominal = family.nominal_table()
    rows = {k: getattr(nominal, k) for k in ("a", "d", "alpha", "theta_off")}  # a table file's columns: no types
    pose = torch.eye(4, dtype=torch.float64)[None]
    with pytest.raises(ValueError, match="prismatic joint"):
        solve(None, pose, rows, method="analytic", family=family)
    table = pa.table({f"{k}_{i + 1}": [float(v[i])] for k, v in rows.items() for i in range(4)})
    method, why = table_method("auto", table, 4, family=family)
    assert method == "learned" and "prismatic joint" in why
