"""Every solution of a pose: the merge of equal configurations, the order, the solver's K candidates, coverage."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from graphmatic_pl.ik import LearnedIK, solve
from graphmatic_pl.ik.refine import IKSolution, JointLimits
from graphmatic_pl.ik.solutions import collect, coverage, distinct, full_turn, refine_all, same_configuration
from graphmatic_pl.ik.table import solutions_columns
from graphmatic_pl.run_folder import best_checkpoint
from tests.closed_form import dof3_pose, dof3_solutions, elementary_product, rotation_angle_deg, rpy_matrix
from tests.conftest import run_main

TWO_PI = 2 * math.pi


def test_equal_configurations_merge_modulo_two_pi_only_on_full_turn_joints():
    turn = torch.tensor([True, True, False])
    base = torch.tensor([0.5, 1.0, 0.2], dtype=torch.float64)
    theta = torch.stack([
        base,
        base + torch.tensor([4e-4, -9e-4, 5e-4], dtype=torch.float64),  # within 1e-3 of the first
        base + torch.tensor([TWO_PI + 1e-4, 0, 0], dtype=torch.float64),  # a full turn away on a full-turn joint
        base + torch.tensor([0, 0, TWO_PI], dtype=torch.float64),  # a full turn away on a limited joint: another
        base + torch.tensor([0, 2e-3, 0], dtype=torch.float64),  # 2e-3 apart: another
        base + 1.0,  # not converged
    ])[None]
    converged = torch.tensor([[True, True, True, True, True, False]])
    rank = torch.tensor([[3.0, 0.0, 1.0, 2.0, 4.0, 5.0]])  # the second is the best of its group: it stays
    keep = distinct(theta, converged, rank, turn)
    assert keep.tolist() == [[False, True, False, True, True, False]]
    assert distinct(theta.float(), converged, rank, turn).tolist() == keep.tolist()  # float32: the tensor path
    # across the cut at +-pi
    a = torch.tensor([math.pi - 2e-4, 0.0], dtype=torch.float64)
    b = torch.tensor([-math.pi + 2e-4, 0.0], dtype=torch.float64)
    assert same_configuration(a, b, torch.tensor([True, True])).item()
    assert not same_configuration(a, b, torch.tensor([False, True])).item()
    limits = JointLimits(torch.tensor([0.0, -TWO_PI, -1.0]), torch.tensor([TWO_PI, TWO_PI, 1.0]),
                         torch.tensor([True, False, False]))
    assert full_turn(limits).tolist() == [True, True, False]  # a full turn or more


def hand_solution(theta, pos_err, converged):
    theta = torch.as_tensor(theta, dtype=torch.float64)
    flat = theta.reshape(-1, theta.shape[-1])
    pos = torch.as_tensor(pos_err, dtype=torch.float64).reshape(-1)
    return IKSolution(flat.clone(), pos, torch.zeros_like(pos), torch.as_tensor(converged).reshape(-1),
                      torch.ones(len(pos), dtype=torch.long), flat.clone())


def test_the_compiled_merge_keeps_what_the_tensor_operations_keep():
    """distinct on float64 CPU tensors (a compiled loop) against its tensor operations, on attempts with planted
    repeats: within atol, a full turn away on full-turn and on limited joints, just outside atol, unconverged, NaN."""
    from graphmatic_pl.ik.solutions import _distinct_torch

    gen = torch.Generator().manual_seed(11)
    size, count, n = 40, 32, 6
    turn = torch.tensor([True, False, True, True, False, True])
    base = torch.rand(size, 6, n, dtype=torch.float64, generator=gen) * 6 - 3
    pick = torch.randint(6, (size, count), generator=gen)
    theta = base.gather(1, pick[:, :, None].expand(-1, -1, n)).clone()
    shift = torch.randint(4, (size, count, n), generator=gen)  # none, within atol, a turn, just outside atol
    theta += torch.where(shift == 1, 4e-4, 0.0) + torch.where(shift == 2, TWO_PI, 0.0) + torch.where(shift == 3,
                                                                                                      1.5e-3, 0.0)
    theta[:3, :4, 2] = math.nan  # never the same as anything, on either path (`<= atol` is false)
    converged = torch.rand(size, count, generator=gen) < 0.8
    rank = torch.rand(size, count, dtype=torch.float64, generator=gen)
    keep = distinct(theta, converged, rank, turn)
    order = rank.argsort(dim=-1, stable=True)
    slow = _distinct_torch(theta.gather(1, order[:, :, None].expand_as(theta)), converged.gather(1, order), turn,
                           1e-3)
    assert torch.equal(keep, torch.zeros_like(slow).scatter(1, order, slow))
    assert 0 < keep.sum() < converged.sum()  # some merged, some kept


def test_distinct_solutions_come_first_ordered_by_near_else_by_error():
    limits = JointLimits(torch.zeros(2, dtype=torch.float64), torch.full((2,), TWO_PI, dtype=torch.float64),
                         torch.tensor([True, True]))
    # target 0: three distinct solutions and a repeat; target 1: nothing converged
    theta = [[[1.0, 1.0], [3.0, 3.0], [1.0 + 1e-4, 1.0], [6.2, 0.1]],
             [[0.5, 0.5], [2.0, 2.0], [4.0, 4.0], [5.0, 5.0]]]
    pos = [[3e-4, 1e-4, 2e-4, 5e-4], [0.3, 0.1, 0.2, 0.4]]
    converged = [[True, True, True, True], [False, False, False, False]]
    by_error = collect(hand_solution(theta, pos, converged), 2, 4, limits, 1e-3, 1e-2)
    assert by_error.count.tolist() == [3, 0]
    assert by_error.theta[0, :3].tolist() == [[3.0, 3.0], [1.0 + 1e-4, 1.0], [6.2, 0.1]]  # by error
    assert by_error.theta[0, 3].tolist() == [1.0, 1.0]  # the repeat, after the distinct ones
    assert by_error.converged[0, 3] and not by_error.distinct[0, 3]
    assert by_error.pos_err[1].tolist() == pytest.approx([0.1, 0.2, 0.3, 0.4])  # no solution: closest first
    near = torch.tensor([[0.0, 0.0], [0.0, 0.0]], dtype=torch.float64)
    by_near = collect(hand_solution(theta, pos, converged), 2, 4, limits, 1e-3, 1e-2, near=near)
    # (6.2, 0.1) is 0.12 from (0, 0) the short way round, (1, 1) 1.41, (3, 3) 4.2
    assert by_near.theta[0, :3].tolist() == [[6.2, 0.1], [1.0 + 1e-4, 1.0], [3.0, 3.0]]


def dof3_targets(run, rows: int = 30) -> pd.DataFrame:
    folder = next((run.parents[2] / "data").glob("dof3_*"))
    return pd.read_parquet(folder / "config_02.parquet").head(rows).reset_index(drop=True)


def test_learned_candidates_find_the_closed_form_solution_set_of_the_3_dof_arm(ik_fit):
    model = LearnedIK.from_checkpoint(best_checkpoint(ik_fit))
    frame = dof3_targets(ik_fit)
    d1, a2, a3 = frame["d_1"][0], frame["a_2"][0], frame["a_3"][0]
    poses = torch.tensor(frame[["x", "y", "z", "roll", "pitch", "yaw"]].to_numpy())
    dh = {k: torch.tensor(frame[[f"{k}_{i}" for i in (1, 2, 3)]].to_numpy()) for k in ("a", "d", "alpha",
                                                                                         "theta_off")}
    truth = frame[["theta_1", "theta_2", "theta_3"]].to_numpy()
    sol = solve(model, poses, dh, solutions=6, restarts=6, iterations=60)
    assert sol.theta.shape == (len(frame), 12, 3) and sol.count.shape == (len(frame),)
    rotation = rpy_matrix(frame[["roll", "pitch", "yaw"]].to_numpy())
    found = 0
    for b in range(len(frame)):
        expected = dof3_solutions(frame[["x", "y", "z"]].to_numpy()[b], rotation[b], d1, a2, a3)
        assert len(expected) == 1 and np.allclose(np.cos(expected[0] - truth[b]), 1.0)
        k = int(sol.count[b])
        assert k <= len(expected)  # a merge that keeps repeats would return more
        theta = sol.theta[b, :k].numpy()
        p, r = dof3_pose(theta, d1, a2, a3)  # every returned solution, by an FK written apart from the solver
        assert (np.linalg.norm(p - frame[["x", "y", "z"]].to_numpy()[b], axis=1) <= 1e-3).all()
        assert (np.radians(rotation_angle_deg(r, rotation[b][None])) <= 0.01 + 1e-9).all()
        found += k == 1 and np.abs(np.angle(np.exp(1j * (theta[0] - expected[0])))).max() < 1e-3
    assert found >= 0.9 * len(frame)


def test_near_puts_the_current_configuration_first(ik_fit):
    model = LearnedIK.from_checkpoint(best_checkpoint(ik_fit))
    frame = dof3_targets(ik_fit, rows=10)
    poses = torch.tensor(frame[["x", "y", "z", "roll", "pitch", "yaw"]].to_numpy())
    dh = {k: torch.tensor(frame[[f"{k}_{i}" for i in (1, 2, 3)]].to_numpy()) for k in ("a", "d", "alpha",
                                                                                         "theta_off")}
    truth = torch.tensor(frame[["theta_1", "theta_2", "theta_3"]].to_numpy())
    sol = solve(model, poses, dh, solutions=4, restarts=8, iterations=60, near=truth)
    solved = sol.count > 0
    assert solved.float().mean() >= 0.9
    gap = torch.remainder(sol.theta[:, 0] - truth + math.pi, TWO_PI) - math.pi
    assert (gap[solved].abs() < 1e-3).all()


def test_bad_solutions_and_near_are_refused(ik_fit, tmp_path, capsys):
    model = LearnedIK.from_checkpoint(best_checkpoint(ik_fit))
    frame = dof3_targets(ik_fit, rows=4)
    poses = torch.tensor(frame[["x", "y", "z", "roll", "pitch", "yaw"]].to_numpy())
    dh = {k: torch.tensor(frame[[f"{k}_{i}" for i in (1, 2, 3)]].to_numpy()) for k in ("a", "d", "alpha",
                                                                                         "theta_off")}
    with pytest.raises(ValueError, match="solutions 0"):
        solve(model, poses, dh, solutions=0)
    with pytest.raises(ValueError, match=r"near of shape \(4, 2\): expected \(4, 3\)"):
        solve(model, poses, dh, solutions=2, near=torch.zeros(4, 2))
    frame.to_parquet(tmp_path / "targets.parquet")
    base = ["solve", "--ckpt_path", str(ik_fit), "--input", str(tmp_path / "targets.parquet"), "--output",
            str(tmp_path / "out.parquet")]
    code, err, _ = run_main([*base, "--solutions", "0"], capsys)
    assert code == 2 and "--solutions 0: expected a number of candidates per target >= 1" in err
    code, err, _ = run_main([*base, "--solutions", "4", "--near-columns"], capsys)
    assert code == 2 and "missing columns near_1, near_2, near_3" in err
    code, err, _ = run_main([*base, "--near-columns"], capsys)  # one answer per target reads them too (its turns)
    assert code == 2 and "missing columns near_1, near_2, near_3" in err
    code, err, _ = run_main([*base, "--plot", str(tmp_path / "t.png")], capsys)
    assert code == 2 and "pass --solutions too" in err
    for extra in (["--draws", "8"], ["--solutions", "4", "--draws", "3"]):
        code, err, _ = run_main([*base, *extra], capsys)
        assert code == 2 and f"--draws {extra[-1]}: expected --solutions K too and at least K draws" in err
    assert not (tmp_path / "out.parquet").exists()


def test_solve_solutions_writes_one_row_per_distinct_solution_and_a_picture(ik_fit, tmp_path, capsys):
    frame = dof3_targets(ik_fit, rows=12)
    frame.loc[3, ["x", "y", "z"]] = [4.0, 3.0, 2.0]  # out of reach: one row, its closest attempt
    for i in (1, 2, 3):
        frame[f"near_{i}"] = frame[f"theta_{i}"]
    frame.to_parquet(tmp_path / "targets.parquet")
    code, _, out = run_main(["solve", "--ckpt_path", str(ik_fit), "--input", str(tmp_path / "targets.parquet"),
                             "--output", str(tmp_path / "out.parquet"), "--solutions", "4", "--restarts", "8",
                             "--refine", "60", "--near-columns", "--plot", str(tmp_path / "target_0.png")], capsys)
    assert code == 0 and "distinct solutions per target" in out
    solved = pd.read_parquet(tmp_path / "out.parquet")
    assert list(solved.columns[-len(solutions_columns(3)):]) == solutions_columns(3)
    assert solved["target"].tolist() == sorted(solved["target"]) and set(solved["target"]) == set(range(12))
    assert (solved.groupby("target")["solution"].apply(lambda s: list(s) == list(range(len(s))))).all()
    far = solved[solved["target"] == 3]
    assert len(far) == 1 and not far["converged"].item() and far["pos_err_mm"].item() > 4000
    rows = solved[solved["converged"]]
    theta = rows[["theta_1", "theta_2", "theta_3"]].to_numpy()
    p, r = dof3_pose(theta, rows["d_1"].to_numpy(), rows["a_2"].to_numpy(), rows["a_3"].to_numpy())
    assert (np.linalg.norm(p - rows[["x", "y", "z"]].to_numpy(), axis=1) <= 1e-3).all()
    rot = np.radians(rotation_angle_deg(r, rpy_matrix(rows[["roll", "pitch", "yaw"]].to_numpy())))
    assert (rot <= 0.01 + 1e-9).all()
    assert (tmp_path / "target_0.png").stat().st_size > 10_000


def ur5_solutions(table, pose):
    """EAIK's exact solutions of one pose (least-squares ones dropped), each checked by an independent FK."""
    from eaik.IK_DH import DhRobot

    robot = DhRobot(table.alpha, table.a, table.d)
    result = robot.IK(pose)
    keep = []
    for q, ls in zip(result.Q, result.is_LS):
        reached = elementary_product(q, table.a, table.d, table.alpha, table.theta_off)
        if not ls and np.abs(reached - pose).max() < 1e-9:
            keep.append(q)
    return np.array(keep)


def test_coverage_against_eaik_solution_sets_of_a_ur5():
    pytest.importorskip("eaik")
    from graphmatic_pl.kinematics.family import load_family

    family = load_family("ur5")
    table = family.dh_table(family.sample_link_lengths(np.random.default_rng(3)))
    rng = np.random.default_rng(4)
    poses, oracle = [], []
    while len(poses) < 4:
        q = rng.uniform(-math.pi, math.pi, 6)
        pose = elementary_product(q, table.a, table.d, table.alpha, table.theta_off)
        exact = ur5_solutions(table, pose)
        if len(exact) >= 4:
            poses.append(pose), oracle.append(exact)
    m = max(len(o) for o in oracle)
    exact = torch.zeros(4, m, 6, dtype=torch.float64)
    mask = torch.zeros(4, m, dtype=torch.bool)
    for b, o in enumerate(oracle):
        exact[b, :len(o)], mask[b, :len(o)] = torch.tensor(o), True
    # starts 0.05 rad from every exact solution but the last of target 0
    starts = exact + 0.05 * torch.randn(exact.shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    starts[0, len(oracle[0]) - 1] = starts[0, 0]
    starts = torch.where(mask[:, :, None], starts, starts[:, :1])
    limits = JointLimits.of_family(family)
    poses = torch.tensor(np.array(poses))
    dh = {k: torch.tensor(getattr(table, k)) for k in ("a", "d", "alpha", "theta_off")}
    sol = refine_all(starts, poses[:, :3, 3], poses[:, :3, :3], dh, limits, max_iterations=30)
    hit, total = coverage(sol.theta, sol.distinct, exact, mask, full_turn(limits))
    assert total.tolist() == [len(o) for o in oracle]
    assert hit.tolist() == [len(oracle[0]) - 1, *(len(o) for o in oracle[1:])]
    assert sol.count.tolist() == hit.tolist()  # nothing found twice, nothing that is not a solution


def test_robot_frame_solutions_are_the_tools(ik_fit):
    # a dof3 family on a tilted, raised base with a tool: robot-frame targets, every solution's errors the tool's
    import pyarrow as pa
    from scipy.spatial.transform import Rotation

    from graphmatic_pl.ik.table import solve_table
    from graphmatic_pl.kinematics import Family
    from graphmatic_pl.kinematics.family import DHTable
    from graphmatic_pl.kinematics.urdf import robot_frames

    model = LearnedIK.from_checkpoint(best_checkpoint(ik_fit))
    base, tool = ((0.1, -0.2, 0.5), (0.3, 0.1, -0.4)), ((0.0, 0.05, 0.12), (0.2, -0.3, 0.1))
    model.family = Family.from_dict({**model.family.to_dict(), "base": {"xyz": list(base[0]), "rpy": list(base[1])},
                                     "tool": {"xyz": list(tool[0]), "rpy": list(tool[1])}})
    frame = dof3_targets(ik_fit, rows=10)
    table = DHTable(**{k: frame.loc[0, [f"{k}_{i}" for i in (1, 2, 3)]].to_numpy(float) for k in
                       ("a", "d", "alpha", "theta_off")})
    truth = torch.tensor(frame[["theta_1", "theta_2", "theta_3"]].to_numpy(), dtype=torch.float64)
    tip = robot_frames(model.family, table, truth)[:, -1].numpy()
    robot = frame.drop(columns=["roll", "pitch", "yaw"]).copy()
    robot[["x", "y", "z"]] = tip[:, :3, 3]
    robot[["qw", "qx", "qy", "qz"]] = Rotation.from_matrix(tip[:, :3, :3]).as_quat()[:, [3, 0, 1, 2]]
    tip[3, :3, 3] = robot.loc[3, ["x", "y", "z"]] = [2.0, 1.5, 1.0]  # out of reach: its closest attempt's errors
    out = solve_table(model, pa.Table.from_pandas(robot), iterations=60, restarts=8, frame="robot", solutions=4)
    rows = out.to_pandas()
    ok = rows[rows["converged"]]
    assert ok["target"].nunique() >= 8 and 3 not in set(ok["target"])
    reached = robot_frames(model.family, table, torch.tensor(rows[["theta_1", "theta_2", "theta_3"]].to_numpy()))
    pos_mm = np.linalg.norm(reached[:, -1, :3, 3].numpy() - tip[rows["target"].to_numpy(), :3, 3], axis=1) * 1000
    np.testing.assert_allclose(rows["pos_err_mm"], pos_mm, rtol=1e-9, atol=1e-6)  # the tool's, not the flange's
    assert (pos_mm[rows["converged"].to_numpy()] <= 1).all() and (ok["rot_err_rad"] <= 0.01).all()


def test_spread_out_takes_the_farthest_candidates_in_turn_worked_by_hand():
    """Farthest-point selection from the first candidate, the distance wrapped on full-turn joints only."""
    from graphmatic_pl.ik.solutions import spread_out

    pi = math.pi
    # one full-turn joint: from 0, the farthest is pi (0.1 + pi is pi - 0.1 the short way round), then 3 pi / 2
    # (pi / 2 from both), then 0.2 (0.2 from 0, against 0.1 for 0.1 and pi + 0.1)
    circle = torch.tensor([[0.0, 0.1, 0.2, pi, pi + 0.1, 1.5 * pi]], dtype=torch.float64)[..., None]
    picked = spread_out(circle, 4, torch.tensor([True]))
    torch.testing.assert_close(picked[0, :, 0], torch.tensor([0.0, pi, 1.5 * pi, 0.2], dtype=torch.float64))
    # the same angles on a joint that is not a turn: from 0, 1.5 pi is the farthest; then pi (1.57 from 1.5 pi,
    # against pi + 0.1's 1.47)
    line = spread_out(circle, 3, torch.tensor([False]))
    torch.testing.assert_close(line[0, :, 0], torch.tensor([0.0, 1.5 * pi, pi], dtype=torch.float64))
    assert spread_out(circle, 6, torch.tensor([True])) is circle  # asked for all (or more): all, as they are
    # the compiled loop (float64 CPU) picks what the tensor operations pick (float32 takes those)
    from graphmatic_pl.ik.solutions import _spread_torch

    many = torch.rand(7, 40, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(3)) * 12 - 6
    turn = torch.tensor([True, False, True, True, False, True])
    expected = many.gather(1, _spread_torch(many, 9, turn)[:, :, None].expand(-1, -1, 6))
    assert torch.equal(spread_out(many, 9, turn), expected)
    torch.testing.assert_close(spread_out(many.float(), 9, turn).double(), expected, rtol=0, atol=1e-6)
    # two joints, each target on its own
    two = torch.tensor([[[0.0, 0.0], [0.0, 0.5], [1.0, 1.0]], [[0.0, 0.0], [2.0, 0.0], [0.1, 0.1]]],
                       dtype=torch.float64)
    torch.testing.assert_close(spread_out(two, 2, torch.tensor([False, False])),
                               torch.tensor([[[0.0, 0.0], [1.0, 1.0]], [[0.0, 0.0], [2.0, 0.0]]], dtype=torch.float64))


def test_solve_draws_candidates_and_refines_the_most_spread(ik_fit):
    """`draws`: M candidates drawn, the K most spread refined; by default 4 K for a head whose candidates are draws
    (the flow's), K for ranked hypotheses (the WTA head of ik_fit); fewer draws than K, or draws without solutions,
    refused."""
    model = LearnedIK.from_checkpoint(best_checkpoint(ik_fit))
    frame = dof3_targets(ik_fit, rows=4)
    poses = torch.tensor(frame[["x", "y", "z", "roll", "pitch", "yaw"]].to_numpy())
    dh = {k: torch.tensor(frame[[f"{k}_{i}" for i in (1, 2, 3)]].to_numpy()) for k in ("a", "d", "alpha",
                                                                                         "theta_off")}
    asked, original = [], model.candidates

    def counted(poses, dh, count, reference=None, generator=None):
        asked.append(count)
        return original(poses, dh, count, reference, generator)

    model.candidates = counted
    every = solve(model, poses, dh, solutions=3)
    assert asked == [3] and every.theta.shape[:2] == (4, 3)
    solve(model, poses, dh, solutions=3, draws=7)
    assert asked[-1] == 7
    model.module.head.draws = True  # as the flow's
    try:
        solve(model, poses, dh, solutions=3)
    finally:
        del model.module.head.draws
    assert asked[-1] == 12
    with pytest.raises(ValueError, match=r"draws 2: expected a number of candidates drawn per target >= solutions"):
        solve(model, poses, dh, solutions=3, draws=2)
    with pytest.raises(ValueError, match="draws 5: the candidates drawn for solutions=K, expected a number >= K; "
                                         "pass solutions too"):
        solve(model, poses, dh, draws=5)
    for method in ("analytic", "auto"):  # refused before any path is taken
        with pytest.raises(ValueError, match="draws 1: expected a number of candidates drawn per target >= solutions"):
            solve(None, poses, dh, method=method, solutions=3, draws=1)
