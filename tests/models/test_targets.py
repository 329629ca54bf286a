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
