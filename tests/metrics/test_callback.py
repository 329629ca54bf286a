"""Split metrics of predicted joint angles, worked out by hand on a planar arm and on the paper's families."""

import json
import math
from pathlib import Path
from types import SimpleNamespace

import lightning as L
import numpy as np
import pandas as pd
import pytest
import torch

from graphmatic_pl.data.datamodule import GraphMaticDataModule
from graphmatic_pl.kinematics import DHTable, dh_chain, load_family, pose_from_matrix
from graphmatic_pl.metrics import PoseMetrics, format_table, forward_poses, pose_metrics
from graphmatic_pl.metrics.angles import angle_mse, angle_r2, wrap_angle, wrapped_mean
from graphmatic_pl.models.module import GraphMaticModule
from tests.closed_form import dof3_pose, elementary_product, rotation_angle_deg, rpy_matrix

PLANAR = {  # two configurations of a planar 2-link arm (lengths in m)
    "config_ids": torch.tensor([4, 9]),
    "a": torch.tensor([[0.3, 0.2], [0.5, 0.5]], dtype=torch.float64),
    "d": torch.zeros(2, 2, dtype=torch.float64),
    "alpha": torch.zeros(2, 2, dtype=torch.float64),
    "theta_off": torch.zeros(2, 2, dtype=torch.float64),
    "length": torch.tensor([[0.3, 0.2], [0.5, 0.5]], dtype=torch.float64),  # U_i = a_i: reach 0.5 m and 1 m
}


def poses(theta, config_id):
    return forward_poses(torch.tensor(theta, dtype=torch.float64), torch.tensor(config_id), PLANAR)


def test_forward_poses_use_each_samples_configuration():
    out = poses([[0.0, 0.0], [0.0, 0.0], [math.pi / 2, 0.0]], [4, 9, 9])
    torch.testing.assert_close(out[:, :3], torch.tensor([[0.5, 0, 0], [1.0, 0, 0], [0, 1.0, 0]],
                                                        dtype=torch.float64), atol=1e-12, rtol=0)
    table = DHTable(*(PLANAR[k][1].numpy() for k in ("a", "d", "alpha", "theta_off")))
    theta = torch.tensor([[math.pi / 2, 0.0]], dtype=torch.float64)
    torch.testing.assert_close(out[2:], pose_from_matrix(dh_chain(table).forward_kinematics(theta).get_matrix()))


def test_metrics_by_hand():
    target = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    pred = torch.tensor([[0.0, math.pi / 2], [0.0, 0.0]])
    target_pose = poses(target.tolist(), [4, 4])
    m = pose_metrics(pred, target, target_pose, torch.tensor([4, 4]), PLANAR)
    # Sample 1: tip at (0.3, 0.2) instead of (0.5, 0): 28.28 cm; yaw off by 90 deg -> Euler 30, geodesic 90.
    assert m["pos_err_cm_max"] == pytest.approx(100 * math.hypot(0.2, 0.2))
    assert m["pos_err_cm_mean"] == pytest.approx(50 * math.hypot(0.2, 0.2))
    assert m["orn_err_deg_max"] == pytest.approx(30.0)
    assert m["geo_err_deg_max"] == pytest.approx(90.0)
    assert m["geo_err_deg_median"] == pytest.approx(45.0)
    # Reach of configuration 4: 0.3 + 0.2 = 0.5 m, so 28.28 cm is 56.57 % of it.
    assert m["pos_err_reach_pct_max"] == pytest.approx(100 * math.hypot(0.2, 0.2) / 0.5)
    # R² over all angles: targets all 0 -> SS_tot = 0; torchmetrics returns 0 there, so use a varied case.
    target = torch.tensor([[0.1, 0.2], [0.3, 0.4]])
    pred = target + torch.tensor([[0.1, 0.0], [0.0, -0.1]])
    m = pose_metrics(pred, target, poses(target.tolist(), [4, 9]), torch.tensor([4, 9]), PLANAR)
    ss_res, ss_tot = 0.02, sum((v - 0.25) ** 2 for v in (0.1, 0.2, 0.3, 0.4))
    assert m["r2"] == pytest.approx(1 - ss_res / ss_tot, rel=1e-5)


def test_perfect_prediction():
    target = torch.rand(50, 2, dtype=torch.float64) * 6
    ids = torch.tensor([4, 9] * 25)
    m = pose_metrics(target.float(), target.float(), poses(target.tolist(), ids.tolist()), ids, PLANAR)
    assert m["r2"] == pytest.approx(1.0, abs=1e-6)
    assert m["pos_err_cm_max"] < 1e-4 and m["geo_err_deg_max"] < 1e-3
    table = format_table("validation", {**m, "samples": 50})
    assert "validation: 50 samples" in table and "pos_err_cm" in table and "geo_err_deg" in table


# --- the real families, against poses worked out by hand ------------------------------------------------

def family_tables(name: str, lengths: list[list[float]]) -> dict[str, torch.Tensor]:
    fam = load_family(name)
    rows = [fam.dh_table(np.array(u)) for u in lengths]
    return {"config_ids": torch.arange(len(rows)) + 3,
            **{k: torch.tensor(np.stack([getattr(r, k) for r in rows])) for k in ("a", "d", "alpha", "theta_off")},
            "length": torch.tensor(lengths, dtype=torch.float64)}


def test_forward_poses_of_the_3_dof_family_are_the_closed_form():
    tables = family_tables("dof3", [[0.5, 0.3, 0.18], [0.42, 0.35, 0.2]])
    rng = np.random.default_rng(0)
    theta = rng.uniform(0, 2 * math.pi, (200, 3))
    ids = torch.tensor(rng.integers(3, 5, 200))
    out = forward_poses(torch.tensor(theta), ids, tables).numpy()
    for cid, (d1, a2, a3) in ((3, (0.5, 0.3, 0.18)), (4, (0.42, 0.35, 0.2))):
        mask = ids.numpy() == cid
        position, rotation = dof3_pose(theta[mask], d1, a2, a3)
        np.testing.assert_allclose(out[mask, :3], position, atol=1e-12)
        np.testing.assert_allclose(rpy_matrix(out[mask, 3:6]), rotation, atol=1e-9)
        np.testing.assert_allclose(rotation_angle_deg(quat_matrix(out[mask, 6:]), rotation), 0, atol=1e-5)


def quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], axis=-2)


@pytest.mark.parametrize("name", ["dof5", "dof6"])
def test_forward_poses_of_the_5_and_6_dof_families_are_the_elementary_product(name):
    lengths = {"dof5": [0.55, 0.33, 0.27, 0.2, 0.16], "dof6": [0.45, 0.3, 0.25, 0.2, 0.15, 0.05]}[name]
    tables = family_tables(name, [lengths])
    theta = np.random.default_rng(1).uniform(0, 2 * math.pi, (50, len(lengths)))
    out = forward_poses(torch.tensor(theta), torch.full((50,), 3), tables).numpy()
    row = {k: tables[k][0].numpy() for k in ("a", "d", "alpha", "theta_off")}
    expected = np.stack([elementary_product(t, row["a"], row["d"], row["alpha"], row["theta_off"]) for t in theta])
    np.testing.assert_allclose(out[:, :3], expected[:, :3, 3], atol=1e-12)
    np.testing.assert_allclose(rpy_matrix(out[:, 3:6]), expected[:, :3, :3], atol=1e-9)


def test_pose_metrics_of_single_joint_errors_on_the_3_dof_family():
    """Turning only joint 1 by delta moves the end effector on a circle about the base axis (chord
    2 r sin(delta / 2), r its distance from the axis) and turns it by delta; only joint 3: a circle of radius
    a_3 about joint 3's axis, again a rotation by delta."""
    d1, a2, a3 = 0.47, 0.31, 0.19
    tables = family_tables("dof3", [[d1, a2, a3]])
    rng = np.random.default_rng(2)
    theta = rng.uniform(0, 2 * math.pi, (400, 3))
    ids = torch.full((400,), 3)
    target_pose = forward_poses(torch.tensor(theta), ids, tables)
    delta = math.radians(7.0)
    position, _ = dof3_pose(theta, d1, a2, a3)
    radius = np.hypot(position[:, 0], position[:, 1])
    for joint, chord in ((0, 2 * radius * math.sin(delta / 2)), (2, np.full(400, 2 * a3 * math.sin(delta / 2)))):
        pred = theta.copy()
        pred[:, joint] += delta
        m = pose_metrics(torch.tensor(pred), torch.tensor(theta), target_pose, ids, tables)
        assert m["pos_err_cm_mean"] == pytest.approx(100 * chord.mean(), rel=1e-9)
        assert m["pos_err_cm_max"] == pytest.approx(100 * chord.max(), rel=1e-9)
        assert m["geo_err_deg_mean"] == pytest.approx(7.0, abs=1e-6)
        assert m["geo_err_deg_max"] == pytest.approx(7.0, abs=1e-6)


# --- the PoseMetrics callback -------------------------------------------------------------------------

class RecordingMetrics(PoseMetrics):
    """PoseMetrics that records the epochs at which it computed the early-stop split."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.epochs = []

    def _compute(self, trainer, pl_module, split, keep):
        if split == "early_stop":
            self.epochs.append(trainer.current_epoch)
        super()._compute(trainer, pl_module, split, keep)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    return tmp_path_factory.mktemp("callback")


def tiny_trainer(root, callback, max_epochs, mode="rg"):
    data = GraphMaticDataModule(family="dof3", root=str(root), samples_per_config=120, configs=3,
                                validation_samples=30, validation_configs=2, batch_size=64, mode=mode)
    model = GraphMaticModule(node_channels=data.num_node_features, edge_channels=data.num_edge_features,
                             hidden_units=8)
    trainer = L.Trainer(max_epochs=max_epochs, callbacks=[callback], logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=2,
                        default_root_dir=str(root))
    return trainer, model, data


def test_early_stop_metrics_follow_the_schedule(tiny_data):
    callback = RecordingMetrics(every_n_epochs=3)
    trainer, model, data = tiny_trainer(tiny_data, callback, max_epochs=5)
    trainer.fit(model, datamodule=data)
    assert callback.epochs == [0, 3, 4]  # every 3rd epoch from the first, and the last; not the sanity check
    assert "early_stop/pos_err_cm_mean" in trainer.callback_metrics
    assert "early_stop/baseline_pos_err_cm_mean" in trainer.callback_metrics
    off = RecordingMetrics(on_early_stop=False)
    trainer, model, data = tiny_trainer(tiny_data, off, max_epochs=2)
    trainer.fit(model, datamodule=data)
    assert off.epochs == []


def _grid_minimum(theta: torch.Tensor, grid: torch.Tensor, every: int = 100) -> tuple[torch.Tensor, torch.Tensor]:
    """Per column of ``theta`` (n, k), the least sum of squared wrapped differences over the points of ``grid``
    (even steps, ascending) and its point: the whole grid's minimum, evaluated only where it can be. The cost
    changes by at most 2 n pi per radian (n angles, each |wrap| <= pi), so the grid's best point, less than a step
    of the grid of every ``every``-th point above one of those, gives it a cost at most 2 n pi steps above that
    grid's least cost; the points within ``every`` of each such one hold the best."""
    n, coarse = theta.shape[0], torch.arange(0, len(grid), every)
    bound = 2 * n * math.pi * float(grid[every] - grid[0])
    values, points = [], []
    for j in range(theta.shape[1]):
        cost = (wrap_angle(theta[:, j:j + 1] - grid[coarse]) ** 2).sum(0)
        near = coarse[cost <= cost.min() + bound]
        index = (near[:, None] + torch.arange(-every, every + 1)).flatten().clamp(0, len(grid) - 1).unique()
        cost = (wrap_angle(theta[:, j:j + 1] - grid[index]) ** 2).sum(0)
        values.append(cost.min())
        points.append(grid[index[cost.argmin()]])
    return torch.stack(values), torch.stack(points)


def test_test_writes_predictions_and_merges_metrics(tiny_data, tmp_path):
    callback = PoseMetrics()
    trainer, model, data = tiny_trainer(tiny_data, callback, max_epochs=1, mode="de")
    trainer.fit(model, datamodule=data)
    folder = Path(trainer.log_dir)
    (folder / "metrics.json").write_text(json.dumps({"validation": {"r2": 0.5}}))
    data.hparams.test_split = "extrapolation"
    trainer.test(model, datamodule=data, verbose=False)
    merged = json.loads((folder / "metrics.json").read_text())
    assert merged["validation"] == {"r2": 0.5} and merged["extrapolation"]["samples"] == 120
    frame = pd.read_parquet(folder / "predictions.parquet")
    assert len(frame) == 120 and "theta_ref_1" not in frame  # DE: no reference
    # DE baselines: the training split's arithmetic mean (paper's measure) and its least-squares constant on
    # the circle (wrapped measure), the same for every sample; brute force over a 0.001 deg grid.
    train = data.graphs("train").store["theta"][data._indices["train"]].double()
    np.testing.assert_allclose(frame[[f"theta_baseline_{i}" for i in (1, 2, 3)]].to_numpy(),
                               train.mean(0).expand(120, -1).numpy(), atol=1e-12)
    found = frame[[f"theta_baseline_wrapped_{i}" for i in (1, 2, 3)]].to_numpy()[0]
    grid = torch.deg2rad(torch.arange(0, 360, 0.001, dtype=torch.float64))
    np.testing.assert_allclose(found, _grid_minimum(train, grid)[1].numpy(), atol=math.radians(0.002))
    (folder / "metrics.json").write_text("{not json")
    trainer.test(model, datamodule=data, verbose=False)
    assert list(json.loads((folder / "metrics.json").read_text())) == ["extrapolation"]  # damaged: replaced


def test_gathered_predictions_drop_repeated_samples():
    callback = PoseMetrics()

    def batch(samples):
        n = len(samples)
        ids = torch.tensor(samples)
        return SimpleNamespace(num_graphs=n, sample=ids, config_id=torch.zeros(n, dtype=torch.long),
                               y=ids.repeat_interleave(3).float(), pose=torch.zeros(n, 10),
                               x=torch.zeros(3 * n, 8), theta_ref=torch.zeros(3 * n))

    for samples in ([5, 1, 3], [3, 9], [1]):  # a distributed sampler repeats samples to even out ranks
        b = batch(samples)
        callback._collect(b.y, b, reference=True)
    module = SimpleNamespace(trainer=SimpleNamespace(world_size=1))
    data = callback._gathered(module)
    assert data["sample"].tolist() == [1, 3, 5, 9]
    assert data["pred"][:, 0].tolist() == [1.0, 3.0, 5.0, 9.0] and data["ref"].shape == (4, 3)


def test_wrapped_mean_by_hand():
    theta = torch.deg2rad(torch.tensor([[350.0, 90.0], [10.0, 180.0], [0.0, 270.0]], dtype=torch.float64))
    mean = wrapped_mean(theta[:, :1]).item()  # 0 deg: across the cut, where the arithmetic mean is 120 deg
    assert min(mean, 2 * math.pi - mean) < 1e-12 and 0 <= mean < 2 * math.pi
    assert math.degrees(wrapped_mean(theta[:2, 1:]).item()) == pytest.approx(135.0)
    assert math.degrees(wrapped_mean(theta[:, 1:]).item()) == pytest.approx(180.0)
    # Not the circular mean: for 0, 0, 0 and 120 deg, atan2(mean sin, mean cos) = 19.1 deg, the squared arc's
    # minimum is the plain mean of the unwrapped angles, 30 deg.
    skewed = torch.deg2rad(torch.tensor([[0.0], [0.0], [0.0], [120.0]], dtype=torch.float64))
    assert math.degrees(wrapped_mean(skewed).item()) == pytest.approx(30.0)


@pytest.mark.parametrize("seed", range(20))
def test_wrapped_mean_is_the_brute_force_minimum(seed):
    g = torch.Generator().manual_seed(seed)
    n = int(torch.randint(1, 30, (1,), generator=g))
    theta = torch.remainder(torch.randn(n, 2, generator=g, dtype=torch.float64) * (seed % 4 + 0.3), 2 * math.pi)
    grid = torch.linspace(0, 2 * math.pi, 720_001, dtype=torch.float64)
    found = wrapped_mean(theta)
    least = _grid_minimum(theta, grid)[0]
    for j in range(2):
        at = (wrap_angle(theta[:, j] - found[j]) ** 2).sum()
        assert least[j] - 1e-9 <= at <= least[j] + 1e-12  # the grid cannot beat the exact minimum


def test_angle_measures_by_hand():
    target = torch.deg2rad(torch.tensor([[359.0, 10.0], [1.0, 30.0]], dtype=torch.float64))
    pred = torch.deg2rad(torch.tensor([[1.0, 10.0], [359.0, 30.0]], dtype=torch.float64))
    # Paper's measure: 358 deg apart twice; wrapped: 2 deg apart twice.
    assert angle_mse(pred, target) == pytest.approx(2 * math.radians(358.0) ** 2 / 4)
    assert angle_mse(pred, target, wrapped=True) == pytest.approx(2 * math.radians(2.0) ** 2 / 4)
    # Wrapped R²: SS_tot about the pooled least-squares constant on the circle of 359, 1, 10, 30 deg: the plain
    # mean of -1, 1, 10, 30 = 10 deg, so SS_tot = 11² + 9² + 0 + 20² deg².
    ss_tot = math.radians(1.0) ** 2 * (11 ** 2 + 9 ** 2 + 0 + 20 ** 2)
    assert angle_r2(pred, target, wrapped=True) == pytest.approx(1 - 2 * math.radians(2.0) ** 2 / ss_tot)


def test_de_baselines_are_the_best_constants_of_their_measures(tiny_data):
    # On the training distribution a baseline's R² is about 0 under its own measure: the early-stop split is
    # drawn from the training configurations. (The circular mean scored with the plain MSE gave -1.3 here.)
    callback = PoseMetrics()
    trainer, model, data = tiny_trainer(tiny_data, callback, max_epochs=1, mode="de")
    trainer.fit(model, datamodule=data)
    data.hparams.test_split = "early_stop"
    trainer.test(model, datamodule=data, verbose=False)
    m = callback.results["early_stop"]
    assert abs(m["baseline_r2"]) < 0.05 and abs(m["baseline_r2_wrapped"]) < 0.15
