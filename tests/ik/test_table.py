"""``python -m graphmatic_pl solve``: Parquet in, Parquet out, the columns it needs, and one line for bad input."""

import math

import numpy as np
import pandas as pd

from graphmatic_pl.ik import LearnedIK
from graphmatic_pl.ik.table import output_columns, solve_table
from graphmatic_pl.run_folder import best_checkpoint
from tests.closed_form import dof3_pose, rotation_angle_deg, rpy_matrix
from tests.conftest import run_main


def targets(run, with_reference: bool, rows: int = 80) -> pd.DataFrame:
    """Rows of the fit's extrapolation file (a dataset file as it is), with theta_ref as an RG user has it."""
    folder = next((run.parents[2] / "data").glob("dof3_*"))
    frame = pd.read_parquet(folder / "config_02.parquet").head(rows).reset_index(drop=True)
    if with_reference:
        noise = np.random.default_rng(0).uniform(-10, 10, (rows, 3))
        for i in range(3):
            frame[f"theta_ref_{i + 1}"] = frame[f"theta_{i + 1}"] + np.radians(noise[:, i])
    return frame


def test_solve_writes_angles_that_reach_the_targets(rg_fit, tmp_path, capsys):
    frame = targets(rg_fit, with_reference=True)
    frame["label"] = [f"target {k}" for k in range(len(frame))]  # carried over
    frame.loc[3, ["x", "y", "z"]] = [4.0, 3.0, 2.0]  # 5.4 m away: out of reach of a 1 m arm
    frame.to_parquet(tmp_path / "targets.parquet")
    code, _, out = run_main(["solve", "--ckpt_path", str(best_checkpoint(rg_fit)), "--input",
                        str(tmp_path / "targets.parquet"), "--output", str(tmp_path / "solutions.parquet"),
                        "--refine", "40"], capsys)
    assert code == 0 and "within 1 mm and 0.01 rad" in out
    solved = pd.read_parquet(tmp_path / "solutions.parquet")
    assert list(solved.columns[-len(output_columns(3)):]) == output_columns(3)
    assert list(solved["label"]) == list(frame["label"])
    np.testing.assert_array_equal(solved["theta_1_input"], frame["theta_1"])  # the dataset's own angles kept
    theta = solved[["theta_1", "theta_2", "theta_3"]].to_numpy()
    assert ((theta >= 0) & (theta < 2 * math.pi)).all()
    p, r = dof3_pose(theta, frame["d_1"][0], frame["a_2"][0], frame["a_3"][0])
    pos_mm = np.linalg.norm(p - frame[["x", "y", "z"]].to_numpy(), axis=1) * 1000
    rot = np.radians(rotation_angle_deg(r, rpy_matrix(frame[["roll", "pitch", "yaw"]].to_numpy())))
    np.testing.assert_allclose(solved["pos_err_mm"], pos_mm, atol=1e-6)
    np.testing.assert_allclose(solved["rot_err_rad"], rot, atol=1e-6)
    assert (solved["converged"] == ((pos_mm <= 1) & (rot <= 0.01 + 1e-9))).all()
    # an RG model's targets the learned seed misses are refined from theta_ref too: up to 2 x 40 iterations
    assert solved["converged"].dtype == bool and (solved["iterations"] <= 80).all()
    assert not solved["converged"][3] and np.isfinite(solved.loc[3, ["theta_1", "pos_err_mm", "rot_err_rad"]]).all()
    assert solved["pos_err_mm"][3] > 4000


def test_the_bare_lookup_uses_the_most_recent_fit_and_a_run_folder_its_best(rg_fit, tmp_path, capsys):
    targets(rg_fit, with_reference=True).to_parquet(tmp_path / "t.parquet")
    runs = rg_fit.parents[1]
    code, _, out = run_main(["solve", "--runs", str(runs), "--input", str(tmp_path / "t.parquet"), "--output",
                        str(tmp_path / "a.parquet"), "--quiet"], capsys)
    assert code == 0 and f"using checkpoint {best_checkpoint(rg_fit)}" in out
    code, _, _ = run_main(["solve", "--ckpt_path", str(rg_fit), "--input", str(tmp_path / "t.parquet"), "--output",
                      str(tmp_path / "b.parquet"), "--quiet"], capsys)
    assert code == 0
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "a.parquet"), pd.read_parquet(tmp_path / "b.parquet"))


def test_quaternion_only_and_a_de_model(de_fit, tmp_path):
    frame = targets(de_fit, with_reference=False).drop(columns=["roll", "pitch", "yaw"])
    model = LearnedIK.from_checkpoint(best_checkpoint(de_fit))
    import pyarrow as pa

    solved = solve_table(model, pa.Table.from_pandas(frame), iterations=30, batch_size=7).to_pandas()
    assert len(solved) == len(frame) and np.isfinite(solved["pos_err_mm"]).all()
    whole = solve_table(model, pa.Table.from_pandas(frame), iterations=30).to_pandas()
    # batches change nothing but the float32 rounding of the model's products
    pd.testing.assert_frame_equal(solved, whole, check_exact=False, atol=1e-4, rtol=0)


def test_bad_input_is_one_line_and_writes_nothing(rg_fit, tmp_path, capsys):
    ckpt = str(best_checkpoint(rg_fit))
    good = targets(rg_fit, with_reference=True)
    (tmp_path / "text.parquet").write_text("x,y,z\n1,2,3\n")
    good.drop(columns=["theta_ref_2"]).to_parquet(tmp_path / "no_ref.parquet")
    good.drop(columns=["x"]).to_parquet(tmp_path / "no_x.parquet")
    good.drop(columns=["roll", "pitch", "yaw", "qw", "qx", "qy", "qz"]).to_parquet(tmp_path / "no_orientation.parquet")
    wider = good.copy()
    for k in ("a", "d", "alpha", "theta_off"):
        wider[f"{k}_4"] = 0.1
    wider.to_parquet(tmp_path / "four.parquet")
    nan = good.copy()
    nan.loc[5, "y"] = np.nan
    nan.to_parquet(tmp_path / "nan.parquet")
    text = good.copy()
    text["z"] = "high"
    text.to_parquet(tmp_path / "text_column.parquet")
    good.to_parquet(tmp_path / "good.parquet")
    cases = [
        ("text.parquet", [], "is not a readable Parquet file"),
        ("missing.parquet", [], "does not exist"),
        ("no_ref.parquet", [], "missing column theta_ref_2 (an RG model needs the reference angles theta_ref_i)"),
        ("no_x.parquet", [], "missing column x"),
        ("no_orientation.parquet", [], "no orientation: expected the columns roll, pitch, yaw or qw, qx, qy, qz"),
        ("four.parquet", [], "D-H columns of 4 joints (a_1 .. a_4); the family 'dof3' has 3"),
        ("nan.parquet", [], "column y has a value that is not a finite number (row 5)"),
        ("text_column.parquet", [], "expected numbers"),
        ("good.parquet", ["--refine", "-1"], "--iterations and --restarts must be >= 0"),
        ("good.parquet", ["--pos-tol", "0"], "--pos-tol and --rot-tol must be finite numbers > 0"),
        ("good.parquet", ["--device", "tpu"], "--device 'tpu'"),
    ]
    for name, extra, fragment in cases:
        out = tmp_path / "out.parquet"
        code, line, _ = run_main(["solve", "--ckpt_path", ckpt, "--input", str(tmp_path / name), "--output", str(out),
                             *extra], capsys)
        assert code == 2 and fragment in line, (name, line)
        assert not out.exists() and not list(tmp_path.glob(".out.parquet*")), name
    for args, fragment in (
            (["--ckpt_path", str(tmp_path / "none.ckpt")], "--ckpt_path"),
            (["--ckpt_path", ckpt, "--output", str(tmp_path / "good.parquet")], "is the input file"),
            (["--ckpt_path", ckpt, "--output", str(tmp_path / "no" / "out.parquet")], "does not exist"),
            (["--runs", str(tmp_path / "empty")], "no --ckpt_path and no checkpoint under")):
        argv = ["solve", "--input", str(tmp_path / "good.parquet"), "--output", str(tmp_path / "out.parquet"), *args]
        code, line, _ = run_main(argv, capsys)
        assert code == 2 and fragment in line and line.count("\n") == 0, line


def test_robot_frame_targets_give_the_chain_frames_angles(rg_fit):
    # The quickstart model on a dof3 family mounted on a tilted, raised base and carrying a tool: targets given as
    # the tool's pose in the robot frame (base T tool, by hand) are solved as the chain-frame ones, and the errors
    # are the tool's.
    import torch

    from graphmatic_pl.kinematics import Family
    from graphmatic_pl.kinematics.family import DHTable, transform_matrix
    from graphmatic_pl.kinematics.urdf import robot_frames

    model = LearnedIK.from_checkpoint(best_checkpoint(rg_fit))
    base, tool = ((0.1, -0.2, 0.5), (0.3, 0.1, -0.4)), ((0.0, 0.05, 0.12), (0.2, -0.3, 0.1))
    model.family = Family.from_dict({**model.family.to_dict(), "base": {"xyz": list(base[0]), "rpy": list(base[1])},
                                     "tool": {"xyz": list(tool[0]), "rpy": list(tool[1])}})
    chain = targets(rg_fit, with_reference=True, rows=40)
    table = DHTable(**{k: chain.loc[0, [f"{k}_{i}" for i in (1, 2, 3)]].to_numpy(float) for k in
                       ("a", "d", "alpha", "theta_off")})
    truth = torch.tensor(chain[["theta_1", "theta_2", "theta_3"]].to_numpy(), dtype=torch.float64)
    tip = robot_frames(model.family, table, truth)[:, -1].numpy()
    assert np.allclose(tip, transform_matrix(*base) @ robot_frames(Family.from_dict(
        {k: v for k, v in model.family.to_dict().items() if k not in ("base", "tool")}), table, truth)[:, -1].numpy()
        @ transform_matrix(*tool), atol=1e-12)
    robot = chain.drop(columns=["roll", "pitch", "yaw"]).copy()
    robot[["x", "y", "z"]] = tip[:, :3, 3]
    quaternion = pd.DataFrame(np.stack([_quaternion(m) for m in tip[:, :3, :3]]), columns=["qw", "qx", "qy", "qz"])
    robot[["qw", "qx", "qy", "qz"]] = quaternion.to_numpy()
    import pyarrow as pa

    # the chain's tolerances that keep the tool's: half the position's, and the rotation's that moves the tool
    # (0.13 m from the flange) by at most the other half
    reach = np.linalg.norm(tool[0])
    plain = solve_table(model, pa.Table.from_pandas(chain.drop(columns=["roll", "pitch", "yaw"])), iterations=30,
                        pos_tol=0.5e-3, rot_tol=min(1e-2, 1e-3 / (2 * reach)))
    mounted = solve_table(model, pa.Table.from_pandas(robot), iterations=30, frame="robot")
    angles = [f"theta_{i}" for i in (1, 2, 3)]
    np.testing.assert_allclose(mounted.select(angles).to_pandas().to_numpy(),
                               plain.select(angles).to_pandas().to_numpy(), atol=1e-6)
    solved = torch.tensor(mounted.select(angles).to_pandas().to_numpy(), dtype=torch.float64)
    reached = robot_frames(model.family, table, solved)[:, -1].numpy()
    pos_mm = np.linalg.norm(reached[:, :3, 3] - tip[:, :3, 3], axis=1) * 1000
    np.testing.assert_allclose(mounted.column("pos_err_mm").to_numpy(), pos_mm, atol=1e-6)
    rot = mounted.column("rot_err_rad").to_numpy()
    converged = mounted.column("converged").to_numpy()
    assert (converged == ((pos_mm <= 1) & (rot <= 0.01))).all()
    # wherever the chain met its tighter tolerances the tool meets the asked ones (the bound), and the 3-DOF arm
    # reaches most of its targets (those of a dataset file, so reachable)
    assert converged[plain.column("converged").to_numpy()].all() and converged.mean() > 0.5


def _quaternion(rot: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix, w >= 0 (Shepperd's method, written out for the test)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return np.array([w, x, y, z]) * (1 if w >= 0 else -1)


def test_frame_robot_on_the_command_line(rg_fit, tmp_path, capsys):
    # the quickstart's dof3 family has no base or tool: its robot frames are its chain's, and so are the solutions
    targets(rg_fit, with_reference=True, rows=20).to_parquet(tmp_path / "targets.parquet")
    outputs = {}
    for frame in ("chain", "robot"):
        code, _, _ = run_main(["solve", "--ckpt_path", str(rg_fit), "--input", str(tmp_path / "targets.parquet"),
                          "--output", str(tmp_path / f"{frame}.parquet"), "--frame", frame, "--quiet"], capsys)
        assert code == 0
        outputs[frame] = pd.read_parquet(tmp_path / f"{frame}.parquet")
    pd.testing.assert_frame_equal(outputs["chain"], outputs["robot"])
    code, err, _ = run_main(["solve", "--ckpt_path", str(rg_fit), "--input", str(tmp_path / "targets.parquet"),
                        "--output", str(tmp_path / "x.parquet"), "--frame", "world"], capsys)
    assert code == 2 and "--frame" in err and not (tmp_path / "x.parquet").exists()
