"""Analytic IK (EAIK): every exact solution of UR5 and IRB 120 poses, checked by an independent forward kinematics
(products of elementary transforms); the D-H offsets, joint limits and multi-turn joints; ``solve(method=...)``
and ``solve --method``, with their one-line refusals."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from graphmatic_pl.ik import JointLimits, LearnedIK, solve
from graphmatic_pl.ik.solutions import full_turn, same_configuration
from graphmatic_pl.kinematics import load_family
from graphmatic_pl.kinematics.pose import pose_from_matrix
from graphmatic_pl.run_folder import best_checkpoint
from tests.closed_form import elementary_product, rotation_angle_deg

pytest.importorskip("eaik", reason="the analytic extra (EAIK) is not installed")

FIELDS = ("a", "d", "alpha", "theta_off")


def arm(name: str, seed: int = 0):
    fam = load_family(name)
    table = fam.dh_table(fam.sample_link_lengths(np.random.default_rng(seed)))
    return fam, table, {k: torch.tensor(getattr(table, k)) for k in FIELDS}


def poses_of(table, theta: torch.Tensor) -> torch.Tensor:
    """(B, 4, 4) targets by the product of elementary transforms (not the package's kinematics)."""
    return torch.tensor(np.stack([elementary_product(t, table.a, table.d, table.alpha, table.theta_off)
                                  for t in theta.numpy()]))


def independent_errors(table, theta: torch.Tensor, target: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    t = np.stack([elementary_product(x, table.a, table.d, table.alpha, table.theta_off) for x in theta.numpy()])
    return (np.linalg.norm(t[:, :3, 3] - target[:, :3, 3].numpy(), axis=-1),
            np.radians(rotation_angle_deg(t[:, :3, :3], target[:, :3, :3].numpy())))


@pytest.mark.parametrize("name", ["ur5", "irb120"])
def test_every_solution_reaches_the_pose_and_the_true_angles_are_among_them(name):
    """IRB 120 has D-H offsets (-90 and 180 degrees), which EAIK's angles include and the solver takes away."""
    fam, table, dh = arm(name)
    limits = JointLimits.of_family(fam)
    truth = limits.sample(40, torch.Generator().manual_seed(1))
    target = poses_of(table, truth)
    every = solve(None, target, dh, method="analytic", family=fam)
    assert every.method == "analytic" and every.theta.shape[1] <= 8 and (every.count >= 1).all()
    hit = (same_configuration(every.theta, truth[:, None], full_turn(limits)) & every.distinct).any(-1)
    assert hit.all()
    rows = every.theta[every.distinct]
    pos, rot = independent_errors(table, rows, target.repeat_interleave(every.count, 0))
    assert pos.max() < 1e-9 and rot.max() < 1e-6  # arccos of the trace: 1e-8 of rounding becomes 1e-4 degrees
    assert (rows >= limits.lower - 1e-12).all() and (rows <= limits.upper + 1e-12).all()
    assert every.converged[every.distinct].all() and (every.iterations == 0).all()
    # the same poses as (B, 10) rows, as a dataset stores them
    again = solve(None, pose_from_matrix(target), dh, method="analytic", family=fam)
    assert torch.equal(again.count, every.count)


def test_joint_limits_drop_solutions_and_a_multi_turn_joint_takes_the_turn_nearest_the_current_joints():
    fam, table, dh = arm("ur5")
    truth = torch.tensor([[-2.0, -1.0, 1.2, -0.7, 1.1, 0.3]], dtype=torch.float64)
    target = poses_of(table, truth)
    full = JointLimits.of_family(fam)
    every = solve(None, target, dh, method="analytic", family=fam)
    # shoulder (joint 2) held to [-pi/2, 0]: only the solutions with that shoulder remain
    lower, upper = full.lower.clone(), full.upper.clone()
    lower[1], upper[1] = -math.pi / 2, 0.0
    periodic = full.periodic.clone()
    periodic[1] = False
    held = JointLimits(lower, upper, periodic)
    from graphmatic_pl.ik.analytic import solve_analytic
    from graphmatic_pl.kinematics.jacobian import dh_pose

    position, rotation = dh_pose(truth, **dh)
    some = solve_analytic(position, rotation, dh, held)
    kept = some.theta[some.distinct]
    assert 1 <= len(kept) < int(every.count[0])
    assert ((kept[:, 1] >= -math.pi / 2) & (kept[:, 1] <= 0)).all()
    shoulders = every.theta[every.distinct][:, 1]
    assert len(kept) == int(((shoulders >= -math.pi / 2) & (shoulders <= 0)).sum())
    # joint 1 over two turns, not periodic: the turn of each solution is the one nearest `near`
    lower, upper, periodic = full.lower.clone(), full.upper.clone(), full.periodic.clone()
    lower[0], upper[0], periodic[0] = -2 * math.pi, 2 * math.pi, False
    turns = JointLimits(lower, upper, periodic)
    for shift in (0.0, 2 * math.pi):  # -2.0 and 4.28 are both within [-2 pi, 2 pi]
        near = truth.clone()
        near[0, 0] += shift
        found = solve_analytic(position, rotation, dh, turns, near=near)
        assert torch.allclose(found.theta[0, 0], near[0], atol=1e-9)  # closest first, in the turn of `near`


def test_arms_it_cannot_solve_are_refused_in_one_sentence():
    _, _, dh6 = arm("dof6")
    _, _, dh3 = arm("dof3")
    pose = torch.eye(4, dtype=torch.float64)[None]
    with pytest.raises(ValueError, match="method 'analytic': EAIK knows no decomposition of this arm"):
        solve(None, pose, dh6, method="analytic")
    with pytest.raises(ValueError, match="method 'analytic': EAIK solves whole poses of 6-joint arms; this arm has 3"):
        solve(None, pose, dh3, method="analytic")
    with pytest.raises(ValueError, match="method 'auto' without a model takes analytic, but EAIK knows no"):
        solve(None, pose, dh6, method="auto")
    with pytest.raises(ValueError, match="method 'closed': expected one of learned, analytic, auto"):
        solve(None, pose, dh6, method="closed")
    with pytest.raises(ValueError, match="method 'learned' needs a model"):
        solve(None, pose, dh6)


def test_auto_answers_one_solution_per_target_nearest_the_reference(rg_fit):
    fam, table, dh = arm("ur5")
    limits = JointLimits.of_family(fam)
    truth = limits.sample(10, torch.Generator().manual_seed(2))
    target = poses_of(table, truth)
    one = solve(None, target, dh, method="auto", family=fam, near=truth)
    assert one.method == "analytic" and one.theta.shape == (10, 6) and one.converged.all()
    assert same_configuration(one.theta, truth, full_turn(limits)).all()
    # a 3-DOF model on its own arm: auto takes the learned solver and says so
    model = LearnedIK.from_checkpoint(best_checkpoint(rg_fit))
    fam3, table3, dh3 = arm("dof3")
    truth3 = JointLimits.of_family(fam3).sample(5, torch.Generator().manual_seed(3))
    learned = solve(model, poses_of(table3, truth3), dh3, reference=truth3, method="auto")
    assert learned.method == "learned" and learned.theta.shape == (5, 3)


def ur5_table(path, size: int = 6):
    fam, table, dh = arm("ur5")
    truth = JointLimits.of_family(fam).sample(size, torch.Generator().manual_seed(4))
    pose = pose_from_matrix(poses_of(table, truth)).numpy()
    columns = {f"{k}_{i + 1}": np.full(size, getattr(table, k)[i]) for i in range(6) for k in FIELDS}
    columns.update({c: pose[:, j] for j, c in enumerate(["x", "y", "z", "roll", "pitch", "yaw", "qw", "qx", "qy",
                                                         "qz"])})
    pd.DataFrame(columns).to_parquet(path)
    return truth


def test_solve_method_analytic_and_auto_on_the_command_line_without_a_checkpoint(tmp_path, monkeypatch, capsys):
    from graphmatic_pl.cli import main

    monkeypatch.chdir(tmp_path)
    truth = ur5_table(tmp_path / "ur5.parquet")
    for method in ("analytic", "auto"):
        out = tmp_path / f"{method}.parquet"
        with pytest.raises(SystemExit) as code:
            main(["solve", "--method", method, "--family", "ur5", "--input", "ur5.parquet", "--output", str(out)])
        assert code.value.code == 0
        text = capsys.readouterr().out
        assert ("--method auto took analytic" in text) == (method == "auto")
        rows = pd.read_parquet(out)
        assert rows["converged"].all() and set(rows["target"]) == set(range(len(truth)))
        assert rows.groupby("target").size().max() <= 8 and (rows["pos_err_mm"] < 1e-6).all()
    # an arm EAIK does not decompose: one line, exit 2, nothing written
    frame = pd.read_parquet(tmp_path / "ur5.parquet")
    frame["alpha_2"] = 0.7  # the shoulder no longer parallel to the elbow
    frame.to_parquet(tmp_path / "bent.parquet")
    for method, message in (("analytic", "method 'analytic': --input 'bent.parquet': EAIK knows no decomposition"),
                            ("auto", "--method auto: the learned solver is needed (EAIK knows no decomposition")):
        with pytest.raises(SystemExit) as code:
            main(["solve", "--method", method, "--input", "bent.parquet", "--output", "bent-out.parquet"])
        assert code.value.code == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1
        assert not (tmp_path / "bent-out.parquet").exists()
    with pytest.raises(SystemExit) as code:  # a family of another number of joints than the table's arms
        main(["solve", "--method", "analytic", "--family", "dof3", "--input", "ur5.parquet", "--output", "x.parquet"])
    assert code.value.code == 2
    assert "D-H columns of 6 joints (a_1 .. a_6); the family has 3" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["ur5", "irb120"])
def test_the_compiled_sets_equal_the_tensor_reference_and_the_prepared_arm(name):
    """The compiled pass that turns EAIK's answers into sets against the tensor operations (refine's evaluation,
    collect's merge), with and without `near`, under limits that drop some answers; and AnalyticIK, one pose at a
    time, against both."""
    from graphmatic_pl.ik.analytic import AnalyticIK, solve_analytic
    from graphmatic_pl.kinematics.jacobian import dh_pose

    fam, table, dh = arm(name)
    full = JointLimits.of_family(fam)
    lower, upper, periodic = full.lower.clone(), full.upper.clone(), full.periodic.clone()
    lower[2], upper[2], periodic[2] = -2.0, 2.0, False  # the elbow held: some answers fall outside
    for limits in (full, JointLimits(lower, upper, periodic)):
        truth = limits.sample(60, torch.Generator().manual_seed(5))
        position, rotation = dh_pose(truth, **dh)
        for near in (None, truth + 0.05):
            fast = solve_analytic(position, rotation, dh, limits, near=near)
            slow = solve_analytic(position, rotation, dh, limits, near=near, backend="reference")
            assert torch.equal(fast.count, slow.count) and torch.equal(fast.converged, slow.converged)
            torch.testing.assert_close(fast.theta, slow.theta, rtol=0, atol=1e-12)
            torch.testing.assert_close(fast.pos_err, slow.pos_err, rtol=0, atol=1e-12)
            prepared = AnalyticIK(table, limits)
            for b in range(0, 60, 7):
                one = prepared(position[b].numpy(), rotation[b].numpy(), None if near is None else near[b].numpy())
                assert one.count == int(fast.count[b])
                np.testing.assert_allclose(one.theta, fast.theta[b, :len(one.theta)].numpy(), rtol=0, atol=1e-12)
                # the homogeneous transform, EAIK's own input: the same answer
                transform = np.eye(4)
                transform[:3, :3], transform[:3, 3] = rotation[b].numpy(), position[b].numpy()
                by_matrix = prepared(transform, near=None if near is None else near[b].numpy())
                for got, want in zip(by_matrix, one):
                    np.testing.assert_array_equal(got, want)
                if b == 0:  # a Fortran-order and a read-only transform: copied, the same answer, no new compile
                    from graphmatic_pl.ik import analytic

                    compiled = len(analytic._pose_serial.signatures)
                    frozen = transform.copy()
                    frozen.flags.writeable = False
                    for other in (np.asfortranarray(transform), frozen):
                        for got, want in zip(prepared(other), prepared(transform)):
                            np.testing.assert_array_equal(got, want)
                    assert len(analytic._pose_serial.signatures) == compiled
                # a batch of one target takes the one-pose pass: the batch's row, cut to its answers
                single = solve_analytic(position[b:b + 1], rotation[b:b + 1], dh, limits,
                                        near=None if near is None else near[b:b + 1])
                k = int(torch.isfinite(fast.pos_err[b]).sum().clamp(min=1))
                assert single.theta.shape == (1, k, 6) and single.method == "analytic"
                assert torch.equal(single.count, fast.count[b:b + 1])
                for field in ("theta", "pos_err", "rot_err", "converged", "distinct", "start"):
                    torch.testing.assert_close(getattr(single, field), getattr(fast, field)[b:b + 1, :k], rtol=0,
                                               atol=1e-12)
    with pytest.raises(ValueError, match="AnalyticIK: EAIK knows no decomposition"):
        AnalyticIK(arm("dof6")[1], full)
    for bad in (np.eye(3), np.eye(4, dtype=np.float32)):
        with pytest.raises(ValueError, match=r"expected a \(4, 4\) float64 homogeneous transform"):
            AnalyticIK(table, full)(bad)


def test_each_compiled_pass_has_one_signature_whatever_shape_the_rows_come_in():
    """One arm's D-H rows (broadcast over the batch: a read-only view) and per-target rows of two arms (copied: a
    writeable array), batches
    served serially and in parallel: the compiled passes see arrays of one type each, so numba compiles each once
    (a read-only row was a second signature, 4-5 s more of compile on a fresh install; tests/conftest.py's warm-up
    compiles one of each)."""
    from graphmatic_pl.ik import analytic
    from graphmatic_pl.kinematics.jacobian import dh_pose

    fam, _, one = arm("ur5")
    two = arm("ur5", seed=1)[2]
    limits = JointLimits.of_family(fam)
    truth = limits.sample(20, torch.Generator().manual_seed(3))
    # (20, n), the arms alternating, column-major as a table's columns give them (the pass gets a copy of them)
    mixed = {k: torch.stack([one[k], two[k]]).repeat(10, 1).t().contiguous().t() for k in one}
    for rows in (one, mixed):
        position, rotation = dh_pose(truth, **rows)
        for size in (3, 20):  # the serial pass, the parallel one
            cut = {k: v[:size] if v.dim() == 2 else v for k, v in rows.items()}
            target = torch.eye(4, dtype=torch.float64).repeat(size, 1, 1)
            target[:, :3, :3], target[:, :3, 3] = rotation[:size], position[:size]
            for out in (analytic.solve_analytic(position[:size], rotation[:size], cut, limits),
                        solve(None, target, cut, method="analytic", family=fam)):
                assert (out.count >= 1).all()
    for kernel in (analytic._sets_serial, analytic._sets_parallel):
        assert len(kernel.signatures) == 1, (kernel, kernel.signatures)


def test_a_pose_out_of_reach_gets_its_closest_attempts_unconverged_and_an_empty_batch_an_empty_set():
    from graphmatic_pl.ik.analytic import AnalyticIK, solve_analytic

    fam, table, dh = arm("ur5")
    limits = JointLimits.of_family(fam)
    reach = float(np.hypot(table.a, table.d).sum())
    far = torch.tensor([[5.0, 0.0, 0.0], [0.0, 3.0, 1.0]], dtype=torch.float64)
    rotation = torch.eye(3, dtype=torch.float64).repeat(2, 1, 1)
    for backend in ("auto", "reference"):
        out = solve_analytic(far, rotation, dh, limits, backend=backend)
        assert (out.count == 0).all() and not out.converged.any()
        seen = torch.isfinite(out.pos_err)
        assert seen[:, 0].all()  # EAIK's least-squares answers, the closest attempts: finite, no nearer than the reach
        assert (out.pos_err[seen] >= (far.norm(dim=-1)[:, None].expand_as(out.pos_err)[seen] - reach - 1e-9)).all()
    one = AnalyticIK(table, limits)(far[0].numpy(), rotation[0].numpy())
    assert one.count == 0 and not one.converged.any() and np.isfinite(one.pos_err).all()
    for b in range(2):  # one target a call (the one-pose pass) as in the batch
        single, batch = solve_analytic(far[b:b + 1], rotation[b:b + 1], dh, limits), out
        k = single.theta.shape[1]
        assert single.count.item() == 0 and not single.converged.any() and torch.isfinite(single.pos_err).all()
        torch.testing.assert_close(single.pos_err, batch.pos_err[b:b + 1, :k], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="backend 'compiled': expected 'auto' or 'reference'"):
        solve_analytic(far, rotation, dh, limits, backend="compiled")
    # one target is held to the shapes a batch is (it takes a pass of its own)
    with pytest.raises(ValueError, match=r"targets of shapes \(1, 3\) and \(2, 3, 3\): expected \(B, 3\)"):
        solve_analytic(far[:1], rotation, dh, limits)
    with pytest.raises(ValueError, match=r"dh.a of shape \(2, 6\): expected \(6,\) for every target or \(1, 6\)"):
        solve_analytic(far[:1], rotation[:1], {k: v.expand(2, 6) for k, v in dh.items()}, limits)
    empty = solve_analytic(far[:0], rotation[:0], dh, limits)
    assert empty.theta.shape == (0, 1, 6) and empty.count.shape == (0,)
