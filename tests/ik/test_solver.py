"""The learned solver: a checkpoint loaded without a trainer, the learned seed, its refinement, and the poses
it accepts; every error recomputed by the 3-DOF arm's closed form."""

import math

import numpy as np
import pytest
import torch

import graphmatic_pl
from graphmatic_pl.data.features import graph_batch
from graphmatic_pl.data.graphs import ManipulatorGraphs
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.ik import LearnedIK, solve, target_frames
from graphmatic_pl.kinematics import pose_from_matrix
from graphmatic_pl.models.module import GraphMaticModule
from graphmatic_pl.run_folder import best_checkpoint
from tests.closed_form import dof3_pose, rotation_angle_deg

FIELDS = ("a", "d", "alpha", "theta_off")


def extrapolation(run, mode: str) -> dict:
    """The extrapolation samples of a tiny fit's dataset: poses, theta, theta_ref (RG) and the D-H rows."""
    folder = next((run.parents[2] / "data").glob("dof3_*"))
    graphs = ManipulatorGraphs(folder, "extrapolation", mode=mode, connectivity="neighbour", edge_features="pair",
                               orientation="rpy")
    tables = graphs.chain_tables()
    return {"pose": graphs.store["pose"].double(), "theta": graphs.store["theta"].double(),
            "theta_ref": graphs.store.get("theta_ref"), "dh": {k: tables[k][0] for k in FIELDS}}


def closed_form_errors(theta: torch.Tensor, dh: dict, pose: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    p, r = dof3_pose(theta.numpy(), float(dh["d"][0]), float(dh["a"][1]), float(dh["a"][2]))
    _, target_r = target_frames(pose)
    return (np.linalg.norm(p - pose[:, :3].numpy(), axis=-1),
            np.radians(rotation_angle_deg(r, target_r.numpy())))


def test_a_checkpoint_loads_as_lightning_loads_it(rg_fit):
    ckpt = best_checkpoint(rg_fit)
    model = LearnedIK.from_checkpoint(ckpt)
    assert model.settings == {"mode": "rg", "connectivity": "neighbour", "edge_features": "pair",
                              "orientation": "rpy", "feedback": False}
    assert model.family.name == "dof3" and model.dof == 3
    # inference products by ATen, whatever the fit trained with (measured faster without a backward pass)
    assert [c.gemm for c in model.module.modules() if hasattr(c, "gemm")] == ["aten"]
    data = extrapolation(rg_fit, "rg")
    lightning = GraphMaticModule.load_from_checkpoint(ckpt, map_location="cpu").eval()
    batch = graph_batch(data["dh"], data["pose"], data["theta_ref"], length=model.family, **model.settings)
    with torch.no_grad():
        trained = lightning(batch).reshape(-1, 3).double()  # the products the fit trained with (oneDNN or ATen)
        lightning.conv.gemm = "aten"
        expected = lightning(batch).reshape(-1, 3).double()
    predicted = model.predict(data["pose"], data["dh"], data["theta_ref"])
    torch.testing.assert_close(predicted, expected, rtol=0, atol=0)  # the same weights, the same products
    torch.testing.assert_close(predicted, trained, rtol=0, atol=1e-5)  # float32 rounding of the other products
    # on the CPU the MLPs run over blocks of rows where a batch has more than one block: the same function
    from graphmatic_pl.ik.solver import INFERENCE_CHUNK_ROWS

    assert [c.chunk_rows for c in model.module.modules() if hasattr(c, "gemm")] == [INFERENCE_CHUNK_ROWS]
    blocks = []
    model.module.conv.chunk_rows = 7
    with pytest.MonkeyPatch.context() as patch:
        import graphmatic_pl.models.conv as conv_module

        patch.setattr(conv_module, "chunked_mlp", lambda *a, f=conv_module.chunked_mlp: blocks.append(a[-1]) or f(*a))
        blocked = model.predict(data["pose"], data["dh"], data["theta_ref"])
    # phi_e's (not where it runs in bfloat16: message_precision auto on a CPU with bfloat16 products) and phi_v's
    assert blocks == ([7] if model.module.conv.message_dtype is not None else [7, 7])
    torch.testing.assert_close(blocked, expected, rtol=0, atol=1e-6)


def test_solve_reaches_the_targets_and_reports_its_errors_truthfully(rg_fit):
    model = LearnedIK.from_checkpoint(best_checkpoint(rg_fit))
    data = extrapolation(rg_fit, "rg")
    sol = solve(model, data["pose"], data["dh"], reference=data["theta_ref"], iterations=30)
    pos_err, rot_err = closed_form_errors(sol.theta, data["dh"], data["pose"])
    np.testing.assert_allclose(sol.pos_err.numpy(), pos_err, atol=1e-9)
    np.testing.assert_allclose(sol.rot_err.numpy(), rot_err, atol=1e-6)
    within = (pos_err <= 1e-3) & (rot_err <= 1e-2 + 1e-9)
    assert np.array_equal(sol.converged.numpy(), within)
    assert sol.converged.any()  # a two-epoch model is a poor seed: how often it converges is the benchmark's
    assert ((sol.theta >= 0) & (sol.theta < 2 * math.pi)).all()
    # over both attempts: the learned seed's, then theta_ref's for the targets it did not take there
    assert (sol.iterations <= 60).all() and sol.iterations.dtype == torch.long
    learned = model.predict(data["pose"], data["dh"], data["theta_ref"])
    torch.testing.assert_close(sol.start, model.limits().project(learned))


def test_refine_zero_is_the_model_alone(rg_fit):
    model = LearnedIK.from_checkpoint(best_checkpoint(rg_fit))
    data = extrapolation(rg_fit, "rg")
    sol = solve(model, data["pose"], data["dh"], reference=data["theta_ref"], iterations=0)
    assert (sol.iterations == 0).all()
    torch.testing.assert_close(sol.theta, sol.start)
    pos_err, _ = closed_form_errors(sol.theta, data["dh"], data["pose"])
    np.testing.assert_allclose(sol.pos_err.numpy(), pos_err, atol=1e-9)


def test_every_pose_layout_gives_the_same_solution(rg_fit):
    model = LearnedIK.from_checkpoint(best_checkpoint(rg_fit))
    data = extrapolation(rg_fit, "rg")
    pose, ref = data["pose"][:40], data["theta_ref"][:40]
    position, rotation = target_frames(pose)
    matrix = torch.eye(4, dtype=torch.float64).repeat(40, 1, 1)
    matrix[:, :3, :3], matrix[:, :3, 3] = rotation, position
    layouts = {"stored": pose, "rpy": pose[:, :6], "quaternion": torch.cat([pose[:, :3], pose[:, 6:]], 1),
               "matrix": matrix}
    # the same targets (the stored poses are float32: roll-pitch-yaw and quaternion agree to 1e-7), and the
    # same model input up to the float32 rounding of a converted orientation
    for name, poses in layouts.items():
        for got, want in zip(target_frames(poses), (position, rotation)):
            torch.testing.assert_close(got, want, atol=1e-6 if name == "rpy" else 1e-12, rtol=0, msg=name)
        seed = solve(model, poses, data["dh"], reference=ref, iterations=0).start
        torch.testing.assert_close(seed, model.limits().project(model.predict(pose, data["dh"], ref)), atol=1e-4,
                                   rtol=0, msg=name)
    torch.testing.assert_close(pose_from_matrix(matrix), pose, atol=1e-6, rtol=0)  # float32 data


def test_de_model_and_a_checkpoint_path(de_fit):
    ckpt = best_checkpoint(de_fit)
    data = extrapolation(de_fit, "de")
    sol = solve(str(ckpt), data["pose"][:50], data["dh"], iterations=50)
    pos_err, rot_err = closed_form_errors(sol.theta, data["dh"], data["pose"][:50])
    assert np.array_equal(sol.converged.numpy(), (pos_err <= 1e-3) & (rot_err <= 1e-2 + 1e-9))
    assert torch.isfinite(sol.pos_err).all() and torch.isfinite(sol.theta).all()
    assert graphmatic_pl.solve is solve and graphmatic_pl.LearnedIK is LearnedIK


def test_wrong_arguments_are_refused(rg_fit, de_fit, tmp_path):
    rg = LearnedIK.from_checkpoint(best_checkpoint(rg_fit))
    de = LearnedIK.from_checkpoint(best_checkpoint(de_fit))
    data = extrapolation(rg_fit, "rg")
    with pytest.raises(ValueError, match="needs theta_ref"):
        solve(rg, data["pose"], data["dh"])
    with pytest.raises(ValueError, match="takes none"):
        solve(de, data["pose"], data["dh"], reference=data["theta_ref"])
    with pytest.raises(ValueError, match="dh has 4 joints; the family 'dof3' has 3"):
        solve(de, data["pose"], {k: torch.cat([v, v[:1]]) for k, v in data["dh"].items()})
    with pytest.raises(UserInputError, match="does not exist"):
        LearnedIK.from_checkpoint(tmp_path / "none.ckpt")
    (tmp_path / "bad.ckpt").write_bytes(b"junk")
    with pytest.raises(UserInputError, match="not a readable checkpoint"):
        LearnedIK.from_checkpoint(tmp_path / "bad.ckpt")
    torch.save({"state_dict": {}}, tmp_path / "plain.ckpt")
    with pytest.raises(UserInputError, match="not a GraphMatic checkpoint"):
        LearnedIK.from_checkpoint(tmp_path / "plain.ckpt")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_solve_on_a_gpu_matches_the_cpu(rg_fit):
    data = extrapolation(rg_fit, "rg")
    cpu = solve(LearnedIK.from_checkpoint(best_checkpoint(rg_fit)), data["pose"], data["dh"], data["theta_ref"])
    gpu = solve(LearnedIK.from_checkpoint(best_checkpoint(rg_fit), map_location="cuda"), data["pose"].cuda(),
                data["dh"], data["theta_ref"].cuda())
    assert gpu.theta.device.type == "cuda"
    assert (gpu.converged.cpu() == cpu.converged).double().mean() >= 0.99


def test_restarts_solve_what_the_seed_does_not_and_keep_what_it_does(de_fit):
    model = LearnedIK.from_checkpoint(best_checkpoint(de_fit))
    data = extrapolation(de_fit, "de")
    pose = data["pose"][:120]
    once = solve(model, pose, data["dh"], iterations=20)
    again = solve(model, pose, data["dh"], iterations=20, restarts=4, seed=3)
    assert not once.converged.all()  # a two-epoch DE model: its seed misses some targets
    assert again.converged.sum() > once.converged.sum()
    kept = once.converged
    torch.testing.assert_close(again.theta[kept], once.theta[kept])  # a solved target is not touched
    assert torch.equal(again.iterations[kept], once.iterations[kept])
    assert (again.iterations[~kept] > once.iterations[~kept]).all()
    pos_err, rot_err = closed_form_errors(again.theta, data["dh"], pose)
    np.testing.assert_allclose(again.pos_err.numpy(), pos_err, atol=1e-9)
    assert np.array_equal(again.converged.numpy(), (pos_err <= 1e-3) & (rot_err <= 1e-2 + 1e-9))
    # the unconverged keep their closest attempt: never farther than the seed's refinement alone
    closeness = torch.maximum(again.pos_err / 1e-3, again.rot_err / 1e-2)
    assert (closeness <= torch.maximum(once.pos_err / 1e-3, once.rot_err / 1e-2) + 1e-12).all()
    with pytest.raises(ValueError, match="restarts -1"):
        solve(model, pose, data["dh"], restarts=-1)


def test_a_checkpoint_keeps_its_family_file(tmp_path):
    # A fit on a user's family file (a UR5 on a raised base, renamed): the checkpoint holds the family itself, so the
    # solver has the robot after the file is gone, base and tool included.
    from graphmatic_pl.kinematics import Family, load_family
    from tests.conftest import tiny_fit

    raw = load_family("ur5").to_dict()
    raw.update(name="my_arm", base={"xyz": [0.0, 0.0, 0.3], "rpy": [0.0, 0.0, 0.5]})
    family_file = tmp_path / "arm.yaml"
    import yaml

    family_file.write_text(yaml.safe_dump(raw))
    run = tiny_fit(tmp_path, f"--data.family={family_file}", "--data.samples_per_config=60",
                   "--data.validation_samples=20", "--trainer.max_epochs=1", "--model.schedule_epochs=1")
    family_file.unlink()
    model = LearnedIK.from_checkpoint(best_checkpoint(run))
    assert model.family == Family.from_dict(raw) and model.family.base is not None and model.dof == 6


def test_an_rg_solve_never_does_worse_than_refining_the_reference_it_was_given(rg_fit):
    """A seed pushed 2 rad off: wherever refining theta_ref alone converges, solve converges too, and no target it
    misses ends farther than refining theta_ref alone leaves it."""
    from graphmatic_pl.ik.refine import closeness, refine

    model = LearnedIK.from_checkpoint(best_checkpoint(rg_fit))
    with torch.no_grad():
        model.module.conv.phi_v.lins[-1].bias += 2.0  # every learned angle 2 rad off
    data = extrapolation(rg_fit, "rg")
    sol = solve(model, data["pose"], data["dh"], reference=data["theta_ref"], iterations=8)
    position, rotation = target_frames(data["pose"])
    alone = refine(data["theta_ref"].double(), position, rotation, data["dh"], model.limits(), max_iterations=8)
    assert alone.converged.float().mean() > 0.5  # theta_ref is within 10 degrees: 8 steps take most there
    assert (sol.converged | ~alone.converged).all()
    missed = ~sol.converged  # no target left farther than theta_ref alone leaves it
    assert (closeness(sol.pos_err, sol.rot_err, 1e-3, 1e-2)[missed]
            <= closeness(alone.pos_err, alone.rot_err, 1e-3, 1e-2)[missed] + 1e-12).all()
    # the learned seed alone does worse: the retry is what saved them
    seed_only = refine(model.predict(data["pose"], data["dh"], data["theta_ref"]), position, rotation, data["dh"],
                       model.limits(), max_iterations=8)
    assert seed_only.converged.sum() < sol.converged.sum()
    pos_err, _ = closed_form_errors(sol.theta, data["dh"], data["pose"])
    np.testing.assert_allclose(sol.pos_err.numpy(), pos_err, atol=1e-9)


def test_without_the_analytic_extra_auto_takes_the_learned_solver_and_analytic_is_refused(rg_fit, monkeypatch,
                                                                                          tmp_path, capsys):
    """As a clone without `pip install .[analytic]` runs: EAIK reported missing (the module's own flag)."""
    from graphmatic_pl.cli import main
    from graphmatic_pl.ik import analytic

    monkeypatch.setattr(analytic, "AVAILABLE", False)
    model = LearnedIK.from_checkpoint(best_checkpoint(rg_fit))
    data = extrapolation(rg_fit, "rg")
    sol = solve(model, data["pose"][:20], data["dh"], reference=data["theta_ref"][:20], method="auto")
    assert sol.method == "learned" and sol.converged.float().mean() > 0.9
    with pytest.raises(ValueError, match=r"method 'analytic': EAIK is not installed \(pip install"):
        solve(None, data["pose"][:2], data["dh"], method="analytic")
    # the command line: auto says what it took, analytic is one line and exit 2
    import pandas as pd

    columns = {f"{k}_{i + 1}": data["dh"][k][i].repeat(20).numpy() for i in range(3) for k in FIELDS}
    columns.update({c: data["pose"][:20, j].numpy() for j, c in enumerate(["x", "y", "z", "roll", "pitch", "yaw", "qw",
                                                                        "qx", "qy", "qz"])})
    columns.update({f"theta_ref_{i + 1}": data["theta_ref"][:20, i].numpy() for i in range(3)})
    pd.DataFrame(columns).to_parquet(tmp_path / "t.parquet")
    for method, code_expected in (("auto", 0), ("analytic", 2)):
        with pytest.raises(SystemExit) as code:
            main(["solve", "--method", method, "--ckpt_path", str(best_checkpoint(rg_fit)), "--input",
                  str(tmp_path / "t.parquet"), "--output", str(tmp_path / f"{method}.parquet")])
        assert code.value.code == code_expected
        captured = capsys.readouterr()
        if method == "auto":
            assert "--method auto took learned (EAIK is not installed" in captured.out
            assert len(pd.read_parquet(tmp_path / "auto.parquet")) == 20
        else:
            assert "EAIK is not installed" in captured.err and len(captured.err.strip().splitlines()) == 1
