"""The studies' own helpers: what they read back from a fit."""

from __future__ import annotations

import pytest

from studies import capacity, training_length


def test_epoch_losses_reads_the_last_value_of_every_epoch_from_tensorboard_events(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    # as Lightning 2.6 logs an epoch-only value: under its own name, with "epoch" at the same step
    writer = SummaryWriter(str(tmp_path))
    for step, epoch, loss in ((9, 0, 0.5), (19, 1, 0.25), (29, 2, 0.125)):
        writer.add_scalar("early_stop/loss", loss, step)
        writer.add_scalar("epoch", epoch, step)
    writer.close()
    writer = SummaryWriter(str(tmp_path))  # a resumed fit logs epoch 2 again, in a second file
    writer.add_scalar("early_stop/loss", 0.1, 29)
    writer.add_scalar("epoch", 2, 29)
    writer.close()
    assert training_length.epoch_losses(tmp_path) == pytest.approx([0.5, 0.25, 0.1])
    assert training_length.paper_loss("rg-n-3-2-32") == 0.0008  # Table I's training loss


def test_capacity_counts_the_parameters_of_both_mlps():
    from graphmatic_pl.models.module import GraphMaticModule

    for units, layers, node in ((35, 4, 8), (17, 2, 7), (70, 8, 8)):
        module = GraphMaticModule(node_channels=node, edge_channels=4, hidden_units=units, hidden_layers=layers)
        assert capacity.parameters(units, layers, node) == sum(p.numel() for p in module.conv.parameters())


def test_the_symbolic_study_summarises_formulas_by_their_worst_held_out_r2():
    from studies import symbolic

    formula = {"complexity": 5, "r2_validation": 0.995, "r2_extrapolation": 0.97}
    result = {"edges": [{"components": [formula, {"expression": "0.1", "held_constant": True},
                                        {**formula, "complexity": 9, "r2_extrapolation": 0.999}]}],
              "nodes": [{"outputs": [{**formula, "complexity": 3, "r2_validation": 0.5}]}],
              "layer_r2": {"validation": 0.9, "extrapolation": 0.8}, "fitted_components": [1, 3], "seconds": 1.0}
    summary = symbolic.formula_summary(result)
    assert summary["formulas"] == 3 and summary["reach_0.99"] == 1  # the constant is not a formula
    assert summary["lowest_r2"] == 0.5 and summary["phi_v_lowest_r2"] == 0.5
    assert summary["median_complexity"] == 5
