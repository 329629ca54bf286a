"""Multi-turn joints as a robot has them (a UR's +-2 pi): the limits kept from the URDF, and every answer in the
turn nearest the current joints, so that a joint move never spins a joint a full turn."""

import math

import numpy as np
import pytest
import torch

from graphmatic_pl.ik import JointLimits, Refiner, refine, solve
from graphmatic_pl.kinematics.jacobian import dh_pose
from graphmatic_pl.kinematics.urdf import family_from_urdf
from tests.kinematics.test_urdf import UR5_ROS

TWO_PI = 2 * math.pi


def test_nearest_turn_by_hand():
    limits = JointLimits(torch.tensor([-TWO_PI, -3.0, 0.0], dtype=torch.float64),
                         torch.tensor([TWO_PI, 3.0, TWO_PI], dtype=torch.float64),
                         torch.tensor([False, False, True]))
    assert limits.multi_turn().tolist() == [True, False, False]
    theta = torch.tensor([[3.4, 3.0, 6.0], [0.1, -3.0, 0.2]], dtype=torch.float64)
    toward = torch.tensor([[-2.8, -3.0, 0.1], [6.0, 3.0, 6.0]], dtype=torch.float64)
    moved = limits.nearest_turn(theta, toward)
    # 3.4 - 2 pi = -2.883 is nearer -2.8; 0.1 + 2 pi = 6.383 would leave [-2 pi, 2 pi]: 0.1 stays
    torch.testing.assert_close(moved, torch.tensor([[3.4 - TWO_PI, 3.0, 6.0], [0.1, -3.0, 0.2]],
                                                   dtype=torch.float64), rtol=0, atol=1e-15)


def ur5_all_turns(tmp_path):
    """ROS's UR5 with every joint at UR's +-2 pi (the real controller's limits)."""
    text = UR5_ROS.read_text().replace('lower="-3.141592653589793" upper="3.141592653589793"',
                                       'lower="-6.283185307179586" upper="6.283185307179586"').replace(
        '<joint name="wrist_3_joint" type="continuous">', '<joint name="wrist_3_joint" type="revolute">').replace(
        '<origin xyz="0 0 0.09465" rpy="0 0 0"/>\n    <axis xyz="0 1 0"/>\n  </joint>',
        '<origin xyz="0 0 0.09465" rpy="0 0 0"/>\n    <axis xyz="0 1 0"/>\n'
        '    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>\n  </joint>')
    path = tmp_path / "ur5_turns.urdf"
    path.write_text(text)
    family = family_from_urdf(path, "base_link", "tool0")
    table = family.dh_table(np.array([j.nominal_length for j in family.joints]))
    return family, table, {k: torch.tensor(getattr(table, k)) for k in ("a", "d", "alpha", "theta_off")}


def test_the_issues_ur5_pose_comes_back_in_its_own_turns(tmp_path):
    """At [3.4, -1.0, 1.2, -1.5, 4.0, -5.0] (legal within +-2 pi) the answer is those angles, not the same pose with
    joints 1, 5 and 6 a turn away."""
    pytest.importorskip("eaik")
    family, table, dh = ur5_all_turns(tmp_path)
    assert all(j.theta_range == pytest.approx((-TWO_PI, TWO_PI)) and not j.is_periodic for j in family.joints)
    q = torch.tensor([[3.4, -1.0, 1.2, -1.5, 4.0, -5.0]], dtype=torch.float64)
    position, rotation = dh_pose(q, **dh)
    pose = torch.eye(4, dtype=torch.float64)[None].clone()
    pose[:, :3, :3], pose[:, :3, 3] = rotation, position
    one = solve(None, pose, dh, method="auto", family=family, near=q)
    torch.testing.assert_close(one.theta, q, rtol=0, atol=1e-9)
    every = solve(None, pose, dh, method="analytic", family=family, near=q)
    torch.testing.assert_close(every.theta[0, 0], q[0], rtol=0, atol=1e-9)  # the nearest solution first
    # the refinement from the current joints too: a multi-turn joint is an interval, never wrapped
    sol = refine(q + 0.05, position, rotation, dh, JointLimits.of_family(family), pos_tol=1e-9, rot_tol=1e-9)
    torch.testing.assert_close(sol.theta, q, rtol=0, atol=1e-6)


def smooth_path(count: int, limit: float, seed: int = 0) -> torch.Tensor:
    """(count, 6) joint values along a smooth random path within +-limit: a sum of slow sines per joint."""
    gen = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, count, dtype=torch.float64)[:, None]
    path = torch.zeros(count, 6, dtype=torch.float64)
    for k in range(1, 4):
        amp = torch.rand(1, 6, generator=gen, dtype=torch.float64) * limit / 3
        phase = torch.rand(1, 6, generator=gen, dtype=torch.float64) * TWO_PI
        path += amp * torch.sin(TWO_PI * k * t + phase)
    return path


def test_10000_tracked_targets_stay_within_0_2_rad_of_the_current_joints(tmp_path):
    """The issue's target: along a smooth path over most of +-2 pi, each target solved from the previous joints
    (the current state) returns angles within 0.2 rad of the path, 100 % of 10,000, analytically and by the
    refinement."""
    family, table, dh = ur5_all_turns(tmp_path)
    limits = JointLimits.of_family(family)
    path = smooth_path(10_001, 5.5)
    assert path.abs().max() > math.pi  # beyond one turn: a wrap into [-pi, pi] would be caught
    position, rotation = dh_pose(path[1:], **dh)
    current = path[:-1]
    step = (path[1:] - current).abs().max()
    assert step < 0.02
    tracked = Refiner(table, limits, pos_tol=1e-6, rot_tol=1e-6)(current.numpy(), position.numpy(), rotation.numpy())
    assert tracked.converged.all()
    assert np.abs(tracked.theta - path[1:].numpy()).max() < 0.2
    if pytest.importorskip("eaik"):
        pose = torch.eye(4, dtype=torch.float64).repeat(10_000, 1, 1)
        pose[:, :3, :3], pose[:, :3, 3] = rotation, position
        one = solve(None, pose, dh, method="auto", family=family, near=current)
        assert one.converged.all() and (one.theta - path[1:]).abs().max() < 0.2


def test_the_learned_solver_answers_in_the_turn_of_near(tmp_path):
    """The learned path moves its answer's multi-turn joints to the turn of `near`, one answer per target and every
    solution alike (the model here predicts its reference, as a guarded model that keeps theta_ref does, so that the
    refined answer is known: the true angles, in their own turn)."""
    from graphmatic_pl.ik import LearnedIK
    from graphmatic_pl.models.module import GraphMaticModule

    family, table, dh = ur5_all_turns(tmp_path)
    torch.manual_seed(0)
    model = LearnedIK(GraphMaticModule(node_channels=8, edge_channels=4, message_precision="32"), family, mode="rg",
                      connectivity="neighbour", edge_features="pair", orientation="rpy")
    model.predict = lambda poses, rows, reference: torch.as_tensor(reference, dtype=torch.float64).clone()
    q = torch.tensor([[3.4, -1.0, 1.2, -1.5, 4.0, -5.0]], dtype=torch.float64)
    position, rotation = dh_pose(q, **dh)
    pose = torch.eye(4, dtype=torch.float64)[None].clone()
    pose[:, :3, :3], pose[:, :3, 3] = rotation, position
    near = q.clone()
    near[0, 0] -= TWO_PI  # -2.88: the same shoulder a turn away, also within +-2 pi
    sol = solve(model, pose, dh, reference=q + 0.01, pos_tol=1e-8, rot_tol=1e-8, near=near)
    assert sol.converged.all() and sol.method == "learned"
    torch.testing.assert_close(sol.theta, near, rtol=0, atol=1e-6)
    alone = solve(model, pose, dh, reference=q + 0.01, pos_tol=1e-8, rot_tol=1e-8)  # toward the reference
    torch.testing.assert_close(alone.theta, q, rtol=0, atol=1e-6)
    every = solve(model, pose, dh, reference=q + 0.01, solutions=2, pos_tol=1e-8, rot_tol=1e-8, near=near)
    torch.testing.assert_close(every.theta[0, 0], near[0], rtol=0, atol=1e-6)


def test_wrong_limits_near_and_reference_are_refused_before_any_kernel_runs(tmp_path):
    """The compiled kernels index the limits and `near` per joint without bounds checks: shapes that do not match
    the arm, or angles that are not finite, get one sentence instead of memory read past an array."""
    from graphmatic_pl.ik.analytic import AnalyticIK, solve_analytic
    from graphmatic_pl.kinematics import load_family

    family, table, dh = ur5_all_turns(tmp_path)
    limits = JointLimits.of_family(family)
    three = JointLimits.of_family(load_family("dof3"))
    q = torch.tensor([[3.4, -1.0, 1.2, -1.5, 4.0, -5.0], [0.1, -1.2, 1.0, -0.5, 1.0, 0.5]], dtype=torch.float64)
    position, rotation = dh_pose(q, **dh)
    for backend in ("compiled", "torch"):
        with pytest.raises(ValueError, match="limits of 3 joints for an arm of 6"):
            refine(q, position, rotation, dh, three, backend=backend)
    with pytest.raises(ValueError, match="limits of 3 joints for an arm of 6"):
        Refiner(table, three)
    pose = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    pose[:, :3, :3], pose[:, :3, 3] = rotation, position
    with pytest.raises(ValueError, match="dh has 6 joints; the family 'dof3' has 3"):
        solve(None, pose, dh, method="analytic", family="dof3")
    if pytest.importorskip("eaik"):
        with pytest.raises(ValueError, match="limits of 3 joints for an arm of 6"):
            solve_analytic(position, rotation, dh, three)
        with pytest.raises(ValueError, match="limits of 3 joints for an arm of 6"):
            AnalyticIK(table, three)
        nan = q.clone()
        nan[0, 2] = math.nan
        for bad in (q[0], q[:, :5], q[:1], nan):
            for method in ("analytic", "auto"):
                with pytest.raises(ValueError, match=r"near of shape .*: expected \(2, 6\) finite joint angles"):
                    solve(None, pose, dh, method=method, family=family, near=bad)
            with pytest.raises(ValueError, match=r"near of shape .*: expected \(2, 6\) finite"):
                solve_analytic(position, rotation, dh, limits, near=bad)
        with pytest.raises(ValueError, match=r"reference of shape \(2, 5\)"):
            solve(None, pose, dh, method="auto", family=family, reference=q[:, :5])
        with pytest.raises(ValueError, match=r"near of shape \(5,\): expected \(6,\) finite"):
            AnalyticIK(table, limits)(position[0].numpy(), rotation[0].numpy(), q[0, :5].numpy())
        # analytic orders and turns by the reference where no `near` is given, as auto does
        every = solve(None, pose, dh, method="analytic", family=family, reference=q)
        torch.testing.assert_close(every.theta[:, 0], q, rtol=0, atol=1e-9)


def test_the_nearest_turn_never_leaves_the_limits_and_torch_never_returns_the_callers_tensor():
    limits = JointLimits(torch.full((1,), -TWO_PI, dtype=torch.float64), torch.full((1,), TWO_PI, dtype=torch.float64),
                         torch.tensor([False]))
    moved = limits.nearest_turn(torch.tensor([[1e-13]], dtype=torch.float64), torch.tensor([[10.0]]))
    assert moved.item() <= TWO_PI and moved.item() == pytest.approx(TWO_PI, abs=1e-12)
    from tests.ik.test_refine import arm

    _, _, dh = arm("dof3")
    theta = torch.zeros(2, 3, dtype=torch.float64)
    position, rotation = dh_pose(theta, **dh)
    for backend in ("compiled", "torch"):
        sol = refine(theta, position, rotation, dh, None, backend=backend)
        assert sol.start is not theta and sol.start.data_ptr() != theta.data_ptr()
