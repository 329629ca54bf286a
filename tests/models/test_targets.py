"""``model.target``: the angle (the paper's), the wrapped residual against theta_ref, and (sin, cos); what the
layer outputs, what the loss compares, and that predictions are angles whatever the target."""

import math

import pytest
import torch
from torch_geometric.data import Batch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.module import GraphMaticModule


def batch_of(theta: torch.Tensor, theta_ref: torch.Tensor | None) -> Batch:
    return Batch(y=theta, theta_ref=theta_ref) if theta_ref is not None else Batch(y=theta)


def test_residual_target_is_the_wrapped_difference_and_decodes_to_theta():
    module = GraphMaticModule(target="residual")
    theta = torch.tensor([0.1, 6.2, 3.0, 0.0, 2 * math.pi - 1e-3])
    theta_ref = torch.tensor([6.25, 0.05, 3.1, -0.15, 0.01])  # theta + U(-10, 10) deg, not wrapped, as stored
    batch = batch_of(theta, theta_ref)
    encoded = module.encode(theta, batch)
    expected = torch.tensor([0.1 - 6.25 + 2 * math.pi, 6.2 - 0.05 - 2 * math.pi, -0.1, 0.15,
                             -1e-3 - 0.01])
    torch.testing.assert_close(encoded[:, 0], expected, atol=1e-6, rtol=0)
    assert encoded.shape == (5, 1) and (encoded.abs() < math.pi).all()
    decoded = module.decode(encoded, batch)
    # theta_ref + residual is theta up to a turn; a turn changes no pose
    turns = (decoded - theta) / (2 * math.pi)
    torch.testing.assert_close(turns, turns.round(), atol=1e-6, rtol=0)
    # a layer that outputs nothing predicts theta_ref: the baseline
    torch.testing.assert_close(module.decode(torch.zeros(5, 1), batch), theta_ref)


def test_sincos_target_round_trips_into_zero_to_two_pi():
    module = GraphMaticModule(target="sincos")
    assert module.conv.phi_v.lins[-1].out_channels == 2
    theta = torch.linspace(0, 2 * math.pi, 50)[:-1]
    batch = batch_of(theta, None)
    encoded = module.encode(theta, batch)
    torch.testing.assert_close(encoded, torch.stack([theta.sin(), theta.cos()], -1))
    decoded = module.decode(encoded, batch)
    assert ((decoded >= 0) & (decoded < 2 * math.pi)).all()
    torch.testing.assert_close(decoded, theta, atol=1e-5, rtol=0)
    # scale does not matter: atan2 of a direction
    torch.testing.assert_close(module.decode(3 * encoded, batch), decoded, atol=1e-5, rtol=0)


def test_angle_target_is_the_papers():
    module = GraphMaticModule()
    theta = torch.tensor([0.5, 7.0])
    batch = batch_of(theta, None)
    assert torch.equal(module.encode(theta, batch), theta[:, None])
    assert torch.equal(module.decode(theta[:, None], batch), theta)


def test_residual_needs_theta_ref_and_unknown_targets_are_refused():
    with pytest.raises(UserInputError, match="needs data.mode rg"):
        GraphMaticModule(target="residual").encode(torch.zeros(3), batch_of(torch.zeros(3), None))
    with pytest.raises(UserInputError, match="model.target 'quaternion': expected one of angle, residual, sincos"):
        GraphMaticModule(target="quaternion")


def test_k_rounds_equal_k_single_rounds_applied_in_turn(family_datasets):
    """Rounds against graphs rebuilt from scratch by graph_batch with the last round's angles as theta_ref."""
    from graphmatic_pl.data.features import graph_batch
    from graphmatic_pl.data.graphs import ManipulatorGraphs
    from graphmatic_pl.kinematics import load_family

    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg", feedback=True)
    index = torch.arange(0, len(graphs), 5)
    torch.manual_seed(0)
    three = GraphMaticModule(node_channels=graphs.num_node_features, edge_channels=4, hidden_units=8,
                             target="residual", rounds=3, feedback=True, message_precision="32",
                             accept_if_better=False).eval()
    one = GraphMaticModule(node_channels=graphs.num_node_features, edge_channels=4, hidden_units=8,
                           target="residual", rounds=1, feedback=True, message_precision="32",
                           accept_if_better=False).eval()
    one.load_state_dict(three.state_dict())
    tables = graphs.chain_tables()
    rows = {k: tables[k][graphs.store["config_row"][index]] for k in ("a", "d", "alpha", "theta_off")}
    pose = graphs.store["pose"][index]
    with torch.no_grad():
        theta = one(graphs.batch(index))
        for _ in range(2):
            rebuilt = graph_batch(rows, pose, theta.reshape(len(index), 6), length=load_family("dof6"), mode="rg",
                                  connectivity="neighbour", edge_features="pair", orientation="rpy", feedback=True)
            theta = one(rebuilt)
        torch.testing.assert_close(three(graphs.batch(index)), theta, atol=1e-5, rtol=0)
        # and a round changes the prediction: it is not the first round repeated
        assert (three(graphs.batch(index)) - one(graphs.batch(index))).abs().max() > 1e-4


def test_rounds_need_feedback_graphs_and_at_least_one_round():
    with pytest.raises(UserInputError, match="needs graphs with feedback"):
        GraphMaticModule(rounds=2)
    with pytest.raises(UserInputError, match="model.rounds 0: expected >= 1"):
        GraphMaticModule(rounds=0)


def _recorded_rounds(module, batch, count):
    """Every round's output and graphs, each with its autograd graph, by hand: the layer, then next_round."""
    from graphmatic_pl.data.features import next_round

    outputs, graphs = [module.output(batch)], [batch]
    for _ in range(count - 1):
        graphs.append(next_round(graphs[-1], module.decode(outputs[-1], graphs[-1])))
        outputs.append(module.output(graphs[-1]))
    return outputs, graphs


def _rounds_module(graphs, rounds=3, **kwargs):
    torch.manual_seed(0)
    return GraphMaticModule(node_channels=graphs.num_node_features, edge_channels=4, hidden_units=8,
                            target="residual", rounds=rounds, feedback=True, message_precision="32", **kwargs)


def test_the_loss_scores_every_round_and_its_gradients_are_those_of_the_rounds_recorded(family_datasets):
    from graphmatic_pl.data.graphs import ManipulatorGraphs

    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg", feedback=True)
    batch = graphs.batch(torch.arange(0, len(graphs), 4))
    module = _rounds_module(graphs)
    loss, parts, _ = module.objective(batch)
    outputs, rounds = _recorded_rounds(module, batch, 3)
    # the mean over the rounds of each round's MSE against the residual of that round's theta_ref, by hand
    wrapped = [(torch.remainder(batch.y - g.theta_ref + math.pi, 2 * math.pi) - math.pi)[:, None] for g in rounds]
    by_hand = sum(torch.nn.functional.mse_loss(o, w) for o, w in zip(outputs, wrapped)) / 3
    torch.testing.assert_close(loss, by_hand, rtol=1e-6, atol=0)
    params = list(module.conv.parameters())
    for got, expected in zip(torch.autograd.grad(loss, params), torch.autograd.grad(by_hand, params)):
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-9)
    # each round contributes: the loss of the last round alone differs
    last = _rounds_module(graphs, round_loss="last")
    last_loss, _, _ = last.objective(batch)
    torch.testing.assert_close(last_loss, torch.nn.functional.mse_loss(outputs[-1], wrapped[-1]), rtol=1e-6, atol=0)
    assert abs(last_loss.detach().item() - loss.detach().item()) > 1e-6


def test_with_round_loss_last_only_the_last_round_is_differentiated(family_datasets):
    from graphmatic_pl.data.graphs import ManipulatorGraphs

    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg", feedback=True)
    batch = graphs.batch(torch.arange(0, len(graphs), 4))
    module = _rounds_module(graphs, round_loss="last")
    scored, _ = module.rounds(batch)
    assert len(scored) == 1
    output = scored[0][0]
    grads = torch.autograd.grad(output.square().sum(), list(module.conv.parameters()))
    outputs, _ = _recorded_rounds(module, batch, 3)
    torch.testing.assert_close(output, outputs[-1], rtol=0, atol=0)
    for got, expected in zip(grads, torch.autograd.grad(outputs[-1].square().sum(), list(module.conv.parameters()))):
        torch.testing.assert_close(got, expected, rtol=0, atol=0)
    with pytest.raises(UserInputError, match="model.round_loss 'first'"):
        GraphMaticModule(round_loss="first")


def _scripted(module, steps):
    """Make ``module.output`` return, call by call, the residuals ``steps[k]`` (total nodes,) of round k."""
    calls = iter(steps)
    module.output = lambda graphs: next(calls)[:, None].to(graphs.x.dtype)


def _pose_error(theta, graphs, index):
    """|p - p_t|² + angle² of angles (graphs, n) on the graphs' own chains, by the D-H chain and a geodesic angle."""
    from graphmatic_pl.data.features import reference_feedback

    tables = graphs.chain_tables()
    rows = {k: tables[k][graphs.store["config_row"][index]] for k in ("a", "d", "alpha", "theta_off")}
    return reference_feedback(theta.double(), rows, graphs.store["pose"][index].double()).square().sum(-1)


def test_inference_accepts_a_round_only_where_it_lowers_the_pose_error(family_datasets):
    """Scripted rounds: graph 0 is solved by round 1 and pushed off by round 2; graph 1 pushed off by round 1 and
    solved by round 2; graph 2 pushed off by every round. The guarded answers: the truth, the truth, theta_ref."""
    from graphmatic_pl.data.graphs import ManipulatorGraphs

    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg", feedback=True)
    index = torch.tensor([0, 5, 9])
    batch = graphs.batch(index)
    truth, ref = batch.y.reshape(3, 6).double(), batch.theta_ref.reshape(3, 6).double()
    module = _rounds_module(graphs, rounds=2).eval()
    solve, off = truth - ref, torch.full((3, 6), 0.5, dtype=torch.float64)
    # round 2's residual is against round 2's theta_ref: the accepted angles of round 1
    accepted_1 = torch.stack([truth[0], ref[1], ref[2]])
    round_2 = torch.stack([off[0], truth[1] - accepted_1[1], off[2]])
    _scripted(module, [torch.stack([solve[0], off[1], off[2]]).reshape(-1), round_2.reshape(-1)])
    with torch.no_grad():
        theta = module(batch).reshape(3, 6).double()
    torch.testing.assert_close(theta, torch.stack([truth[0], truth[1], ref[2]]), atol=1e-5, rtol=0)
    # never worse than theta_ref, by an FK of its own
    assert (_pose_error(theta, graphs, index) <= _pose_error(ref, graphs, index) + 1e-9).all()
    # without the guard, the last round's angles as they are
    module.hparams.accept_if_better = False
    _scripted(module, [torch.stack([solve[0], off[1], off[2]]).reshape(-1),
                       torch.stack([off[0], solve[1] - off[1], off[2]]).reshape(-1)])
    with torch.no_grad():
        unguarded = module(batch).reshape(3, 6).double()
    torch.testing.assert_close(unguarded[2], ref[2] + 1.0, atol=1e-5, rtol=0)


def test_the_guard_is_off_in_training_and_needs_feedback(family_datasets):
    from graphmatic_pl.data.graphs import ManipulatorGraphs

    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg", feedback=True)
    batch = graphs.batch(torch.tensor([0]))
    module = _rounds_module(graphs, rounds=1).train()
    assert module.accept_if_better  # on by default with feedback, but training is not guarded
    _scripted(module, [torch.full((6,), 0.5, dtype=torch.float64)])
    torch.testing.assert_close(module(batch).double(), batch.theta_ref.double() + 0.5, atol=1e-6, rtol=0)
    assert not GraphMaticModule().accept_if_better
    with pytest.raises(UserInputError, match="accept_if_better true .* needs graphs with feedback"):
        GraphMaticModule(accept_if_better=True)


def test_a_round_is_accepted_only_where_its_pose_error_falls(family_datasets, monkeypatch):
    """The acceptance rule alone, on scripted errors (position², angle²) per graph: graph 0 trades rotation for
    position at a lower sum (taken: the pose error |dp|² + angle² falls), graph 1 improves both (taken), graph 2
    changes nothing (refused), graph 3 trades at a higher sum (refused)."""
    import graphmatic_pl.models.module as module_file
    from graphmatic_pl.data.graphs import ManipulatorGraphs

    graphs = ManipulatorGraphs(family_datasets["dof6"], "train", mode="rg", feedback=True)
    batch = graphs.batch(torch.tensor([0, 1, 2, 3]))
    errors = iter([torch.ones(4, 2), torch.tensor([[0.5, 1.2], [0.5, 0.5], [1.0, 1.0], [0.2, 1.9]])])
    monkeypatch.setattr(module_file, "feedback_error", lambda graphs: next(errors))
    module = _rounds_module(graphs, rounds=1).eval()
    _scripted(module, [torch.full((24,), 0.25, dtype=torch.float64)])
    with torch.no_grad():
        theta = module(batch).reshape(4, 6).double()
    ref = batch.theta_ref.reshape(4, 6).double()
    torch.testing.assert_close(theta, ref + torch.tensor([0.25, 0.25, 0.0, 0.0], dtype=torch.float64)[:, None],
                               atol=1e-6, rtol=0)


def test_a_checkpoint_from_before_the_options_runs_as_it_was_trained():
    module = GraphMaticModule(feedback=True, rounds=3)
    assert module.hparams.round_loss == "every" and module.accept_if_better
    module.on_load_checkpoint({"hyper_parameters": {"feedback": True, "rounds": 3}})
    assert module.hparams.round_loss == "last" and not module.accept_if_better
    recent = GraphMaticModule(feedback=True, rounds=3)
    recent.on_load_checkpoint({"hyper_parameters": {"round_loss": "every", "accept_if_better": None}})
    assert recent.hparams.round_loss == "every" and recent.accept_if_better
