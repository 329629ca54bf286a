"""Batched damped least squares: convergence checked by poses worked out in closed form, the unreachable and
limited cases, and that a closer start needs fewer steps."""

import math

import numpy as np
import pytest
import torch

from graphmatic_pl.ik import JointLimits, refine
from graphmatic_pl.kinematics import load_family
from tests.closed_form import dof3_pose, elementary_product, rodrigues, rotation_angle_deg

FIELDS = ("a", "d", "alpha", "theta_off")


def arm(family: str, seed: int = 0):
    fam = load_family(family)
    table = fam.dh_table(fam.sample_link_lengths(np.random.default_rng(seed)))
    return fam, table, {k: torch.tensor(getattr(table, k)) for k in FIELDS}


def closed_form_targets(table, theta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Target poses of the 3-DOF arm by its closed form (not the package's kinematics)."""
    p, r = dof3_pose(theta.numpy(), table.d[0], table.a[1], table.a[2])
    return torch.tensor(p), torch.tensor(r)


def product_targets(table, theta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Target poses as products of elementary transforms, one sample at a time."""
    t = np.stack([elementary_product(th, table.a, table.d, table.alpha, table.theta_off) for th in theta.numpy()])
    return torch.tensor(t[:, :3, 3]), torch.tensor(t[:, :3, :3])


def perturbed(theta: torch.Tensor, degrees: float, seed: int) -> torch.Tensor:
    noise = torch.rand(theta.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(seed)) * 2 - 1
    return theta + noise * math.radians(degrees)


def angles(size: int, dof: int, seed: int) -> torch.Tensor:
    return torch.rand(size, dof, dtype=torch.float64, generator=torch.Generator().manual_seed(seed)) * 2 * math.pi


def test_converges_on_reachable_targets_checked_in_closed_form():
    fam, table, dh = arm("dof3")
    truth = angles(400, 3, seed=1)
    position, rotation = closed_form_targets(table, truth)
    sol = refine(perturbed(truth, 10, seed=2), position, rotation, dh, JointLimits.of_family(fam))
    assert sol.converged.all()
    p, r = closed_form_targets(table, sol.theta)
    pos_err = (p - position).norm(dim=-1)
    rot_err = np.radians(rotation_angle_deg(r.numpy(), rotation.numpy()))
    assert pos_err.max() <= 1e-3 and rot_err.max() <= 1e-2
    # the errors it reports are those of its angles
    np.testing.assert_allclose(sol.pos_err.numpy(), pos_err.numpy(), atol=1e-12)
    np.testing.assert_allclose(sol.rot_err.numpy(), rot_err, atol=1e-7)
    assert (sol.iterations >= 1).all() and (sol.iterations < 30).all()


def test_converges_on_6dof_targets_to_tight_tolerances():
    fam, table, dh = arm("dof6", seed=3)
    truth = angles(200, 6, seed=4)
    position, rotation = product_targets(table, truth)
    sol = refine(perturbed(truth, 10, seed=5), position, rotation, dh, JointLimits.of_family(fam),
                 pos_tol=1e-6, rot_tol=1e-6)
    assert sol.converged.all()
    p, r = product_targets(table, sol.theta)
    assert (p - position).norm(dim=-1).max() <= 1e-6
    assert np.radians(rotation_angle_deg(r.numpy(), rotation.numpy())).max() <= 2e-6  # arccos of the trace


def test_a_closer_start_converges_in_fewer_steps():
    fam, table, dh = arm("dof6", seed=6)
    truth = angles(300, 6, seed=7)
    position, rotation = product_targets(table, truth)
    limits = JointLimits.of_family(fam)
    steps = {}
    for degrees in (1, 5, 20):
        sol = refine(perturbed(truth, degrees, seed=8), position, rotation, dh, limits)
        steps[degrees] = sol.iterations.double().mean().item()
        assert sol.converged.double().mean() >= 0.9, degrees
    assert steps[1] < steps[5] < steps[20], steps


def test_a_start_within_the_tolerances_takes_no_step():
    fam, table, dh = arm("dof3")
    truth = angles(5, 3, seed=9)
    position, rotation = closed_form_targets(table, truth)
    sol = refine(truth, position, rotation, dh, JointLimits.of_family(fam))
    assert sol.converged.all() and (sol.iterations == 0).all()
    torch.testing.assert_close(sol.theta, truth, atol=1e-12, rtol=0)


def test_unreachable_targets_end_unconverged_with_finite_errors_and_the_closest_angles():
    fam, table, dh = arm("dof3")
    reach = table.a[1] + table.a[2]
    truth = angles(6, 3, seed=10)
    position, rotation = closed_form_targets(table, truth)
    far = position * (3.0 * (reach + table.d[0]) / position.norm(dim=-1, keepdim=True))  # beyond any reach
    sol = refine(perturbed(truth, 10, seed=11), far, rotation, dh, JointLimits.of_family(fam), max_iterations=50)
    assert not sol.converged.any()
    for value in (sol.theta, sol.pos_err, sol.rot_err):
        assert torch.isfinite(value).all()
    assert (sol.iterations <= 50).all()
    # no pose is closer than the distance from the target to the sphere of reach around the shoulder
    shoulder = torch.tensor([0.0, 0.0, table.d[0]], dtype=torch.float64)
    bound = (far - shoulder).norm(dim=-1) - reach
    assert (sol.pos_err >= bound - 1e-9).all()
    # and it ends closer than where it started (a step is taken only if it lowers the error)
    start = refine(perturbed(truth, 10, seed=11), far, rotation, dh, JointLimits.of_family(fam), max_iterations=0)
    assert (sol.pos_err <= start.pos_err).all()


def test_periodic_joints_are_wrapped_and_bounded_joints_clamped():
    fam, table, dh = arm("dof3")
    truth = angles(50, 3, seed=12)
    position, rotation = closed_form_targets(table, truth)
    periodic = refine(perturbed(truth, 10, seed=13) + 4 * math.pi, position, rotation, dh,
                      JointLimits.of_family(fam))
    assert periodic.converged.all() and ((periodic.theta >= 0) & (periodic.theta < 2 * math.pi)).all()
    # joints 2 and 3 bounded: wide bounds change nothing, a bound that excludes the solution holds
    lower = torch.tensor([0.0, -10.0, -10.0], dtype=torch.float64)
    bounded = torch.tensor([True, False, False])
    wide = JointLimits(lower, torch.tensor([2 * math.pi, 10.0, 10.0], dtype=torch.float64), bounded)
    start = perturbed(truth, 10, seed=14)
    assert refine(start, position, rotation, dh, wide).converged.all()
    tight = JointLimits(lower, torch.tensor([2 * math.pi, 10.0, -9.0], dtype=torch.float64), bounded)
    sol = refine(start, position, rotation, dh, tight, max_iterations=10)
    assert (sol.theta[:, 2] <= -9.0).all() and (sol.theta[:, 1] >= -10.0).all() and (sol.theta[:, 1] <= 10.0).all()


def test_one_arm_per_row_equals_one_arm_for_all():
    fam, table, dh = arm("dof6", seed=15)
    truth = angles(20, 6, seed=16)
    position, rotation = product_targets(table, truth)
    start = perturbed(truth, 10, seed=17)
    shared = refine(start, position, rotation, dh, JointLimits.of_family(fam))
    per_row = refine(start, position, rotation, {k: v.expand(20, 6) for k, v in dh.items()},
                     JointLimits.of_family(fam))
    torch.testing.assert_close(shared.theta, per_row.theta, atol=1e-12, rtol=0)
    assert torch.equal(shared.iterations, per_row.iterations)


def test_each_target_on_its_own_arm():
    fam = load_family("dof3")
    rng = np.random.default_rng(18)
    rows = [fam.dh_table(fam.sample_link_lengths(rng)) for _ in range(30)]
    dh = {k: torch.tensor(np.stack([getattr(t, k) for t in rows])) for k in FIELDS}
    truth = angles(30, 3, seed=19)
    targets = [closed_form_targets(t, truth[k:k + 1]) for k, t in enumerate(rows)]
    position, rotation = torch.cat([p for p, _ in targets]), torch.cat([r for _, r in targets])
    sol = refine(perturbed(truth, 10, seed=20), position, rotation, dh, JointLimits.of_family(fam))
    assert sol.converged.all()
    for k, t in enumerate(rows):
        p, _ = closed_form_targets(t, sol.theta[k:k + 1])
        assert (p - position[k]).norm() <= 1e-3


def test_bad_arguments():
    fam, table, dh = arm("dof3")
    theta = torch.zeros(2, 3, dtype=torch.float64)
    position, rotation = torch.zeros(2, 3), torch.eye(3).expand(2, 3, 3)
    with pytest.raises(ValueError, match=r"dh.a of shape \(4,\)"):
        refine(theta, position, rotation, {**dh, "a": torch.zeros(4)})
    with pytest.raises(ValueError, match="expected \\(B, n\\)"):
        refine(theta[0], position, rotation, dh)
    with pytest.raises(ValueError, match="pos_tol 0.0: expected a tolerance > 0"):
        refine(theta, position, rotation, dh, pos_tol=0.0)


def test_a_stalled_target_leaves_the_batch_before_the_iterations_run_out():
    fam, table, dh = arm("dof3")
    truth = angles(6, 3, seed=10)
    position, rotation = closed_form_targets(table, truth)
    far = position * (3.0 * (table.a[1] + table.a[2] + table.d[0]) / position.norm(dim=-1, keepdim=True))
    sol = refine(perturbed(truth, 10, seed=11), far, rotation, dh, JointLimits.of_family(fam), max_iterations=400)
    assert not sol.converged.any() and (sol.iterations < 200).all(), sol.iterations


def test_converged_means_the_reported_errors_are_within_the_tolerances():
    fam, table, dh = arm("dof6", seed=21)
    truth = angles(3000, 6, seed=22)
    position, rotation = product_targets(table, truth)
    sol = refine(perturbed(truth, 40, seed=23), position, rotation, dh, JointLimits.of_family(fam),
                 max_iterations=15, pos_tol=1e-2, rot_tol=5e-2)
    within = (sol.pos_err <= 1e-2) & (sol.rot_err <= 5e-2)
    assert torch.equal(sol.converged, within)


def test_the_damping_is_relative_to_the_diagonal():
    # one revolute joint, a 0.5 m link: the Gauss-Newton step is ~phi; Marquardt's damping lambda = 1 halves it
    dh = {"a": torch.tensor([0.5]), "d": torch.tensor([0.0]), "alpha": torch.tensor([0.0]),
          "theta_off": torch.tensor([0.0])}
    phi = 0.01
    position = torch.tensor([[0.5 * math.cos(phi), 0.5 * math.sin(phi), 0.0]], dtype=torch.float64)
    rotation = rodrigues(torch.tensor([[0.0, 0.0, phi]], dtype=torch.float64))
    sol = refine(torch.zeros(1, 1, dtype=torch.float64), position, rotation, dh, max_iterations=1, damping=1.0)
    assert sol.iterations.item() == 1
    assert sol.theta.item() == pytest.approx(phi / 2, rel=1e-3)


def test_periodic_joints_wrap_into_a_range_that_does_not_start_at_zero():
    lower = torch.full((3,), -math.pi, dtype=torch.float64)
    limits = JointLimits(lower, -lower, torch.tensor([True, True, True]))
    theta = torch.tensor([[3.5, -3.5, 10.0]], dtype=torch.float64)
    expected = torch.tensor([[3.5 - 2 * math.pi, -3.5 + 2 * math.pi, 10.0 - 4 * math.pi]], dtype=torch.float64)
    torch.testing.assert_close(limits.project(theta), expected, atol=1e-12, rtol=0)


def test_a_target_at_a_stationary_point_leaves_by_the_damping_limit():
    # one joint, target behind the base with the current orientation: J^T e = 0, every step is exactly zero and
    # changes nothing; a step that does not lower the cost is rejected, so the damping grows past MAX_DAMPING
    dh = {"a": torch.tensor([0.5]), "d": torch.tensor([0.0]), "alpha": torch.tensor([0.0]),
          "theta_off": torch.tensor([0.0])}
    sol = refine(torch.zeros(1, 1, dtype=torch.float64), torch.tensor([[-0.5, 0.0, 0.0]], dtype=torch.float64),
                 torch.eye(3, dtype=torch.float64)[None], dh, max_iterations=30)
    assert not sol.converged.item() and sol.iterations.item() == 12  # 1e-3 * 10**12 > 1e8


@pytest.mark.parametrize("backend", ["compiled", "torch"])
def test_a_table_and_its_fields_refine_alike_and_a_table_of_other_joints_is_refused(backend):
    # the single-target path takes a DHTable's cached rows (DHTable.kernel_rows) and no copy of its fields
    fam, table, dh = arm("dof6", seed=2)
    limits = JointLimits.of_family(fam)
    theta = angles(5, 6, seed=4)
    position, rotation = product_targets(table, theta)
    start = perturbed(theta, 15, seed=5)
    by_table = refine(start, position, rotation, table, limits, backend=backend)
    by_fields = refine(start, position, rotation, dh, limits, backend=backend)
    assert torch.equal(by_table.theta, by_fields.theta) and torch.equal(by_table.converged, by_fields.converged)
    assert table.kernel_rows is table.kernel_rows and table.kernel_rows[0].shape == (1, 6)
    _, small, _ = arm("dof3")
    with pytest.raises(ValueError, match="a table of 3 joints for angles of 6"):
        refine(start, position, rotation, small, limits, backend=backend)


def test_repeated_tolerances_are_the_same_and_stay_unchanged():
    from graphmatic_pl.ik.refine import tolerances

    first, _ = tolerances(1e-3, 1e-2)
    again, _ = tolerances(1e-3, 1e-2)
    assert again is first and first.tolist() == [1e-3] * 3 + [1e-2] * 3
    with pytest.raises(ValueError):  # shared between calls: read-only
        first[0] = 5.0
    assert tolerances(2e-3, 1e-2)[0].tolist() == [2e-3] * 3 + [1e-2] * 3
    with pytest.raises(ValueError, match="an infinite tolerance"):
        tolerances(float("inf"), 1e-2)


def test_limits_of_disagreeing_lengths_are_refused():
    limits = JointLimits(torch.zeros(3), torch.ones(3), torch.zeros(2, dtype=torch.bool))
    with pytest.raises(ValueError, match="hold 3, 3 and 2 joints: expected one range per joint of the arm's 3"):
        limits.check(3)
    with pytest.raises(ValueError, match="limits of 3 joints for an arm of 4"):
        JointLimits(torch.zeros(3), torch.ones(3), torch.zeros(3, dtype=torch.bool)).check(4)


def test_a_familys_limits_are_built_once_per_dtype_and_device_and_read_its_ranges():
    """`JointLimits.of_family` keeps its limits on the family (both frozen): the same object on every call, another
    per dtype, each with the family file's ranges (the bundled ur5: [-180, 180] degrees a joint, a periodic turn)."""
    ur5 = load_family("ur5")
    limits = JointLimits.of_family(ur5)
    assert JointLimits.of_family(ur5) is limits and JointLimits.of_family(ur5, device="cpu") is limits
    single = JointLimits.of_family(ur5, dtype=torch.float32)
    assert single is not limits and single.lower.dtype == torch.float32
    torch.testing.assert_close(limits.lower, torch.full((6,), -math.pi, dtype=torch.float64))
    torch.testing.assert_close(limits.upper, torch.full((6,), math.pi, dtype=torch.float64))
    assert limits.periodic.all() and limits.prismatic is None
    assert JointLimits.of_family(load_family("ur5")) is not limits  # another family object, its own limits


def test_a_familys_kept_limits_serve_autograd_and_pickle_after_an_analytic_solve():
    """Limits first built under inference mode are normal tensors (every later call gets them); a family whose limits
    served a one-pose analytic solve still pickles (the solver's caches are not on the limits)."""
    import pickle

    family = load_family("ur5")
    with torch.inference_mode():
        JointLimits.of_family(family)
    limits = JointLimits.of_family(family)
    theta = torch.full((2, 6), 4.0, dtype=torch.float64, requires_grad=True)
    limits.project(theta).sum().backward()
    assert torch.equal(theta.grad, torch.ones(2, 6, dtype=torch.float64))  # a wrap has slope 1
    from graphmatic_pl.ik import analytic

    if analytic.AVAILABLE:
        from graphmatic_pl import solve

        table = family.nominal_table()
        pose = torch.eye(4, dtype=torch.float64)[None]
        pose[0, :3, 3] = torch.tensor([0.3, 0.2, 0.4], dtype=torch.float64)
        solve(None, pose, table, method="analytic", family=family)
    assert pickle.loads(pickle.dumps(family)).name == "ur5"
