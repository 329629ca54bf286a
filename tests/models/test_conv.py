"""Tests for :class:`graphmatic_pl.models.conv.GraphMaticConv`.

Every expected value is recomputed independently by a plain Python loop over the edges that calls the
layer's own sub-blocks ``phi_e`` / ``phi_v`` (graph_nets ``test_same_as_subblocks`` style).
"""

import itertools

import pytest
import torch
import torch.nn.functional as F
from torch import Tensor
from torch_geometric.data import Batch, Data

from graphmatic_pl.models import GraphMaticConv

# Neighbour connectivity of a 4-joint chain, both directions.
CHAIN_EDGES = [(0, 1), (1, 0), (1, 2), (2, 1), (2, 3), (3, 2)]
# Full connectivity: every ordered pair i != j.
FULL_EDGES = [(i, j) for i, j in itertools.permutations(range(4), 2)]


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


def _edge_index(edges: list[tuple[int, int]]) -> Tensor:
    """``edge_index[0]`` are the senders, ``edge_index[1]`` the receivers."""
    return torch.tensor(edges, dtype=torch.long).t().contiguous()


def _loop_reference(layer: GraphMaticConv, x: Tensor, edge_index: Tensor, edge_attr: Tensor):
    """Returns ``(node_outputs, edge_messages)`` computed one edge and one node at a time."""
    num_nodes = x.size(0)
    messages = []
    incoming = [torch.zeros(layer.message_channels, dtype=x.dtype) for _ in range(num_nodes)]
    for k in range(edge_index.size(1)):
        sender, receiver = int(edge_index[0, k]), int(edge_index[1, k])
        edge_input = torch.cat([x[sender], x[receiver], edge_attr[k]]).unsqueeze(0)
        m_ij = layer.phi_e(edge_input).squeeze(0)
        messages.append(m_ij)
        incoming[receiver] = incoming[receiver] + m_ij
    outputs = []
    for n in range(num_nodes):
        node_input = torch.cat([x[n], incoming[n]]).unsqueeze(0)
        outputs.append(layer.phi_v(node_input).squeeze(0))
    if messages:
        msg = torch.stack(messages)
    else:
        msg = torch.empty(0, layer.message_channels, dtype=x.dtype)
    return torch.stack(outputs), msg


def _random_graph(edges, num_nodes: int, node_channels: int, edge_channels: int, dtype=torch.float32):
    x = torch.randn(num_nodes, node_channels, dtype=dtype)
    edge_index = _edge_index(edges)
    edge_attr = torch.randn(edge_index.size(1), edge_channels, dtype=dtype)
    return x, edge_index, edge_attr


@pytest.mark.parametrize("edges", [CHAIN_EDGES, FULL_EDGES], ids=["chain", "full"])
def test_same_as_subblocks(edges) -> None:
    layer = GraphMaticConv(node_channels=4, edge_channels=3)
    x, edge_index, edge_attr = _random_graph(edges, 4, 4, 3)

    out = layer(x, edge_index, edge_attr)
    expected, _ = _loop_reference(layer, x, edge_index, edge_attr)

    assert out.shape == (4, 1)
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    ("node_channels", "edge_channels", "message_channels", "out_channels"),
    [(8, 2, 6, 1), (3, 5, 4, 2)],
)
@pytest.mark.parametrize("edges", [CHAIN_EDGES, FULL_EDGES], ids=["chain", "full"])
def test_unequal_feature_sizes(edges, node_channels, edge_channels, message_channels, out_channels) -> None:
    layer = GraphMaticConv(
        node_channels=node_channels,
        edge_channels=edge_channels,
        out_channels=out_channels,
        message_channels=message_channels,
    )
    x, edge_index, edge_attr = _random_graph(edges, 4, node_channels, edge_channels)

    out = layer(x, edge_index, edge_attr)
    msg = layer.edge_messages(x, edge_index, edge_attr)
    expected_out, expected_msg = _loop_reference(layer, x, edge_index, edge_attr)

    assert out.shape == (4, out_channels)
    assert msg.shape == (len(edges), message_channels)
    torch.testing.assert_close(out, expected_out, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(msg, expected_msg, rtol=1e-5, atol=1e-6)


def test_message_direction_single_edge() -> None:
    """Edge 0 -> 1: node 1 receives phi_e(cat[v_0, v_1, e]); node 0 receives nothing."""
    layer = GraphMaticConv(node_channels=3, edge_channels=2)
    x = torch.randn(2, 3)
    edge_index = torch.tensor([[0], [1]])
    edge_attr = torch.randn(1, 2)

    out = layer(x, edge_index, edge_attr)

    m_01 = layer.phi_e(torch.cat([x[0], x[1], edge_attr[0]]).unsqueeze(0))
    expected_1 = layer.phi_v(torch.cat([x[1:2], m_01], dim=-1))
    expected_0 = layer.phi_v(torch.cat([x[0:1], torch.zeros(1, layer.message_channels)], dim=-1))
    torch.testing.assert_close(out[1:2], expected_1)
    torch.testing.assert_close(out[0:1], expected_0)
    # Swapping sender and receiver must matter (guards against an x_i / x_j mix-up).
    m_10 = layer.phi_e(torch.cat([x[1], x[0], edge_attr[0]]).unsqueeze(0))
    assert not torch.allclose(m_01, m_10)
    torch.testing.assert_close(layer.edge_messages(x, edge_index, edge_attr), m_01)


def test_node_without_incoming_edges_gets_zero_message() -> None:
    # Directed chain 0 -> 1 -> 2 plus an isolated node 3: nodes 0 and 3 receive nothing.
    layer = GraphMaticConv(node_channels=5, edge_channels=2)
    x, edge_index, edge_attr = _random_graph([(0, 1), (1, 2)], 4, 5, 2)

    out = layer(x, edge_index, edge_attr)

    zeros = torch.zeros(2, layer.message_channels)
    expected = layer.phi_v(torch.cat([x[[0, 3]], zeros], dim=-1))
    torch.testing.assert_close(out[[0, 3]], expected)
    expected_all, _ = _loop_reference(layer, x, edge_index, edge_attr)
    torch.testing.assert_close(out, expected_all, rtol=1e-5, atol=1e-6)


def test_output_depends_only_on_own_features_and_incoming_messages() -> None:
    # Directed chain 0 -> 1 -> 2 -> 3.
    layer = GraphMaticConv(node_channels=4, edge_channels=2)
    x, edge_index, edge_attr = _random_graph([(0, 1), (1, 2), (2, 3)], 4, 4, 2)
    out = layer(x, edge_index, edge_attr)

    # Node 0 is read by itself and by its only receiver, node 1.
    x_perturbed = x.clone()
    x_perturbed[0] += 1.0
    out_perturbed = layer(x_perturbed, edge_index, edge_attr)
    changed = ~torch.isclose(out, out_perturbed).all(dim=-1)
    assert changed.tolist() == [True, True, False, False]

    # The feature of edge 2 -> 3 only reaches node 3.
    edge_attr_perturbed = edge_attr.clone()
    edge_attr_perturbed[2] += 1.0
    out_perturbed = layer(x, edge_index, edge_attr_perturbed)
    changed = ~torch.isclose(out, out_perturbed).all(dim=-1)
    assert changed.tolist() == [False, False, False, True]


@pytest.mark.parametrize("edges", [CHAIN_EDGES, FULL_EDGES], ids=["chain", "full"])
def test_edge_messages_match_loop(edges) -> None:
    layer = GraphMaticConv(node_channels=4, edge_channels=3)
    x, edge_index, edge_attr = _random_graph(edges, 4, 4, 3)

    msg = layer.edge_messages(x, edge_index, edge_attr)
    _, expected = _loop_reference(layer, x, edge_index, edge_attr)

    assert msg.shape == (len(edges), 6)
    torch.testing.assert_close(msg, expected, rtol=1e-5, atol=1e-6)

    # Summing the messages per receiver and applying phi_v reproduces forward().
    summed = torch.zeros(4, 6).index_add_(0, edge_index[1], msg)
    torch.testing.assert_close(
        layer.phi_v(torch.cat([x, summed], dim=-1)), layer(x, edge_index, edge_attr), rtol=1e-5, atol=1e-6
    )


@pytest.mark.parametrize(("hidden_layers", "hidden_units"), [(2, 32), (1, 16), (3, 8)])
def test_mlp_layer_sizes(hidden_layers: int, hidden_units: int) -> None:
    node_channels, edge_channels, message_channels, out_channels = 7, 3, 5, 2
    layer = GraphMaticConv(
        node_channels,
        edge_channels,
        out_channels=out_channels,
        message_channels=message_channels,
        hidden_layers=hidden_layers,
        hidden_units=hidden_units,
    )

    def sizes(mlp) -> list[tuple[int, int]]:
        return [tuple(lin.weight.shape[::-1]) for lin in mlp.lins]

    widths_e = [2 * node_channels + edge_channels] + [hidden_units] * hidden_layers + [message_channels]
    widths_v = [node_channels + message_channels] + [hidden_units] * hidden_layers + [out_channels]
    assert sizes(layer.phi_e) == list(itertools.pairwise(widths_e))
    assert sizes(layer.phi_v) == list(itertools.pairwise(widths_v))
    for mlp in (layer.phi_e, layer.phi_v):
        assert isinstance(mlp.act, torch.nn.ReLU)
        assert all(isinstance(norm, torch.nn.Identity) for norm in mlp.norms)
        assert mlp.plain_last
        assert all(p == 0.0 for p in mlp.dropout)


def test_defaults_and_repr() -> None:
    layer = GraphMaticConv(node_channels=4, edge_channels=3)
    assert layer.aggr == "sum"
    hyper = (layer.out_channels, layer.message_channels, layer.hidden_layers, layer.hidden_units)
    assert hyper == (1, 6, 2, 32)
    assert len(layer.phi_e.lins) == 3 and len(layer.phi_v.lins) == 3
    text = repr(layer)
    assert text.startswith("GraphMaticConv(")
    assert "node_channels=4" in text and "edge_channels=3" in text and "message_channels=6" in text


def test_gradient_flows_to_both_mlps() -> None:
    layer = GraphMaticConv(node_channels=4, edge_channels=3)
    x, edge_index, edge_attr = _random_graph(CHAIN_EDGES, 4, 4, 3)
    x.requires_grad_(True)
    edge_attr.requires_grad_(True)

    layer(x, edge_index, edge_attr).pow(2).sum().backward()

    for name, mlp in (("phi_e", layer.phi_e), ("phi_v", layer.phi_v)):
        grads = [p.grad for p in mlp.parameters()]
        assert all(g is not None for g in grads), name
        assert any(g.abs().sum() > 0 for g in grads), name
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert edge_attr.grad is not None and edge_attr.grad.abs().sum() > 0


def test_reset_parameters_changes_weights() -> None:
    layer = GraphMaticConv(node_channels=4, edge_channels=3)
    before = {k: v.clone() for k, v in layer.state_dict().items()}

    layer.reset_parameters()

    after = layer.state_dict()
    assert before.keys() == after.keys()
    weights = [k for k in before if k.endswith("weight")]
    assert {k.split(".")[0] for k in weights} == {"phi_e", "phi_v"}
    for k in weights:
        assert before[k].shape == after[k].shape
        assert not torch.equal(before[k], after[k]), k


def test_float64() -> None:
    layer = GraphMaticConv(node_channels=4, edge_channels=3, out_channels=2).double()
    x, edge_index, edge_attr = _random_graph(FULL_EDGES, 4, 4, 3, dtype=torch.float64)

    out = layer(x, edge_index, edge_attr)
    msg = layer.edge_messages(x, edge_index, edge_attr)
    expected_out, expected_msg = _loop_reference(layer, x, edge_index, edge_attr)

    assert out.dtype == torch.float64 and msg.dtype == torch.float64
    torch.testing.assert_close(out, expected_out)
    torch.testing.assert_close(msg, expected_msg)


def test_batched_graphs_match_separate_graphs() -> None:
    layer = GraphMaticConv(node_channels=4, edge_channels=3)
    x_a, ei_a, ea_a = _random_graph(CHAIN_EDGES, 4, 4, 3)
    full_3 = [(i, j) for i, j in itertools.permutations(range(3), 2)]
    x_b, ei_b, ea_b = _random_graph(full_3, 3, 4, 3)
    graph_a = Data(x=x_a, edge_index=ei_a, edge_attr=ea_a)
    graph_b = Data(x=x_b, edge_index=ei_b, edge_attr=ea_b)

    batch = Batch.from_data_list([graph_a, graph_b])
    out = layer(batch.x, batch.edge_index, batch.edge_attr)
    msg = layer.edge_messages(batch.x, batch.edge_index, batch.edge_attr)

    out_a, out_b = layer(x_a, ei_a, ea_a), layer(x_b, ei_b, ea_b)
    assert out.shape == (7, 1)
    torch.testing.assert_close(out[:4], out_a, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out[4:], out_b, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out[:4], _loop_reference(layer, x_a, ei_a, ea_a)[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out[4:], _loop_reference(layer, x_b, ei_b, ea_b)[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(
        msg,
        torch.cat([layer.edge_messages(x_a, ei_a, ea_a), layer.edge_messages(x_b, ei_b, ea_b)]),
        rtol=1e-5,
        atol=1e-6,
    )


def test_edge_messages_rejects_bad_edge_index() -> None:
    layer = GraphMaticConv(node_channels=2, edge_channels=1)
    with pytest.raises(ValueError, match="edge_index"):
        layer.edge_messages(torch.randn(3, 2), torch.tensor([0, 1, 2]), torch.randn(3, 1))


# --- the fast path for batches of one topology -------------------------------------------------------

@pytest.mark.parametrize("first_layer", ["gather", "split"])
@pytest.mark.parametrize("edges", [CHAIN_EDGES, FULL_EDGES], ids=["neighbour", "full"])
@pytest.mark.parametrize(("node_channels", "edge_channels", "layers"), [(7, 4, 2), (8, 2, 4), (8, 3, 1)])
def test_forward_uniform_is_the_loop_reference(edges, node_channels, edge_channels, layers, first_layer):
    layer = GraphMaticConv(node_channels, edge_channels, hidden_layers=layers, hidden_units=16).double()
    layer.first_layer = first_layer
    template = _edge_index(edges)
    graphs = [_random_graph(edges, 4, node_channels, edge_channels, torch.float64) for _ in range(5)]
    fast = layer.forward_uniform(torch.stack([g[0] for g in graphs]), torch.stack([g[2] for g in graphs]), template)
    assert fast.shape == (5, 4, 1)
    for k, (x, edge_index, edge_attr) in enumerate(graphs):
        expected, _ = _loop_reference(layer, x, edge_index, edge_attr)
        torch.testing.assert_close(fast[k], expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("chunk_rows", [1, 5, 64, 107])  # 107: two blocks of phi_e's 108 rows, phi_v's 36 in one
def test_chunked_mlps_are_the_same_function_with_the_same_gradients(chunk_rows, monkeypatch):
    """Float64: blocks of any size against whole tensors, values and every gradient (inputs and weights)."""
    import graphmatic_pl.models.conv as conv_module

    blocked = []
    monkeypatch.setattr(conv_module, "chunked_mlp", lambda h, *a, f=conv_module.chunked_mlp:
                        blocked.append(h.shape[:-1].numel()) or f(h, *a))
    layer = GraphMaticConv(8, 4, hidden_layers=4, hidden_units=16).double()
    template = _edge_index(FULL_EDGES)
    x = torch.randn(9, 4, 8, dtype=torch.float64, requires_grad=True)
    edge_attr = torch.randn(9, 12, 4, dtype=torch.float64, requires_grad=True)
    results = []
    for rows in (None, chunk_rows):
        layer.chunk_rows = rows
        out = layer.forward_uniform(x, edge_attr, template)
        results.append((out, torch.autograd.grad((out.sin() ** 2).sum(), [x, edge_attr, *layer.parameters()])))
    assert blocked == ([108, 36] if chunk_rows < 36 else [108])  # the blocked run did take blocks
    torch.testing.assert_close(results[1][0], results[0][0], rtol=1e-12, atol=1e-12)
    for chunked, whole in zip(results[1][1], results[0][1]):
        torch.testing.assert_close(chunked, whole, rtol=1e-10, atol=1e-12)


def test_an_mlp_of_one_block_of_rows_or_fewer_runs_unblocked(monkeypatch):
    """chunk_rows blocks the MLPs only where a layer has more rows than one block (one block would be the plain
    computation at the blocked function's extra cost)."""
    import graphmatic_pl.models.conv as conv_module

    layer = GraphMaticConv(8, 4, hidden_layers=2, hidden_units=16)
    template = _edge_index(FULL_EDGES)  # 12 edges, 4 nodes per graph
    calls = []
    monkeypatch.setattr(conv_module, "chunked_mlp", lambda h, *a, f=conv_module.chunked_mlp:
                        calls.append(h.shape[:-1].numel()) or f(h, *a))
    layer.chunk_rows = 24
    x, edge_attr = torch.randn(2, 4, 8), torch.randn(2, 12, 4)  # 24 edge rows, 8 node rows: one block each
    whole = layer.forward_uniform(x, edge_attr, template)
    assert calls == []
    layer.chunk_rows = 23  # phi_e's 24 rows are two blocks now, phi_v's 8 one
    torch.testing.assert_close(layer.forward_uniform(x, edge_attr, template), whole, rtol=0, atol=1e-6)
    assert calls == [24]


@pytest.mark.parametrize(("first_layer", "widths"), [("gather", [2 * 8 + 4]), ("split", [8, 8, 4])])
def test_first_layer_runs_the_product_it_names(first_layer, widths, monkeypatch):
    """"gather": phi_e's first layer is one product on the 20 gathered columns; "split": three, on the sender's,
    the receiver's and the edge's own columns (what the benchmarks' split_first setting measures)."""
    import graphmatic_pl.models.conv as conv_module

    inputs = []
    monkeypatch.setitem(conv_module.GEMMS, "aten", lambda x, w, b=None: inputs.append(w.shape[1]) or F.linear(x, w, b))
    layer = GraphMaticConv(8, 4, hidden_layers=2, hidden_units=16)
    layer.first_layer = first_layer
    layer.forward_uniform(torch.randn(2, 4, 8), torch.randn(2, 6, 4), _edge_index(CHAIN_EDGES))
    # phi_e's first layer, its two later ones, then phi_v's three (on the node's 8 columns and 6 message components)
    assert inputs == [*widths, 16, 16, 8 + 6, 16, 16]


def test_forward_uniform_refuses_an_unknown_first_layer():
    layer = GraphMaticConv(8, 4, hidden_layers=2, hidden_units=16)
    layer.first_layer = "fused"
    x = torch.randn(2, 4, 8)
    with pytest.raises(ValueError, match="first_layer 'fused': expected one of gather, split"):
        layer.forward_uniform(x, torch.randn(2, 6, 4), _edge_index(CHAIN_EDGES))
    x[:, :, :3] = x[:, :1, :3]  # per-graph columns: the split path of the pose, which refuses it too
    with pytest.raises(ValueError, match="first_layer 'fused'"):
        layer.forward_uniform(x, torch.randn(2, 6, 4), _edge_index(CHAIN_EDGES), graph_columns=[0, 1, 2])


def test_forward_uniform_with_bf16_messages_is_close_and_keeps_phi_v_in_float32():
    layer = GraphMaticConv(8, 4, hidden_layers=4, hidden_units=35)
    template = _edge_index(FULL_EDGES)
    x, edge_attr = torch.randn(64, 4, 8), torch.randn(64, 12, 4)
    exact = layer.forward_uniform(x, edge_attr, template)
    layer.message_dtype = torch.bfloat16
    approx = layer.forward_uniform(x, edge_attr, template)
    assert approx.dtype == torch.float32
    assert 0 < (approx - exact).abs().max() < 0.02 * exact.abs().max()


def test_module_takes_the_fast_path_for_fast_batches_only():
    from graphmatic_pl.models.module import GraphMaticModule

    module = GraphMaticModule(node_channels=8, edge_channels=4, hidden_layers=2, hidden_units=16).double()
    template = _edge_index(CHAIN_EDGES)
    graphs = [_random_graph(CHAIN_EDGES, 4, 8, 4, torch.float64) for _ in range(3)]
    plain = Batch.from_data_list([Data(x=x, edge_index=e, edge_attr=a) for x, e, a in graphs])
    fast = plain.clone()
    fast.edge_template = template
    calls = []
    module.conv.forward_uniform = lambda *args, f=module.conv.forward_uniform: calls.append(1) or f(*args)
    torch.testing.assert_close(module(fast), module(plain), rtol=1e-12, atol=1e-12)
    assert calls == [1]


@pytest.mark.parametrize(("gemm", "chunk_rows", "first_layer"), [("aten", None, "gather"), ("onednn", None, "gather"),
                                                                  ("aten", 7, "gather"), ("onednn", None, "split")])
@pytest.mark.parametrize("edges", [CHAIN_EDGES, FULL_EDGES], ids=["neighbour", "full"])
def test_forward_uniform_has_the_gradients_of_propagate(edges, gemm, chunk_rows, first_layer):
    """Same loss, same weight gradients as PyG's propagate (float32: the oneDNN path only runs float32); in blocks
    of 7 rows, which do not divide the rows, the same; phi_e's first layer gathered or split."""
    layer = GraphMaticConv(8, 4, hidden_layers=3, hidden_units=16)
    layer.gemm, layer.chunk_rows, layer.first_layer = gemm, chunk_rows, first_layer
    template = _edge_index(edges)
    graphs = [_random_graph(edges, 4, 8, 4) for _ in range(32)]
    x, edge_attr = torch.stack([g[0] for g in graphs]), torch.stack([g[2] for g in graphs])
    batch = Batch.from_data_list([Data(x=g[0], edge_index=g[1], edge_attr=g[2]) for g in graphs])
    grads = []
    for out in (lambda: layer.forward_uniform(x, edge_attr, template).reshape(-1),
                lambda: layer(batch.x, batch.edge_index, batch.edge_attr).reshape(-1)):
        layer.zero_grad()
        (out() ** 2).sum().backward()
        grads.append({k: p.grad.clone() for k, p in layer.named_parameters()})
    for key in grads[0]:
        torch.testing.assert_close(grads[0][key], grads[1][key], rtol=1e-4, atol=1e-5, msg=key)


# --- per-graph node columns (the pose, the same on every node of a graph) ----------------------------------

def _uniform_batch_with_graph_columns(edges, columns, graphs=7, node_channels=8, edge_channels=4):
    """Float64 graphs whose node ``columns`` hold one number per graph (as the pose does in the datasets)."""
    x = torch.randn(graphs, 4, node_channels, dtype=torch.float64)
    x[:, :, columns] = x[:, :1, columns]
    edge_attr = torch.randn(graphs, len(edges), edge_channels, dtype=torch.float64)
    return x, edge_attr, _edge_index(edges)


@pytest.mark.parametrize("gemm", ["aten", "onednn"])
@pytest.mark.parametrize("columns", [[0, 1, 2, 3, 4, 5], [0, 1, 2, 5, 6, 7], [], list(range(8))],
                         ids=["leading", "scattered", "none", "all"])
@pytest.mark.parametrize("edges", [CHAIN_EDGES, FULL_EDGES], ids=["neighbour", "full"])
def test_forward_uniform_with_per_graph_terms_is_propagate(edges, columns, gemm):
    """The per-graph first-layer terms (found in the batch, or given) compute PyG's propagate: values and every
    weight's gradient, float64; leading (the pose), scattered (pose and feedback around theta_off), none, all."""
    from graphmatic_pl.models.conv import graph_columns

    layer = GraphMaticConv(8, 4, hidden_layers=3, hidden_units=16).double()
    layer.gemm = gemm
    x, edge_attr, template = _uniform_batch_with_graph_columns(edges, columns)
    assert graph_columns(x).nonzero().flatten().tolist() == columns
    batch = Batch.from_data_list([Data(x=x[k], edge_index=template, edge_attr=edge_attr[k]) for k in range(len(x))])
    results = []
    for run in ("found", "given", "propagate"):
        layer.graph_terms = run == "found"
        layer.zero_grad()
        if run == "propagate":
            out = layer(batch.x, batch.edge_index, batch.edge_attr)
        else:
            out = layer.forward_uniform(x, edge_attr, template, graph_columns=columns if run == "given" else None)
        out = out.reshape(-1)
        (out.sin() ** 2).sum().backward()
        results.append((out.detach(), {k: p.grad.clone() for k, p in layer.named_parameters()}))
    for out, grads in results[:2]:
        torch.testing.assert_close(out, results[2][0], rtol=1e-12, atol=1e-12)
        for key, grad in grads.items():
            torch.testing.assert_close(grad, results[2][1][key], rtol=1e-10, atol=1e-12, msg=key)


def test_per_graph_columns_that_differ_across_nodes_are_refused():
    """Columns given as per-graph that are not (the pose differs on one node of one graph) raise, and are not found."""
    from graphmatic_pl.models.conv import graph_columns

    layer = GraphMaticConv(8, 4, hidden_layers=2, hidden_units=8).double()
    x, edge_attr, template = _uniform_batch_with_graph_columns(FULL_EDGES, [0, 1, 2, 3, 4, 5])
    layer.forward_uniform(x, edge_attr, template, graph_columns=range(6))
    x[3, 2, 4] += 1e-9
    with pytest.raises(ValueError, match="graph_columns"):
        layer.forward_uniform(x, edge_attr, template, graph_columns=range(6))
    assert graph_columns(x).nonzero().flatten().tolist() == [0, 1, 2, 3, 5]
    layer.graph_terms = True  # found, the perturbed column is not one: still propagate's values
    batch = Batch.from_data_list([Data(x=x[k], edge_index=template, edge_attr=edge_attr[k]) for k in range(len(x))])
    torch.testing.assert_close(layer.forward_uniform(x, edge_attr, template).reshape(-1),
                               layer(batch.x, batch.edge_index, batch.edge_attr).reshape(-1), rtol=1e-12, atol=1e-12)
    x[0, 1, 0] = float("nan")
    x[:, :, 1] = float("inf")
    assert graph_columns(x).nonzero().flatten().tolist() == [2, 3, 5]


@pytest.mark.parametrize(("mode", "orientation", "feedback"), [("rg", "rpy", False), ("de", "quaternion", False),
                                                               ("rg", "matrix", True)])
def test_graph_columns_of_the_datasets_layout(mode, orientation, feedback):
    """In the node features the package builds, the pose (and the feedback) are the per-graph columns, theta_off and
    theta_ref are not (a D-H table with distinct offsets; references drawn per joint)."""
    from graphmatic_pl.data.features import FEEDBACK_SIZE, ORIENTATIONS, node_features
    from graphmatic_pl.models.conv import graph_columns

    size, n = 50, 4
    pose = torch.randn(size, 10, dtype=torch.float64)
    pose[:, 6:10] = torch.nn.functional.normalize(pose[:, 6:10], dim=-1)
    theta_off = torch.tensor([0.0, 1.5, -1.5, 0.3], dtype=torch.float64).expand(size, n)
    theta_ref = torch.rand(size, n, dtype=torch.float64) if mode == "rg" else None
    error = torch.randn(size, FEEDBACK_SIZE, dtype=torch.float64) if feedback else None
    x = node_features(pose, theta_off, theta_ref, orientation=orientation, feedback=error)
    k = 3 + ORIENTATIONS[orientation]
    expected = list(range(k)) + (list(range(k + 1, k + 1 + FEEDBACK_SIZE)) if feedback else [])
    assert graph_columns(x).nonzero().flatten().tolist() == expected


# --- messages linear in the link lengths (length_columns) -----------------------------------------------

def _linear_loop_reference(layer: GraphMaticConv, x: Tensor, edge_index: Tensor, edge_attr: Tensor, columns):
    """``(node_outputs, edge_messages)`` one edge at a time: message component c is the sum over the lengths l of
    phi_e's output ``c * L + l`` times edge column ``columns[l]``."""
    incoming = [torch.zeros(layer.message_channels, dtype=x.dtype) for _ in range(x.size(0))]
    messages = []
    for k in range(edge_index.size(1)):
        sender, receiver = int(edge_index[0, k]), int(edge_index[1, k])
        raw = layer.phi_e(torch.cat([x[sender], x[receiver], edge_attr[k]]).unsqueeze(0)).squeeze(0)
        m_ij = torch.stack([sum(raw[c * len(columns) + i] * edge_attr[k, col] for i, col in enumerate(columns))
                            for c in range(layer.message_channels)])
        messages.append(m_ij)
        incoming[receiver] = incoming[receiver] + m_ij
    outputs = [layer.phi_v(torch.cat([x[n], incoming[n]]).unsqueeze(0)).squeeze(0) for n in range(x.size(0))]
    return torch.stack(outputs), torch.stack(messages)


@pytest.mark.parametrize("columns", [[1, 3], [1]], ids=["pair", "one"])
@pytest.mark.parametrize("edges", [CHAIN_EDGES, FULL_EDGES], ids=["neighbour", "full"])
def test_messages_linear_in_the_lengths_on_every_path(edges, columns):
    layer = GraphMaticConv(7, 4, out_channels=2, message_channels=3, hidden_units=16, length_columns=columns).double()
    assert layer.phi_e.lins[-1].out_channels == 3 * len(columns)
    template = _edge_index(edges)
    graphs = [_random_graph(edges, 4, 7, 4, torch.float64) for _ in range(5)]
    x, edge_attr = torch.stack([g[0] for g in graphs]), torch.stack([g[2] for g in graphs])
    fast = layer.forward_uniform(x, edge_attr, template)
    batch = Batch.from_data_list([Data(x=g[0], edge_index=g[1], edge_attr=g[2]) for g in graphs])
    pyg = layer(batch.x, batch.edge_index, batch.edge_attr).reshape(5, 4, -1)
    messages = layer.edge_messages(batch.x, batch.edge_index, batch.edge_attr).reshape(5, len(edges), -1)
    for k, (xk, edge_index, attr) in enumerate(graphs):
        expected, expected_messages = _linear_loop_reference(layer, xk, edge_index, attr, columns)
        torch.testing.assert_close(fast[k], expected, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(pyg[k], expected, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(messages[k], expected_messages, rtol=1e-12, atol=1e-12)
    # phi_e is blind to the lengths: scaling them scales the messages, and only the lengths do
    scaled = batch.edge_attr.clone()
    scaled[:, columns] *= 2.5
    torch.testing.assert_close(layer.edge_messages(batch.x, batch.edge_index, scaled), 2.5 * messages.reshape(-1, 3),
                               rtol=1e-12, atol=1e-12)
    assert torch.equal(layer.phi_e.lins[0].weight[:, [14 + c for c in columns]],
                       torch.zeros(16, len(columns), dtype=torch.float64))
    other = batch.edge_attr.clone()
    other[:, 0] += 1.0  # a twist: seen
    assert not torch.allclose(layer.edge_messages(batch.x, batch.edge_index, other), messages.reshape(-1, 3))


def test_messages_linear_in_the_lengths_keep_both_masks_and_train():
    layer = GraphMaticConv(5, 4, message_channels=2, hidden_units=8, length_columns=[1, 3])
    layer.hide_from_messages([0, 1])  # the pose's columns too: the masks add up
    weight = layer.phi_e.lins[0].weight
    hidden = [0, 1, 5, 6, 10 + 1, 10 + 3]
    assert torch.equal(weight[:, hidden], torch.zeros(8, len(hidden)))
    assert bool((weight[:, [2, 3, 4, 7, 8, 9, 10, 12]] != 0).all())
    optimizer = torch.optim.SGD(layer.parameters(), lr=0.1)
    x, edge_index, edge_attr = _random_graph(FULL_EDGES, 4, 5, 4)
    layer(x, edge_index, edge_attr).square().sum().backward()
    optimizer.step()
    assert torch.equal(layer.phi_e.lins[0].weight[:, hidden], torch.zeros(8, len(hidden)))
    with pytest.raises(ValueError, match="length_columns"):
        GraphMaticConv(5, 4, length_columns=[4])


def test_reset_parameters_draws_the_masked_first_layer_again():
    layer = GraphMaticConv(5, 4, message_channels=2, hidden_units=8, length_columns=[1, 3])
    original = layer.phi_e.lins[0].parametrizations.weight.original
    before = original.detach().clone()
    layer.reset_parameters()
    assert not torch.equal(original, before)  # drawn again, not a masked copy written and dropped
    assert torch.equal(layer.phi_e.lins[0].weight[:, [10 + 1, 10 + 3]], torch.zeros(8, 2))  # still masked
    bound = (6 / ((1 + 5) * 14)) ** 0.5  # PyG's kaiming_uniform(fan=14, a=sqrt(5)), as the unmasked layers
    assert float(original.abs().max()) <= bound
