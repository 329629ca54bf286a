"""The GraphMatic message-passing layer (edge model ``phi_e``, sum aggregation, node model ``phi_v``)."""

from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor
from torch_geometric.nn import MLP
from torch_geometric.nn.conv import MessagePassing
from torch_geometric.nn.dense.linear import reset_weight_
from torch_geometric.typing import Adj

from graphmatic_pl.models.kernels import chunked_mlp, onednn_linear

__all__ = ["GraphMaticConv", "GEMMS", "FIRST_LAYERS", "graph_columns"]


def _mlp(in_channels: int, out_channels: int, hidden_layers: int, hidden_units: int) -> MLP:
    """A plain ReLU MLP ``in -> [hidden_units] * hidden_layers -> out`` (no norm, no dropout)."""
    return MLP(
        channel_list=[in_channels] + [hidden_units] * hidden_layers + [out_channels],
        act="relu",
        norm=None,
        dropout=0.0,
        plain_last=True,
    )


def _mlp_after_first(mlp: MLP, h: Tensor, linear: Callable = F.linear, chunk_rows: int | None = None) -> Tensor:
    """The rest of ``mlp`` from the first layer's pre-activation ``h``: ReLU, then every later layer.

    For the plain MLPs of :func:`_mlp` (no norm, no dropout, ReLU after every layer but the last) this is
    exactly ``MLP.forward`` after its first ``Linear``, each layer computed by ``linear(h, weight, bias)``;
    it skips MLP's identity norms and ``dropout(p=0)`` calls. With ``chunk_rows``, the
    layers run block by block instead (:func:`graphmatic_pl.models.kernels.chunked_mlp`; ``linear`` unused), where
    ``h`` has more rows than one block (one block is this plain computation, without the blocked function's own
    cost: a single dof6 target's prediction took 0.58 ms blocked against 0.44 plain, one core of the AMD EPYC, by
    hand), except under autocast and for an MLP of one layer.
    """
    rows = h.numel() // max(h.shape[-1], 1)
    later = list(mlp.lins)[1:]  # a list: slicing the ModuleList builds a new ModuleList (12 us, twice a forward)
    if chunk_rows and rows > chunk_rows and later and not torch.is_autocast_enabled(h.device.type):
        return chunked_mlp(h, [lin.weight for lin in later], [lin.bias for lin in later], chunk_rows)
    for lin in later:
        # Not in place: oneDNN's product returns a view of its output image, and an in-place ReLU on a view makes
        # autograd rebase the view in the backward (a copy, a fill and a strided ReLU backward of every hidden
        # layer: 370 us against 63 for the ReLU's backward of a (3, 5000, 32) layer; one training step of RG-F-6-4-35
        # 15-22 % faster without it, docs/performance.md).
        h = linear(torch.relu(h), lin.weight, lin.bias)
    return h


#: Products of the fast path: ``F.linear`` (ATen: MKL's sgemm for float32 on CPU) or oneDNN.
GEMMS = {"aten": F.linear, "onednn": onednn_linear}

#: How the fast path computes phi_e's first layer on ``[v_sender, v_receiver, e]`` (``forward_uniform``):
#: ``"gather"`` (the default), the two ends' node features gathered per edge (E rows of F_v columns) and one product
#: of the whole layer; ``"split"``, the layer split into its sender, receiver and edge blocks, each node's blocks
#: projected once per node (n rows of the layer's width H) and those gathered per edge. The split does fewer
#: products (n rows instead of E) but gathers and adds H-wide rows where the other gathers F_v-wide ones: on the
#: 2-core AMD EPYC of docs/performance.md the gather is the faster on both benchmark models (RG-N-3-2-32 and
#: RG-F-6-4-35, whose graphs have 1.3 and 5 edges per node).
FIRST_LAYERS = ("gather", "split")


#: A set of columns: a slice where they are consecutive (a view, no copy), else their indices.
Columns = slice | Tensor


def graph_columns(x: Tensor) -> Tensor:
    """``(F,)`` bool: which node columns of a dense batch ``x`` ``(B, n, F)`` hold the same number on every node of
    each graph (every node's row against its graph's first; a NaN or an infinity never counts).

    The sum of ``|x[:, k] - x[:, 0]|`` over graphs and nodes ``k``, by one matrix-vector product (ATen's boolean
    reductions over a short last dimension take three times as long): zero exactly where every difference is
    zero (the difference of two distinct finite floats is never zero)."""
    if x.shape[1] < 2:
        return torch.ones(x.shape[-1], dtype=torch.bool, device=x.device)
    differences = (x[:, 1:] - x[:, :1]).abs_().reshape(-1, x.shape[-1])
    return differences.new_ones(1).expand(differences.shape[0]) @ differences == 0


def _as_columns(columns: list[int], device: torch.device) -> Columns:
    if not columns:
        return slice(0, 0)
    if columns == list(range(columns[0], columns[0] + len(columns))):
        return slice(columns[0], columns[0] + len(columns))
    return torch.tensor(columns, dtype=torch.long, device=device)


def _take(t: Tensor, columns: Columns) -> Tensor:
    """The ``columns`` of ``t``'s last dimension."""
    return t[..., columns] if isinstance(columns, slice) else t.index_select(-1, columns)


class _Masked(torch.nn.Module):
    """``weight * mask``: a parametrization that holds some weights at zero."""

    def __init__(self, mask: Tensor) -> None:
        super().__init__()
        self.register_buffer("mask", mask)

    def forward(self, weight: Tensor) -> Tensor:
        return weight * self.mask


def _drop_derived_weight(module, state_dict, prefix, local_metadata) -> None:
    if prefix + "parametrizations.weight.original" in state_dict:
        state_dict.pop(prefix + "weight", None)


def _ignore_derived_weight(module, state_dict, prefix, local_metadata, strict, missing, unexpected, errors) -> None:
    if prefix + "parametrizations.weight.original" in state_dict:
        state_dict.pop(prefix + "weight", None)
    # a checkpoint from before the masks were merged: one mask per hide_from_messages call, multiplied here
    first = prefix + "parametrizations.weight.0.mask"
    k = 1
    while first in state_dict and prefix + f"parametrizations.weight.{k}.mask" in state_dict:
        state_dict[first] = state_dict[first] * state_dict.pop(prefix + f"parametrizations.weight.{k}.mask")
        k += 1


class GraphMaticConv(MessagePassing):
    r"""The GraphMatic graph network block from the "The Road to Learning
    Explainable Inverse Kinematic Models" paper (eqs. 1-3).

    .. math::
        \mathbf{m}_{ij} &= \phi_e\left(\mathbf{v}_i \, \Vert \, \mathbf{v}_j
        \, \Vert \, \mathbf{e}_{ij}\right)

        \mathbf{m}_j &= \sum_{i \in \mathcal{N}(j)} \mathbf{m}_{ij}

        \mathbf{v}^{\prime}_j &= \phi_v\left(\mathbf{v}_j \, \Vert \,
        \mathbf{m}_j\right)

    where :math:`i` is the sender and :math:`j` the receiver of edge
    :math:`(i, j)`, and :math:`\phi_e` and :math:`\phi_v` are ReLU MLPs shared
    over all edges and all nodes, respectively. For inverse kinematics the
    output :math:`\mathbf{v}^{\prime}_j` is the predicted joint angle
    :math:`\theta_j`.

    With PyG's default :obj:`flow="source_to_target"`, the sender :math:`i` of
    the paper is the *source* :obj:`edge_index[0]`, which PyG hands to
    :meth:`message` as :obj:`x_j`, and the receiver :math:`j` of the paper is
    the *target* :obj:`edge_index[1]`, handed over as :obj:`x_i`. Hence
    :math:`\phi_e(\mathbf{v}_{\text{sender}}, \mathbf{v}_{\text{receiver}},
    \mathbf{e})` is computed as :obj:`phi_e(cat([x_j, x_i, edge_attr]))`.

    Args:
        node_channels (int): Size of each input node feature vector
            :math:`\mathbf{v}`.
        edge_channels (int): Size of each edge feature vector
            :math:`\mathbf{e}_{ij}`.
        out_channels (int, optional): Size of each output node feature vector
            :math:`\mathbf{v}^{\prime}`. (default: :obj:`1`)
        message_channels (int, optional): Size of each message
            :math:`\mathbf{m}_{ij}`. (default: :obj:`6`)
        hidden_layers (int, optional): Number of hidden layers of both
            :math:`\phi_e` and :math:`\phi_v`. (default: :obj:`2`)
        hidden_units (int, optional): Number of units of each hidden layer.
            (default: :obj:`32`)
        length_columns (Sequence[int], optional): Edge feature columns that
            hold link lengths. If given, each message is linear in them
            (ours, for symbolic distillation): :math:`\phi_e` is blind to
            them and returns a :obj:`message_channels` x :obj:`L` matrix
            that multiplies the edge's :obj:`L` lengths, so that a message
            has the units of a length. (default: :obj:`None`)
        **kwargs (optional): Additional arguments of
            :class:`torch_geometric.nn.conv.MessagePassing`.

    Shapes:
        - **input:**
          node features :math:`(|\mathcal{V}|, F_{v})`,
          edge indices :math:`(2, |\mathcal{E}|)`,
          edge features :math:`(|\mathcal{E}|, F_{e})`
        - **output:** node features :math:`(|\mathcal{V}|, F_{out})`
    """

    def __init__(
        self,
        node_channels: int,
        edge_channels: int,
        out_channels: int = 1,
        message_channels: int = 6,
        hidden_layers: int = 2,
        hidden_units: int = 32,
        length_columns: Sequence[int] | None = None,
        **kwargs,
    ) -> None:
        super().__init__(aggr="sum", **kwargs)
        self.node_channels = node_channels
        self.edge_channels = edge_channels
        self.out_channels = out_channels
        self.message_channels = message_channels
        self.hidden_layers = hidden_layers
        self.hidden_units = hidden_units

        #: dtype phi_e's hidden layers run in on the fast path (``None``: the input's); see forward_uniform.
        self.message_dtype: torch.dtype | None = None
        #: products of the fast path, a key of :data:`GEMMS`; see forward_uniform.
        self.gemm = "aten"
        #: rows per block of the fast path's MLPs in float32 (``None``: whole tensors); see forward_uniform.
        self.chunk_rows: int | None = None
        #: compute the first layers' part of the per-graph node columns once per graph (off by default: measured
        #: slower on the CPU of docs/performance.md); see forward_uniform.
        self.graph_terms = False
        #: how the fast path computes phi_e's first layer, one of :data:`FIRST_LAYERS`; see forward_uniform.
        self.first_layer = "gather"
        #: keep the mean absolute message of the last forward in :attr:`message_norm` (an L1 penalty on messages)
        self.keep_message_norm = False
        self.message_norm: Tensor | None = None
        #: the KL bottleneck's log-variance per message component (:meth:`add_message_noise`); ``None``: off
        self.message_log_var: torch.nn.Parameter | None = None
        #: the KL divergence of the last forward's messages from N(0, 1), per component (with the bottleneck on)
        self.message_kl: Tensor | None = None
        #: the edge columns each message is linear in (``length_columns``); ``None``: phi_e's output is the message
        self.length_columns: list[int] | None = None
        lengths = 1
        if length_columns is not None:
            self.length_columns = sorted({int(c) for c in length_columns})
            if not self.length_columns or not all(0 <= c < edge_channels for c in self.length_columns):
                raise ValueError(f"length_columns {list(length_columns)}: expected edge columns in "
                                 f"0..{edge_channels - 1}")
            lengths = len(self.length_columns)
        self.phi_e = _mlp(2 * node_channels + edge_channels, message_channels * lengths, hidden_layers, hidden_units)
        self.phi_v = _mlp(node_channels + message_channels, out_channels, hidden_layers, hidden_units)

        self.reset_parameters()
        if self.length_columns is not None:  # after the initialisation, which writes the weight itself
            self.hide_from_messages([], edge_columns=self.length_columns)

    def hide_from_messages(self, columns: Sequence[int], edge_columns: Sequence[int] = ()) -> None:
        """Make phi_e blind to node feature ``columns`` of both ends of an edge and to edge feature
        ``edge_columns``: its first layer's weights on them are held at zero (a ``torch.nn.utils.parametrize`` mask,
        so every path that reads the weight, the fast ones included, sees the masked one; a second call multiplies
        the first's mask: one mask however many calls, and a checkpoint written when each call added its own, as a
        layer shared by several message rounds had, loads with them multiplied). The node model phi_v still sees
        them."""
        from torch.nn.utils import parametrize

        first = self.phi_e.lins[0]
        mask = torch.ones_like(first.weight)
        for c in columns:
            mask[:, c] = 0.0
            mask[:, self.node_channels + c] = 0.0
        for c in edge_columns:
            mask[:, 2 * self.node_channels + c] = 0.0
        if parametrize.is_parametrized(first, "weight"):
            first.parametrizations.weight[0].mask.mul_(mask)
            return
        parametrize.register_parametrization(first, "weight", _Masked(mask))
        # PyG's Linear saves ``weight`` itself (its _save_to_state_dict), beside the parametrization's
        # ``parametrizations.weight.original``: the masked copy is derived, so it is left out of the state dict,
        # and ignored where a checkpoint holds it.
        first.register_state_dict_post_hook(_drop_derived_weight)
        first.register_load_state_dict_pre_hook(_ignore_derived_weight)

    def add_message_noise(self) -> None:
        """Make the messages a variational bottleneck (Cranmer et al. 2020's KL variant, with a learned variance per
        component instead of one per edge): phi_e's output is the mean mu of a Gaussian message of variance
        exp(:attr:`message_log_var`), sampled in training (mu in evaluation, so that inference and distillation see
        mu), and :attr:`message_kl` holds each component's KL divergence from N(0, 1), averaged over the edges:
        0.5 (mean mu^2 + sigma^2 - log sigma^2 - 1). A component that carries nothing costs nothing only at mu = 0,
        sigma = 1, so the penalty leaves few components in use."""
        self.message_log_var = torch.nn.Parameter(torch.zeros(self.message_channels))

    def times_lengths(self, out: Tensor, edge_attr: Tensor) -> Tensor:
        """The messages ``(..., message_channels)`` from phi_e's outputs ``out`` of edges ``edge_attr`` (``(...,
        F_e)``): ``out`` itself, or with :attr:`length_columns` the product of its ``message_channels x L``
        matrix and the edge's ``L`` lengths (in ``out``'s dtype)."""
        if self.length_columns is None:
            return out
        lengths = edge_attr[..., self.length_columns].to(out.dtype)
        return (out.unflatten(-1, (self.message_channels, len(self.length_columns))) * lengths.unsqueeze(-2)).sum(-1)

    def edge_model(self, inputs: Tensor) -> Tensor:
        """The messages ``(..., message_channels)`` of edges whose phi_e inputs are ``inputs`` ``(..., 2 F_v +
        F_e)``, ``[v_sender, v_receiver, e]``: phi_e's output and, with :attr:`length_columns`, the edge's lengths
        (without the KL bottleneck's noise)."""
        return self.times_lengths(self.phi_e(inputs), inputs[..., 2 * self.node_channels:])

    def kl_per_component(self, messages: Tensor) -> Tensor:
        """The KL divergence from N(0, 1) of the bottleneck's Gaussian messages of means ``messages`` (...,
        message_channels), per component, averaged over the rest: 0.5 (mean mu^2 + sigma^2 - log sigma^2 - 1)."""
        log_var = self.message_log_var.to(messages.dtype)
        mean_square = messages.square().reshape(-1, self.message_channels).mean(0)
        return 0.5 * (mean_square + log_var.exp() - log_var - 1.0)

    def _bottleneck(self, messages: Tensor) -> Tensor:
        """The messages as :meth:`add_message_noise` makes them (unchanged with the bottleneck off); keeps the
        penalties of the messages ``(..., message_channels)``."""
        if self.keep_message_norm:
            self.message_norm = messages.abs().mean()
        log_var = self.message_log_var
        if log_var is None:
            return messages
        self.message_kl = self.kl_per_component(messages)
        if not self.training:
            return messages
        return messages + torch.randn_like(messages) * (0.5 * log_var).exp().to(messages.dtype)

    def reset_parameters(self) -> None:
        super().reset_parameters()
        if self.message_log_var is not None:
            torch.nn.init.zeros_(self.message_log_var)
        self.phi_e.reset_parameters()
        self.phi_v.reset_parameters()
        first = self.phi_e.lins[0]
        if hasattr(first, "parametrizations"):  # the masked weight is derived: PyG's reset wrote a copy of it
            reset_weight_(first.parametrizations.weight.original, first.in_channels, first.weight_initializer)

    def forward(self, x: Tensor, edge_index: Adj, edge_attr: Tensor) -> Tensor:
        """Returns the updated node features :math:`\\mathbf{v}^{\\prime}` of shape ``(N, out_channels)``."""
        # propagate_type: (x: Tensor, edge_attr: Tensor)
        return self.propagate(edge_index, x=x, edge_attr=edge_attr)

    def message(self, x_i: Tensor, x_j: Tensor, edge_attr: Tensor) -> Tensor:
        # x_j: sender (paper's v_i), x_i: receiver (paper's v_j) for flow="source_to_target".
        return self._bottleneck(self.edge_model(torch.cat([x_j, x_i, edge_attr], dim=-1)))

    def update(self, aggr_out: Tensor, x: Tensor) -> Tensor:
        return self.phi_v(torch.cat([x, aggr_out], dim=-1))

    def forward_uniform(self, x: Tensor, edge_attr: Tensor, template: Tensor,
                        graph_columns: Sequence[int] | None = None) -> Tensor:
        r"""The same function as :meth:`forward` for a batch of graphs that all have one topology.

        The batch is dense: ``B`` graphs of ``n`` nodes whose edges are ``template`` (one graph's
        ``(sender, receiver)`` rows, shape ``(2, E)``). It is processed node-major, ``(n, B, F)``, so that
        gathering a node's rows for its edges and summing an edge's messages into its receiver move
        contiguous ``B x F`` blocks. phi_e's first layer is computed as :attr:`first_layer` says
        (:data:`FIRST_LAYERS`): by default on every edge's gathered ``[v_i || v_j || e_ij]``; ``"split"``
        splits it into its sender, receiver and edge blocks,
        :math:`W [v_i \Vert v_j \Vert e_{ij}] = W_s v_i + W_r v_j + W_e e_{ij}`, the node blocks computed
        once per node, not once per edge (the per-graph columns below need it).

        **Per-graph columns.** Node columns that hold the same number on every node of a graph (the target
        pose ``x, y, z, <orientation>`` and the feedback columns of :func:`graphmatic_pl.data.features.node_features`)
        contribute :math:`(W_{s,P} + W_{r,P})\, p` to every edge of the graph and :math:`W_{v,P}\, p` to every
        node: those are computed once per graph (``B`` rows) and broadcast, and only the other columns
        (theta_off, theta_ref) are projected per node. Which columns qualify is read off the batch itself, by
        one comparison of every node's row with its graph's first (``x[:, k] == x[:, 0]``, columnwise over the
        whole batch; :func:`graph_columns`): a column counts only where it holds on every graph of the batch,
        so the layer computes the same function whatever the columns hold, whatever the data's layout. A
        caller that knows the layout passes ``graph_columns`` instead; it is checked the same way and a column
        that differs across the nodes of some graph raises ``ValueError``. Found only with :attr:`graph_terms`
        on (off by default: on the 2-core AVX-512 EPYC of ``docs/performance.md`` the split measured slower than
        the per-node products, whose rows are already ``n``, not ``E``, per graph: the finding costs a pass over
        ``x`` and the products left have 2 inputs; measured against the split per-node layer, before the gathered
        one, itself faster than the split, became the default); with them found, phi_e's first layer is split
        whatever :attr:`first_layer` says (the per-graph term is a part of the split layer); never used (the
        per-node computation instead) when ``x`` requires a gradient (the per-graph term would put the gradient
        of a graph's pose on its first node only) or under ``torch.compile``.

        The tests check it against :meth:`forward` (PyG's ``propagate``), values and gradients.

        :attr:`gemm` picks the products (:data:`GEMMS`); :attr:`chunk_rows` runs both MLPs after their
        first layers over blocks of rows that stay in the caches, recomputed in the backward pass
        (:func:`graphmatic_pl.models.kernels.chunked_mlp`; float32 and float64; phi_e's not with
        :attr:`message_dtype`) where a layer has more rows than one block; with :attr:`message_dtype` set
        (``torch.bfloat16``), phi_e runs under autocast in that dtype and its messages are cast back
        before they are summed; phi_v always runs in the input's dtype, so the predicted angle (and, in
        RG mode, the reference it refines) keeps full precision.

        Args:
            x: node features, shape ``(B, n, F_v)``.
            edge_attr: edge features, shape ``(B, E, F_e)``, in ``template``'s edge order.
            template: ``(2, E)`` sender and receiver of every edge of one graph (node indices in ``0..n-1``).
            graph_columns: node columns that are the same on every node of each graph, checked (default:
                ``None``: found in ``x`` with :attr:`graph_terms` on, none with it off; ``[]``: none).

        Returns:
            ``(B, n, out_channels)``.
        """
        sender, receiver = (template[0], template[1]) if self.flow == "source_to_target" else (template[1],
                                                                                                template[0])
        if self.first_layer not in FIRST_LAYERS:
            raise ValueError(f"first_layer {self.first_layer!r}: expected one of {', '.join(FIRST_LAYERS)}")
        linear = GEMMS[self.gemm]
        split = self._split_columns(x, graph_columns)
        edges = edge_attr.transpose(0, 1).contiguous()  # (E, B, F_e)
        if split is None:
            nodes, pose = x.transpose(0, 1).contiguous(), None  # (n, B, F_v)
        else:
            nodes, pose = _take(x, split[1]).transpose(0, 1).contiguous(), _take(x[:, 0], split[0])
        with torch.autocast(x.device.type, dtype=self.message_dtype or torch.float32,
                            enabled=self.message_dtype is not None):
            messages = self._messages_uniform(nodes, edges, sender, receiver, linear, pose, split).to(x.dtype)
        messages = self._bottleneck(self.times_lengths(messages, edges))
        aggregated = messages.new_zeros(x.shape[1], x.shape[0], self.message_channels)
        aggregated = aggregated.index_add_(0, receiver, messages)
        v = self.phi_v.lins[0]
        if split is None:
            h = linear(torch.cat([nodes, aggregated], dim=-1), v.weight, v.bias)
        else:
            w_nodes, w_messages = v.weight.split([self.node_channels, self.message_channels], dim=1)
            w = torch.cat([_take(w_nodes, split[1]), w_messages], dim=1)
            h = linear(torch.cat([nodes, aggregated], dim=-1) if nodes.shape[-1] else aggregated, w)
            h += linear(pose, _take(w_nodes, split[0]), v.bias)  # once per graph, broadcast over the nodes
        out = _mlp_after_first(self.phi_v, h, linear, self.chunk_rows)  # in the input's dtype, whatever phi_e's
        return out.transpose(0, 1)

    def _split_columns(self, x: Tensor, columns: Sequence[int] | None) -> tuple[Columns, Columns] | None:
        """``(per-graph columns, per-node columns)`` of ``x`` (``(B, n, F)``) for :meth:`forward_uniform`, or
        ``None`` for the per-node computation; ``columns`` given are checked and used, else found in ``x`` if
        :attr:`graph_terms` is on."""
        if columns is not None:
            columns = sorted({int(c) for c in columns})
            same = graph_columns(x)
            if columns and not bool(same[columns].all()):
                raise ValueError(f"graph_columns {columns}: not the same on every node of each graph of the batch "
                                 f"(the columns that are: {same.nonzero().flatten().tolist()})")
        elif self.graph_terms:
            columns = graph_columns(x).nonzero().flatten().tolist()
        if not columns or x.requires_grad or torch.compiler.is_compiling() or x.shape[1] < 2:
            return None
        others = [c for c in range(x.shape[-1]) if c not in set(columns)]
        return _as_columns(columns, x.device), _as_columns(others, x.device)

    def _chunk_rows(self) -> int | None:
        """phi_e's blocks: none where it runs in :attr:`message_dtype` (autocast; phi_v takes :attr:`chunk_rows`
        as it is, in the input's dtype)."""
        return self.chunk_rows if self.message_dtype is None else None

    def _messages_uniform(self, nodes: Tensor, edges: Tensor, sender: Tensor, receiver: Tensor, linear: Callable,
                          pose: Tensor | None = None, split: tuple[Columns, Columns] | None = None) -> Tensor:
        """phi_e of every edge, node-major: ``(E, B, message_channels)`` (times the lengths' ``L`` with
        :attr:`length_columns`: :meth:`times_lengths` makes them messages) from nodes ``(n, B, F)`` and edges
        ``(E, B, F_e)``, the first layer as :attr:`first_layer` says (on the gathered edges, or split into its
        sender, receiver and edge blocks); with ``split`` (the per-graph columns, always the split layer), ``nodes``
        hold the per-node columns only and ``pose`` ``(B, P)`` the per-graph ones (see :meth:`forward_uniform`)."""
        first = self.phi_e.lins[0]
        if split is None and self.first_layer == "gather":
            # the two ends' node features gathered per edge (F_v columns, not the layer's H) and one product
            h = linear(torch.cat([nodes.index_select(0, sender), nodes.index_select(0, receiver), edges], dim=-1),
                       first.weight, first.bias)
            return _mlp_after_first(self.phi_e, h, linear, self._chunk_rows())
        # the split layer: its blocks (a masked weight is computed once, on this one read of first.weight)
        w_sender, w_receiver, w_edge = first.weight.split([self.node_channels, self.node_channels,
                                                           self.edge_channels], dim=1)
        if split is None:
            h = (linear(nodes, w_sender).index_select(0, sender) + linear(nodes, w_receiver, first.bias)
                 .index_select(0, receiver) + linear(edges, w_edge))
            return _mlp_after_first(self.phi_e, h, linear, self._chunk_rows())
        # every edge has one sender and one receiver of its own graph: the pose's part of both, once per graph
        graph = linear(pose, _take(w_sender, split[0]) + _take(w_receiver, split[0]), first.bias)  # (B, H)
        if nodes.shape[-1]:
            # added to the receivers' projections (n rows, not E): each edge gets it once, through its receiver
            receivers = linear(nodes, _take(w_receiver, split[1])) + graph
            h = (linear(nodes, _take(w_sender, split[1])).index_select(0, sender)
                 + receivers.index_select(0, receiver) + linear(edges, w_edge))
        else:
            h = linear(edges, w_edge) + graph
        return _mlp_after_first(self.phi_e, h, linear, self._chunk_rows())

    def edge_messages(self, x: Tensor, edge_index: Tensor, edge_attr: Tensor) -> Tensor:
        """Returns the per-edge messages :math:`\\mathbf{m}_{ij}` of shape ``(E, message_channels)``.

        Row ``k`` is the message sent along edge ``edge_index[:, k]``, in the
        same order as :obj:`edge_attr`. Useful for distilling :math:`\\phi_e`
        into symbolic expressions.
        """
        if not isinstance(edge_index, Tensor) or edge_index.dim() != 2 or edge_index.size(0) != 2:
            raise ValueError("edge_messages expects a dense edge_index tensor of shape (2, E)")
        # Sender/receiver rows depend on the message-passing direction.
        sender, receiver = (0, 1) if self.flow == "source_to_target" else (1, 0)
        x_j = x.index_select(0, edge_index[sender])
        x_i = x.index_select(0, edge_index[receiver])
        # phi_e's output itself: with the KL bottleneck, the means, not a sample (in training mode too)
        return self.edge_model(torch.cat([x_j, x_i, edge_attr], dim=-1))

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}(node_channels={self.node_channels}, "
            f"edge_channels={self.edge_channels}, out_channels={self.out_channels}, "
            f"message_channels={self.message_channels}, hidden_layers={self.hidden_layers}, "
            f"hidden_units={self.hidden_units}"
            + (f", length_columns={self.length_columns})" if self.length_columns is not None else ")")
        )
