"""The generative heads (model.head): their losses against values worked out apart, candidates, bad settings."""

import math

import numpy as np
import pytest
import torch
from scipy.stats import vonmises
from torch_geometric.data import Batch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.heads import HypothesesHead, VonMisesHead, fk_errors, output_head, wta_weights
from graphmatic_pl.models.module import GraphMaticModule
from tests.closed_form import dof3_pose


def batch_of(theta: np.ndarray, d1=0.5, a2=0.3, a3=0.2) -> Batch:
    """B graphs of the 3-DOF arm (no edges needed by the heads): y, pose (x, y, z, rpy, quaternion), dh."""
    from scipy.spatial.transform import Rotation

    p, r = dof3_pose(theta, d1, a2, a3)
    q = Rotation.from_matrix(r).as_quat()  # x, y, z, w
    pose = np.concatenate([p, np.zeros((len(p), 3)), q[:, [3, 0, 1, 2]]], axis=1)
    dh = np.zeros((len(p), 3, 4))
    dh[:, :, 0] = [0, a2, a3]
    dh[:, :, 1] = [d1, 0, 0]
    dh[:, :, 2] = [math.pi / 2, 0, 0]
    dh[:, :, 3] = [0, math.pi / 2, 0]
    batch = Batch(y=torch.tensor(theta.reshape(-1)), pose=torch.tensor(pose), dh=torch.tensor(dh))
    batch.num_graphs = len(p)
    return batch


def test_relaxed_winner_takes_all_weights():
    errors = torch.tensor([[0.3, 0.1, 0.5, 0.2], [1.0, 2.0, 3.0, 0.5]])
    weights = wta_weights(errors, epsilon=0.06)
    np.testing.assert_allclose(weights.numpy(), [[0.02, 0.94, 0.02, 0.02], [0.02, 0.02, 0.02, 0.94]], rtol=1e-6)
    assert wta_weights(torch.tensor([[0.7]])).tolist() == [[1.0]]


def test_wta_loss_is_the_winners_mse_plus_the_relaxed_rest():
    theta = np.array([[0.1, 0.2, 0.3], [1.0, 2.0, 3.0]])
    batch = batch_of(theta)
    head = HypothesesHead(2)
    # per node: hypothesis 0 the true (sin, cos), hypothesis 1 the true angle + 0.5 rad
    rows = theta.reshape(-1)
    output = torch.tensor(np.stack([np.sin(rows), np.cos(rows), np.sin(rows + 0.5), np.cos(rows + 0.5)], axis=1))
    # hypothesis 1's MSE per graph: mean over joints and (sin, cos) of the squared chord, 2 (1 - cos 0.5) / 2
    miss = 1 - math.cos(0.5)
    expected = 0.05 * miss  # the winner (0) is exact; the other takes epsilon / (K - 1) = 0.05
    assert head.angle_term(output, batch).item() == pytest.approx(expected, rel=1e-9)
    theta_k, weights = head.candidates(output, batch)
    assert weights is None and theta_k.shape == (2, 2, 3)
    np.testing.assert_allclose(np.cos(theta_k[:, 0].numpy() - theta), 1.0, atol=1e-12)
    # FK-closest candidate: the exact one; its FK error is zero, the other's is not
    errors = fk_errors(theta_k, batch)
    assert errors[:, 0].abs().max() < 1e-20 and (errors[:, 1] > 1e-3).all()
    np.testing.assert_allclose(np.cos(head.select(output, batch).numpy() - theta), 1.0, atol=1e-12)


def test_von_mises_likelihood_matches_scipy():
    theta = np.array([[0.1, 0.2, 0.3], [1.0, 2.0, 3.0]])
    batch = batch_of(theta)
    head = VonMisesHead(2)
    rng = np.random.default_rng(0)
    raw = rng.normal(size=(6, 2, 4))  # per node, component: sin, cos, raw kappa, logit
    output = torch.tensor(raw.reshape(6, 8))
    mean = np.arctan2(raw[..., 0], raw[..., 1]).reshape(2, 3, 2)
    kappa = (np.log1p(np.exp(raw[..., 2])) + 0.01).reshape(2, 3, 2)
    logits = raw[..., 3].reshape(2, 3, 2).mean(1)
    log_weights = logits - np.log(np.exp(logits).sum(-1, keepdims=True))
    nll = 0.0
    for b in range(2):
        per = [log_weights[b, k] + sum(vonmises.logpdf(theta[b, j], kappa[b, j, k], loc=mean[b, j, k])
                                       for j in range(3)) for k in range(2)]
        nll -= np.logaddexp(*per)
    assert head.angle_term(output, batch).item() == pytest.approx(nll / 2 / 3, rel=1e-9)
    candidates, weights = head.candidates(output, batch)
    assert (weights[:, 0] >= weights[:, 1]).all()  # most probable first
    order = np.argsort(-log_weights, axis=1)
    for b in range(2):
        np.testing.assert_allclose(np.cos(candidates[b].numpy() - mean[b].T[order[b]]), 1.0, atol=1e-12)


def test_draws_beyond_the_hypotheses_are_seeded_and_keep_the_candidates_first():
    theta = np.array([[0.1, 0.2, 0.3], [1.0, 2.0, 3.0]])
    batch = batch_of(theta)
    for head in (HypothesesHead(3), VonMisesHead(3)):
        output = torch.randn(6, head.channels, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
        first = head.sample(output, batch, 10, torch.Generator().manual_seed(5))
        again = head.sample(output, batch, 10, torch.Generator().manual_seed(5))
        assert first.shape == (2, 10, 3) and torch.equal(first, again)
        assert torch.equal(first[:, :3], head.candidates(output, batch)[0])


def test_bad_head_settings_are_refused():
    with pytest.raises(UserInputError, match="model.head 'cvae': expected one of single, wta, von_mises, flow"):
        output_head("cvae", 4, "sincos")
    with pytest.raises(UserInputError, match="model.hypotheses 0: expected >= 1"):
        output_head("wta", 0, "sincos")
    with pytest.raises(UserInputError, match="set model.target sincos"):
        GraphMaticModule(head="wta", hypotheses=4, target="angle")
    with pytest.raises(UserInputError, match="the single head returns one configuration"):
        GraphMaticModule(hypotheses=4)
    with pytest.raises(UserInputError, match="it takes one round and no feedback"):
        GraphMaticModule(node_channels=14, head="wta", hypotheses=4, target="sincos", feedback=True)
    module = GraphMaticModule(node_channels=7, head="von_mises", hypotheses=5, target="sincos")
    assert module.conv.out_channels == 20  # 4 numbers per node and component


@pytest.mark.parametrize(("name", "family", "head", "hypotheses"),
                         [("ours-ik-3", "dof3", "wta", 8), ("ours-ik-5", "dof5", "flow", 16),
                          ("ours-ik-6", "dof6", "flow", 32)])
def test_the_recommended_generative_configs_resolve(name, family, head, hypotheses):
    from tests.conftest import resolved_config

    config = resolved_config(name)
    assert config["data"]["family"] == family and config["data"]["mode"] == "de"
    model = config["model"]
    assert (model["head"], model["hypotheses"]) == (head, hypotheses) and model["angle_loss"] > 0


def test_the_flow_head_is_a_conditional_density_on_the_torus():
    pytest.importorskip("zuko")
    theta = np.array([[0.1, 0.2, 6.0], [1.0, 2.0, 3.0]])
    batch = batch_of(theta)
    module = GraphMaticModule(node_channels=7, head="flow", hypotheses=6, target="sincos", joints=3)
    head = module.head
    output = torch.randn(6, head.channels, generator=torch.Generator().manual_seed(0))
    flow = head._flow(output, batch)
    wrapped = torch.tensor(theta, dtype=torch.float32)
    wrapped = torch.remainder(wrapped + math.pi, 2 * math.pi) - math.pi
    assert head.angle_term(output, batch).item() == pytest.approx(-flow.log_prob(wrapped).mean().item() / 3)
    # a full turn does not change the density: theta and theta - 2 pi score alike
    batch.y = batch.y - 2 * math.pi
    assert head.angle_term(output, batch).item() == pytest.approx(-flow.log_prob(wrapped).mean().item() / 3,
                                                                  rel=1e-5)
    candidates, _ = head.candidates(output, batch)
    assert candidates.shape == (2, 6, 3) and ((candidates >= 0) & (candidates < 2 * math.pi)).all()
    assert torch.equal(candidates, head.candidates(output, batch)[0])  # reproducible
    parts = head.objective(output.requires_grad_(), batch, {"angle_loss": 1.0, "pose_loss": 1.0})
    sum(parts.values()).backward()
    assert output.grad.abs().sum() > 0 and any(p.grad is not None for p in module.head_network.parameters())
    with pytest.raises(UserInputError, match="it needs model.joints"):
        GraphMaticModule(node_channels=7, head="flow", hypotheses=6, target="sincos")


def test_the_flow_samples_in_the_passes_it_is_given():
    """`model.flow_passes`: zuko's passes per transform (one per joint by default, 2 for a coupling flow); sampling
    calls each transform's network that many times, and the samples are still the exact inverse of the noise."""
    pytest.importorskip("zuko")
    batch = batch_of(np.array([[0.1, 0.2, 6.0], [1.0, 2.0, 3.0]]))
    output = torch.randn(6, 8, generator=torch.Generator().manual_seed(0))
    for passes, calls in ((None, 3), (2, 2), (1, 1)):
        module = GraphMaticModule(node_channels=7, head="flow", hypotheses=5, target="sincos", joints=3,
                                  flow_passes=passes)
        flow = module.head._flow(output, batch)
        transforms = list(module.head_network.transform.transforms)
        assert [t.passes for t in transforms] == [calls] * 3
        counted = []
        for t in transforms:
            t.hyper.register_forward_hook(lambda *_, seen=counted: seen.append(1))
        with torch.no_grad():
            noise = flow.base.sample((5,))
            theta = flow.transform.inv(noise)
        assert len(counted) == 3 * calls
        torch.testing.assert_close(flow.transform(theta), noise, rtol=0, atol=1e-4)
    for passes in (0, 4):
        with pytest.raises(UserInputError, match=f"model.flow_passes {passes}: expected 1 to the 3 joints"):
            GraphMaticModule(node_channels=7, head="flow", hypotheses=5, target="sincos", joints=3,
                             flow_passes=passes)
    with pytest.raises(UserInputError, match="only the flow head samples in passes"):
        GraphMaticModule(node_channels=7, head="wta", hypotheses=5, target="sincos", flow_passes=2)


def test_the_flow_has_the_transforms_and_width_it_is_given():
    """`model.flow_transforms` and `model.flow_hidden`: zuko's transforms and the width of each transform's two
    hidden layers (3 and 64 by default, the sizes of every flow before the options); the parameters counted by
    hand from the MADE layers' shapes; each option refused on another head and below 1."""
    pytest.importorskip("zuko")
    for transforms, hidden in ((3, 64), (5, 32)):
        module = GraphMaticModule(node_channels=7, head="flow", hypotheses=5, target="sincos", joints=3,
                                  flow_transforms=transforms, flow_hidden=hidden)
        layers = list(module.head_network.transform.transforms)
        assert len(layers) == transforms
        for t in layers:
            linear = [m for m in t.hyper.modules() if isinstance(m, torch.nn.Linear)]
            # in: 3 joints + 3 x 8 context channels; out: per joint an 8-bin circular spline's 8 widths, 8 heights
            # and 7 free derivatives
            assert [m.in_features for m in linear] == [3 + 3 * 8, hidden, hidden]
            assert [m.out_features for m in linear] == [hidden, hidden, 3 * (8 + 8 + 7)]
    for key in ("flow_transforms", "flow_hidden"):
        with pytest.raises(UserInputError, match=f"model.{key} 0: expected >= 1"):
            GraphMaticModule(node_channels=7, head="flow", hypotheses=5, target="sincos", joints=3, **{key: 0})
        with pytest.raises(UserInputError, match=f"model.{key} 7: only the flow head has it"):
            GraphMaticModule(node_channels=7, head="wta", hypotheses=5, target="sincos", **{key: 7})


def test_solution_weights_are_the_arms_volume_factor_by_finite_differences_and_scale_free():
    """`model.balance_solutions`' weights: sqrt(det(J~^T J~)) of the 6 x 3 Jacobian worked out by central
    differences of the closed-form 3-DOF forward kinematics (the position, and the rotation's increment R' R^T),
    the linear rows over the arm's reach (d1 + a2 + a3), over their mean; the same for the arm scaled by 2; and the
    weighted angle term is the weighted mean of the per-graph terms (the von Mises head, its terms by hand)."""
    from scipy.spatial.transform import Rotation

    from graphmatic_pl.models.heads import solution_weights

    theta = np.random.default_rng(3).uniform(-math.pi, math.pi, (40, 3))
    h = 1e-6
    volumes = []
    for row in theta:
        columns = []
        for j in range(3):
            up, down = row.copy(), row.copy()
            up[j] += h
            down[j] -= h
            (p_up,), (r_up,) = dof3_pose(up[None], 0.5, 0.3, 0.2)
            (p_down,), (r_down,) = dof3_pose(down[None], 0.5, 0.3, 0.2)
            linear = (p_up - p_down) / (2 * h) / (0.5 + 0.3 + 0.2)
            angular = Rotation.from_matrix(r_up @ r_down.T).as_rotvec() / (2 * h)
            columns.append(np.concatenate([linear, angular]))
        jac = np.stack(columns, axis=1)
        volumes.append(math.sqrt(np.linalg.det(jac.T @ jac)))
    expected = np.array(volumes) / np.mean(volumes)
    np.testing.assert_allclose(solution_weights(batch_of(theta)).numpy(), expected, rtol=1e-6)
    np.testing.assert_allclose(solution_weights(batch_of(theta, d1=1.0, a2=0.6, a3=0.4)).numpy(), expected,
                               rtol=1e-6)
    # the weighted angle term
    batch = batch_of(theta[:4])
    head = VonMisesHead(2)
    output = torch.randn(12, 8, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    per_graph = torch.stack([head.angle_term(output[3 * b:3 * b + 3], batch_of(theta[b:b + 1])) for b in range(4)])
    weights = torch.tensor([0.5, 1.0, 2.0, 0.5], dtype=torch.float64)
    assert head.angle_term(output, batch, weights).item() == pytest.approx(
        float((per_graph * weights).sum() / weights.sum()), rel=1e-12)
    assert head.angle_term(output, batch).item() == pytest.approx(float(per_graph.mean()), rel=1e-12)


def test_solution_weights_of_a_redundant_arm_are_its_coarea_factor():
    """A 7-joint arm (panda): the weight is sqrt(det(J~ J~^T)) (the 6 x 6 Gram matrix; J~^T J~ is singular there),
    worked out by NumPy from the package's Jacobian; positive for generic angles."""
    from graphmatic_pl.kinematics import load_family
    from graphmatic_pl.kinematics.jacobian import dh_kinematics
    from graphmatic_pl.models.heads import solution_weights

    fam = load_family("panda")
    rows = {k: torch.tensor([getattr(j, k) if k in ("alpha", "theta_off") else getattr(j, k)[0]
                             for j in fam.joints], dtype=torch.float64) for k in ("a", "d", "alpha", "theta_off")}
    theta = torch.tensor(np.random.default_rng(5).uniform(-1.5, 1.5, (8, 7)))
    dh = torch.stack([rows[k].expand(8, 7) for k in ("a", "d", "alpha", "theta_off")], dim=-1)
    batch = Batch(y=theta.reshape(-1), dh=dh)
    batch.num_graphs = 8
    _, _, jac = dh_kinematics(theta, **rows)
    jac = jac.numpy().copy()
    jac[:, :3] /= float((rows["a"].abs() + rows["d"].abs()).sum())
    volume = np.sqrt(np.linalg.det(jac @ jac.transpose(0, 2, 1)))
    got = solution_weights(batch).numpy()
    np.testing.assert_allclose(got, volume / volume.mean(), rtol=1e-9)
    assert (got > 0).all()


def test_balance_solutions_weighs_a_multi_heads_angle_term_and_is_refused_on_the_single_head():
    batch = batch_of(np.random.default_rng(4).uniform(-math.pi, math.pi, (6, 3)))
    output = torch.randn(18, 8, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    from graphmatic_pl.models.heads import solution_weights

    module = GraphMaticModule(node_channels=7, head="von_mises", hypotheses=2, target="sincos",
                              balance_solutions=True)
    assert module.head.balance
    parts = module.head.objective(output, batch, {"angle_loss": 1.0})
    assert parts["angle_loss"].item() == pytest.approx(
        module.head.angle_term(output, batch, solution_weights(batch)).item(), rel=1e-12)
    assert parts["angle_loss"].item() != pytest.approx(module.head.angle_term(output, batch).item(), rel=1e-6)
    with pytest.raises(UserInputError, match="model.balance_solutions true: it weighs the solutions of a multi head"):
        GraphMaticModule(node_channels=7, balance_solutions=True)
