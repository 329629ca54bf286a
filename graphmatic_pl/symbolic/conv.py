"""The distilled layer: phi_e and phi_v replaced by expressions, one per edge type and message component and one
per node and output channel."""

from __future__ import annotations

import torch
from torch import Tensor

from graphmatic_pl.symbolic import expressions

__all__ = ["SymbolicConv"]


class SymbolicConv(torch.nn.Module):
    r"""GraphMatic's layer with symbolic :math:`\phi_e` and :math:`\phi_v`: the same sum aggregation over the same
    edges, every function an expression of named inputs (:mod:`graphmatic_pl.symbolic.record` names them).

    It has no parameters: a module holding one in place of a ``GraphMaticConv`` keeps its state dict, so a
    checkpoint still loads into it.

    Args:
        template: (2, E) sender and receiver of every edge of one graph (the family's topology).
        edge_names: per edge type, the names of phi_e's input columns ``[v_sender, v_receiver, e]``.
        node_names: per node, the names of phi_v's input columns ``[v, m_1 .. m_M]``.
        messages: per edge type, per message component, the expression (sympy-readable text; a number for a
            component held constant).
        outputs: per node, per output channel, the expression.
    """

    def __init__(self, template: Tensor, edge_names: list[list[str]], node_names: list[list[str]],
                 messages: list[list[str]], outputs: list[list[str]]) -> None:
        super().__init__()
        if not (len(edge_names) == len(messages) == template.shape[1]) or len(node_names) != len(outputs):
            raise ValueError("SymbolicConv: one expression list per edge of the template and per node expected")
        self.template = template.cpu().clone()
        self.message_texts, self.output_texts = messages, outputs
        self._messages = [[expressions.to_torch(expressions.parse(t, names), names) for t in row]
                          for names, row in zip(edge_names, messages)]
        self._outputs = [[expressions.to_torch(expressions.parse(t, names), names) for t in row]
                         for names, row in zip(node_names, outputs)]

    def forward_uniform(self, x: Tensor, edge_attr: Tensor, template: Tensor) -> Tensor:
        """``(B, n, out)`` from node features ``(B, n, F)`` and edge features ``(B, E, F_e)``, as
        :meth:`GraphMaticConv.forward_uniform <graphmatic_pl.models.conv.GraphMaticConv.forward_uniform>`;
        evaluated in float64, returned in ``x``'s dtype."""
        if not torch.equal(template.cpu(), self.template):
            raise ValueError("SymbolicConv: the graphs' edges are not those it was distilled on")
        dtype = x.dtype
        x, edge_attr = x.double(), edge_attr.double()
        sender, receiver = template
        inputs = torch.cat([x[:, sender], x[:, receiver], edge_attr], dim=-1)  # (B, E, 2F + F_e)
        messages = torch.stack([torch.stack([f(inputs[:, k]) for f in row], dim=-1)
                                for k, row in enumerate(self._messages)], dim=1)  # (B, E, M)
        aggregated = messages.new_zeros(x.shape[0], x.shape[1], messages.shape[-1]).index_add_(1, receiver, messages)
        nodes = torch.cat([x, aggregated], dim=-1)
        out = torch.stack([torch.stack([f(nodes[:, j]) for f in row], dim=-1)
                           for j, row in enumerate(self._outputs)], dim=1)  # (B, n, out)
        return out.to(dtype)

    def forward(self, x: Tensor, edge_index: Tensor, edge_attr: Tensor) -> Tensor:
        raise ValueError("SymbolicConv evaluates graphs of one topology: batches with an edge_template (a dataset's "
                         "or graph_batch's)")

    def extra_repr(self) -> str:
        return f"edges={self.template.shape[1]}, nodes={len(self.output_texts)}"
