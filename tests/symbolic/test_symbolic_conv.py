"""The distilled layer: expressions in place of phi_e and phi_v, checked against the same sums by hand."""

import pytest
import torch

pytest.importorskip("sympy")

from graphmatic_pl.data.features import edge_template  # noqa: E402
from graphmatic_pl.models.module import GraphMaticModule  # noqa: E402
from graphmatic_pl.symbolic.conv import SymbolicConv  # noqa: E402
from graphmatic_pl.symbolic.record import edge_feature_names, node_feature_names  # noqa: E402

NAMES = {"mode": "rg", "orientation": "rpy", "feedback": False}


def _conv(n=3):
    template = edge_template(n, "neighbour")
    edge_names = [node_feature_names(s, **NAMES) + node_feature_names(r, **NAMES) + edge_feature_names(s, r, "pair")
                  for s, r in template.t().tolist()]
    node_names = [node_feature_names(j, **NAMES) + [f"m{c + 1}" for c in range(2)] for j in range(n)]
    # message 1: the sender's reference times the receiver's link; message 2: a constant per edge type
    messages = [[f"theta_ref{s + 1}*U{r + 1}", f"{k}.0"] for k, (s, r) in enumerate(template.t().tolist())]
    outputs = [[f"theta_ref{j + 1} + 0.5*m1 - m2 + x"] for j in range(n)]
    return SymbolicConv(template, edge_names, node_names, messages, outputs), template


def test_distilled_layer_equals_the_sums_by_hand():
    conv, template = _conv()
    torch.manual_seed(0)
    x, edge_attr = torch.rand(5, 3, 8), torch.rand(5, 4, 4)
    out = conv.forward_uniform(x, edge_attr, template)
    assert out.shape == (5, 3, 1) and out.dtype == torch.float32
    x64, e64 = x.double(), edge_attr.double()
    want = torch.empty(5, 3, dtype=torch.float64)
    for j in range(3):
        m1 = sum(x64[:, s, 7] * e64[:, k, 3] for k, (s, r) in enumerate(template.t().tolist()) if r == j)
        m2 = sum(float(k) for k, (s, r) in enumerate(template.t().tolist()) if r == j)
        want[:, j] = x64[:, j, 7] + 0.5 * m1 - m2 + x64[:, j, 0]
    torch.testing.assert_close(out[..., 0].double(), want, rtol=1e-6, atol=1e-6)


def test_a_module_runs_the_distilled_layer_and_keeps_its_state_dict():
    from graphmatic_pl.data.features import graph_batch
    from graphmatic_pl.kinematics import load_family

    family = load_family("dof3")
    table = family.dh_table(torch.tensor([0.5, 0.4, 0.3], dtype=torch.float64).numpy())
    pose = torch.rand(6, 6, dtype=torch.float64)
    batch = graph_batch(table, pose, torch.rand(6, 3), length=family, mode="rg", connectivity="neighbour",
                        edge_features="pair", orientation="rpy")
    module = GraphMaticModule(node_channels=8, edge_channels=4, hidden_units=8, message_size=2)
    keys = set(module.state_dict())
    conv, template = _conv()
    module.use_symbolic(conv)
    assert set(module.state_dict()) == keys
    x = batch.x.reshape(6, 3, -1)
    want = conv.forward_uniform(x, batch.edge_attr.reshape(6, 4, -1), template)[..., 0].reshape(-1)
    torch.testing.assert_close(module(batch), want)
    module.use_symbolic(None)
    assert not torch.equal(module(batch), want)


def test_other_edges_are_refused():
    conv, _ = _conv()
    with pytest.raises(ValueError, match="not those it was distilled on"):
        conv.forward_uniform(torch.rand(2, 3, 8), torch.rand(2, 6, 4), edge_template(3, "full"))
