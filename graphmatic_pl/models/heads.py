"""Heads that return several joint configurations per target pose (``model.head``): the generative DE model.

A 6-DOF pose has up to 16 IK solutions (median 8 on the paper's ``dof6``); one regressed answer lands between them.
A head here turns the layer's per-joint output into K candidate configurations per graph, trained so that the K
spread over the solutions the data holds:

- :class:`HypothesesHead` (``wta``): K hypotheses per joint, ``(sin, cos)`` each, trained with the relaxed
  winner-takes-all loss of Rupprecht et al. (ICCV 2017, "Learning in an uncertain world"): the hypothesis closest
  to the true angles takes ``1 - epsilon`` of the angle loss, every other ``epsilon / (K - 1)``, so that no
  hypothesis is left untrained;
- :class:`VonMisesHead` (``von_mises``): a mixture of K components on the torus, each a product of one von Mises
  distribution per joint (mean direction as ``(sin, cos)``, concentration), with per-graph component weights (the
  mean of the nodes' logits), trained by the negative log-likelihood of the true angles; its component means are
  its K modes, and it draws any number of samples;
- :class:`FlowHead` (``flow``): IKFlow's idea on the torus, a conditional normalizing flow over the n joint angles,
  zuko's neural circular spline flow (``zuko.flows.NCSF``, Rezende et al. 2020's circular splines, autoregressive),
  conditioned on the graph's node outputs (``FLOW_CONTEXT`` numbers per joint, concatenated in joint order), trained
  by the negative log-likelihood of the true angles; its K candidates are K samples. zuko rather than hand-written
  coupling layers: it is maintained, has the circular splines the torus needs (normflows' and FrEIA's flows are on
  R^n), and is pure PyTorch.

Both take an optional forward-kinematics term: the FK loss of every candidate on each graph's own chain, averaged
over the K, so that every candidate is pulled onto a solution. ``theta_true`` (``batch.y``) enters the losses
only, never the inputs. A head is an option of the one module (``model.head``, ``model.hypotheses``), not a copy.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor
from torch_geometric.data import Batch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.losses import batch_dh

__all__ = ["MultiHead", "HypothesesHead", "VonMisesHead", "FlowHead", "HEADS", "output_head", "fk_errors",
           "wta_weights"]

#: Share of the winner-takes-all angle loss spread over the hypotheses that did not win (Rupprecht et al.).
WTA_EPSILON = 0.05
#: Context numbers per joint the layer hands the flow head.
FLOW_CONTEXT = 8
#: The flow's transforms and the width of the two hidden layers of each transform's network (``model.flow_transforms``,
#: ``model.flow_hidden``): the sizes every flow checkpoint before these options had.
FLOW_TRANSFORMS, FLOW_HIDDEN = 3, 64
#: Samples per graph of the flow head's FK loss in training (each an autoregressive pass per joint).
FLOW_LOSS_SAMPLES = 4
#: The smallest von Mises concentration (a component never becomes wider than about 570 degrees of spread).
MIN_CONCENTRATION = 0.01


def fk_errors(theta: Tensor, batch: Batch) -> Tensor:
    """Per graph and candidate the FK error of ``theta`` (B, K, n) on each graph's own chain (``batch.dh``) against
    its target (``batch.pose``): (B, K), ``|p - p_t|² + |R - R_t|_F² / 2`` as
    :func:`graphmatic_pl.models.losses.fk_loss` weighs it, in ``theta``'s dtype."""
    from graphmatic_pl.kinematics.jacobian import dh_pose
    from graphmatic_pl.kinematics.pose import quat_to_matrix

    dh = batch_dh(batch, "model.head")
    from graphmatic_pl.data.features import chain_rows

    size, count, n = theta.shape
    rows = chain_rows(dh.to(theta.dtype).repeat_interleave(count, dim=0))
    position, rotation = dh_pose(theta.reshape(size * count, n), **rows)
    target_position = batch.pose[:, :3].to(theta.dtype).repeat_interleave(count, dim=0)
    target = quat_to_matrix(batch.pose[:, 6:10].to(theta.dtype)).repeat_interleave(count, dim=0)
    error = (position - target_position).square().sum(-1) + 0.5 * (rotation - target).square().sum((-1, -2))
    return error.reshape(size, count)


def solution_weights(batch: Batch) -> Tensor:
    """Per graph (B,) the weight that makes every IK solution of a pose equally likely in training
    (``model.balance_solutions``): the volume factor of its arm's map from joint angles to poses at its true angles,
    the product of the singular values of J~ (sqrt(det(J~^T J~)) up to 6 joints, ``|det J|`` at 6, sqrt(det(J~
    J~^T)) beyond: a redundant arm's solutions of a pose are a manifold, weighed by the coarea factor), J~ the
    geometric Jacobian with its linear rows divided by the arm's reach (the sum of its ``|a|`` and ``|d|``: the same
    weight for a scaled copy of the arm), over the batch's mean. Data drawn uniformly in joint space give solution
    i of a pose the conditional probability ``(1 / v_i) / sum_j (1 / v_j)`` (the pose density of each branch is the
    angles' over its volume factor ``v``: solutions near a singularity dominate); weighted by ``v`` it is uniform
    over the solutions. Float64, no gradient (the weights are the data's, not the model's); ``theta_true`` enters
    the loss only."""
    from graphmatic_pl.data.features import chain_rows
    from graphmatic_pl.kinematics.jacobian import dh_kinematics

    dh = batch_dh(batch, "model.balance_solutions")
    with torch.no_grad():
        size, n = dh.shape[:2]
        rows = chain_rows(dh.double())
        _, _, jacobian = dh_kinematics(batch.y.reshape(size, n).double(), **rows)
        reach = (rows["a"].abs() + rows["d"].abs()).sum(-1).clamp_min(1e-12)
        jacobian = torch.cat([jacobian[:, :3] / reach[:, None, None], jacobian[:, 3:]], dim=1)
        volume = torch.linalg.svdvals(jacobian).prod(-1)
        return volume / volume.mean().clamp_min(1e-300)


def _mean(values: Tensor, weights: Tensor | None) -> Tensor:
    """The mean of per-graph ``values`` (B,), weighted by ``weights`` (B,) where given."""
    if weights is None:
        return values.mean()
    weights = weights.to(values.dtype)
    return (values * weights).sum() / weights.sum().clamp_min(1e-300)


def wta_weights(errors: Tensor, epsilon: float = WTA_EPSILON) -> Tensor:
    """The relaxed winner-takes-all weights of per-hypothesis losses ``errors`` (B, K): ``1 - epsilon`` for each row's
    smallest, ``epsilon / (K - 1)`` for the others (1 for a single hypothesis). Constant in the gradient."""
    count = errors.shape[-1]
    if count == 1:
        return torch.ones_like(errors)
    winner = F.one_hot(errors.detach().argmin(-1), count).to(errors.dtype)
    return winner * (1 - epsilon) + (1 - winner) * (epsilon / (count - 1))


class MultiHead:
    """K configurations per graph from the layer's output (total nodes, :attr:`channels`).

    Attributes:
        hypotheses: K, the configurations of one forward pass.
        channels: the layer's outputs per node.
    """

    #: Whether its candidates are independent draws (the flow's) rather than ranked hypotheses.
    draws = False

    channels_per_hypothesis = 2

    def __init__(self, hypotheses: int) -> None:
        self.hypotheses = hypotheses
        self.channels = self.channels_per_hypothesis * hypotheses
        #: weight the angle term by :func:`solution_weights` (``model.balance_solutions``)
        self.balance = False

    def build(self, joints: int | None) -> torch.nn.Module | None:
        """The head's own parameters for arms of ``joints`` joints, registered by the module (``None``: none)."""
        return None

    def _split(self, output: Tensor, batch: Batch) -> Tensor:
        """``output`` as (B, K, n, channels per hypothesis)."""
        size = batch.num_graphs
        n = output.shape[0] // size
        return output.reshape(size, n, self.hypotheses, -1).transpose(1, 2)

    def candidates(self, output: Tensor, batch: Batch) -> tuple[Tensor, Tensor | None]:
        """The K configurations (B, K, n), radians in [0, 2 pi), and their log-weights (B, K) (``None``: unweighted);
        a weighted head's are ordered by weight, most probable first."""
        raise NotImplementedError

    def angle_term(self, output: Tensor, batch: Batch, weights: Tensor | None = None) -> Tensor:
        """The head's loss against the true angles ``batch.y`` (the ``angle_loss`` part): the mean over the graphs,
        weighted by ``weights`` (B,) where given."""
        raise NotImplementedError

    def sample(self, output: Tensor, batch: Batch, count: int, generator: torch.Generator | None = None) -> Tensor:
        """``count`` configurations per graph (B, count, n): the K candidates first, then draws around them."""
        theta, log_weights = self.candidates(output, batch)
        if count <= self.hypotheses:
            return theta[:, :count]
        extra = count - self.hypotheses
        size = theta.shape[0]
        probs = (log_weights.exp() if log_weights is not None
                 else theta.new_full((size, self.hypotheses), 1 / self.hypotheses))
        where = generator.device if generator is not None else probs.device  # the generator's device draws
        pick = torch.multinomial(probs.float().to(where), extra, replacement=True, generator=generator)
        pick = pick.to(theta.device)
        centre = theta.gather(1, pick[:, :, None].expand(-1, -1, theta.shape[-1]))
        return torch.cat([theta, centre + self._spread(output, batch, pick, generator)], dim=1)

    def _spread(self, output: Tensor, batch: Batch, pick: Tensor, generator: torch.Generator | None) -> Tensor:
        """Offsets (B, extra, n) of the draws around the picked candidates ``pick`` (B, extra)."""
        size, extra = pick.shape
        n = output.shape[0] // size
        noise = torch.randn(size, extra, n, generator=generator, dtype=torch.float64,
                            device=generator.device if generator is not None else "cpu")
        return (0.2 * noise).to(output.device, output.dtype)

    def preview(self, output: Tensor, batch: Batch) -> Tensor:
        """What training and validation steps report as the prediction (their R²): :meth:`select`, or a cheaper
        stand-in where drawing every candidate is costly (the flow's one sample)."""
        return self.select(output, batch)

    def select(self, output: Tensor, batch: Batch) -> Tensor:
        """The candidate of each graph whose pose is closest to the target by FK (no true angles used): (B, n)."""
        theta, _ = self.candidates(output, batch)
        best = fk_errors(theta.detach(), batch).argmin(-1)
        return theta[torch.arange(theta.shape[0], device=theta.device), best]

    def objective(self, output: Tensor, batch: Batch, weights: dict[str, float]) -> dict[str, Tensor]:
        """The parts of the training objective: ``angle_loss`` (:meth:`angle_term`) and ``pose_loss`` (the FK loss
        averaged over the K candidates), each computed where its weight is not 0."""
        parts = {}
        if weights.get("angle_loss"):
            parts["angle_loss"] = self.angle_term(output, batch, solution_weights(batch) if self.balance else None)
        if weights.get("pose_loss"):
            parts["pose_loss"] = fk_errors(self.loss_candidates(output, batch), batch).mean()
        return parts

    def loss_candidates(self, output: Tensor, batch: Batch) -> Tensor:
        """The configurations (B, K', n) whose FK loss is the ``pose_loss`` part, differentiable: the K candidates."""
        return self.candidates(output, batch)[0]


def _direction(pair: Tensor) -> Tensor:
    """Angles in [0, 2 pi) of ``(sin, cos)`` pairs (..., 2) (the scale does not matter)."""
    return torch.remainder(torch.atan2(pair[..., 0], pair[..., 1]), 2 * math.pi)


class HypothesesHead(MultiHead):
    """``model.head: wta``: K hypotheses of ``(sin, cos)`` per joint, trained by the relaxed winner-takes-all MSE."""

    def candidates(self, output: Tensor, batch: Batch) -> tuple[Tensor, None]:
        return _direction(self._split(output, batch)), None

    def angle_term(self, output: Tensor, batch: Batch, weights: Tensor | None = None) -> Tensor:
        pairs = self._split(output, batch)
        theta = batch.y.reshape(pairs.shape[0], 1, pairs.shape[2])
        truth = torch.stack([torch.sin(theta), torch.cos(theta)], dim=-1)
        errors = (pairs - truth).square().mean((-1, -2))  # (B, K): each hypothesis' MSE, as the single head's
        return _mean((wta_weights(errors) * errors).sum(-1), weights)


class VonMisesHead(MultiHead):
    """``model.head: von_mises``: a K-component mixture of per-joint von Mises distributions.

    Per node and component the layer outputs a mean direction ``(sin, cos)``, a raw concentration
    (``kappa = softplus(raw) + 0.01``) and a logit; a graph's component weights are the softmax of its nodes' mean
    logits."""

    channels_per_hypothesis = 4

    def _parameters(self, output: Tensor, batch: Batch) -> tuple[Tensor, Tensor, Tensor]:
        """Means (B, K, n), concentrations (B, K, n) and log-weights (B, K)."""
        parts = self._split(output, batch)
        mean = _direction(parts[..., :2])
        kappa = F.softplus(parts[..., 2]) + MIN_CONCENTRATION
        log_weights = torch.log_softmax(parts[..., 3].mean(-1), dim=-1)
        return mean, kappa, log_weights

    def candidates(self, output: Tensor, batch: Batch) -> tuple[Tensor, Tensor]:
        mean, _, log_weights = self._parameters(output, batch)
        order = log_weights.argsort(-1, descending=True)
        return mean.gather(1, order[:, :, None].expand_as(mean)), log_weights.gather(1, order)

    def angle_term(self, output: Tensor, batch: Batch, weights: Tensor | None = None) -> Tensor:
        """The mean negative log-likelihood of the true angles, per joint (nats)."""
        mean, kappa, log_weights = self._parameters(output, batch)
        theta = batch.y.reshape(mean.shape[0], 1, mean.shape[2]).to(mean.dtype)
        # log vM = kappa cos(theta - mu) - log(2 pi I0(kappa)), with I0(k) = i0e(k) e^k for large kappa.
        log_density = kappa * (torch.cos(theta - mean) - 1) - torch.log(2 * math.pi * torch.special.i0e(kappa))
        log_likelihood = torch.logsumexp(log_weights + log_density.sum(-1), dim=-1)
        return -_mean(log_likelihood, weights) / mean.shape[2]

    def _spread(self, output: Tensor, batch: Batch, pick: Tensor, generator: torch.Generator | None) -> Tensor:
        # Draws from the picked components: von Mises around their means, by their own concentrations.
        mean, kappa, log_weights = self._parameters(output, batch)
        order = log_weights.argsort(-1, descending=True)
        kappa = kappa.gather(1, order[:, :, None].expand_as(kappa))
        chosen = kappa.gather(1, pick[:, :, None].expand(-1, -1, kappa.shape[-1])).double().cpu()
        # torch.distributions.VonMises takes no generator; its rejection sampler is seeded through the global one.
        if generator is not None:
            state = torch.random.get_rng_state()
            _seed_global(int(torch.randint(2**62, (1,), generator=generator)), chosen.device)
        try:
            offset = torch.distributions.VonMises(torch.zeros_like(chosen), chosen).sample()
        finally:
            if generator is not None:
                torch.random.set_rng_state(state)
        return offset.to(output.device, output.dtype)


def _seed_global(seed: int, device: torch.device) -> None:
    """Seed the global generator that draws on ``device`` take (zuko's and VonMises' samplers take no generator):
    on the CPU the CPU's alone, the same draws as ``torch.manual_seed``, which also seeds every accelerator's and,
    where none is initialised, queues a lazy call for each with a formatted stack trace (torch/cuda/__init__.py,
    ``_lazy_call``): 155 us a call against 1.8 (one core of the AMD EPYC), on every pose ``solve`` draws for."""
    if device.type == "cpu":
        torch.default_generator.manual_seed(seed)
    else:
        torch.manual_seed(seed)


class FlowHead(MultiHead):
    """``model.head: flow``: a conditional neural circular spline flow over the joint angles (zuko)."""

    #: Its candidates are independent draws (not ranked hypotheses): :func:`graphmatic_pl.solve` draws several per
    #: refined candidate and refines the most spread out (``draws``).
    draws = True

    def __init__(self, hypotheses: int, passes: int | None = None, transforms: int = FLOW_TRANSFORMS,
                 hidden: int = FLOW_HIDDEN) -> None:
        super().__init__(hypotheses)
        self.channels = FLOW_CONTEXT
        self.passes = passes
        self.transforms, self.hidden = transforms, hidden
        self.network: torch.nn.Module | None = None

    def build(self, joints: int | None) -> torch.nn.Module:
        if joints is None:
            raise UserInputError("model.head 'flow' is a distribution over the joints: it needs model.joints (linked "
                                 "from the data's family on the command line)")
        try:
            import zuko
        except ImportError:
            raise UserInputError("model.head 'flow' uses zuko's circular spline flows: pip install "
                                 "'graphmatic_pl[flow]' (or zuko)") from None
        if self.passes is not None and not 1 <= self.passes <= joints:
            raise UserInputError(f"model.flow_passes {self.passes}: expected 1 to the {joints} joints, or null (one "
                                 "per joint)")
        self.network = zuko.flows.NCSF(features=joints, context=joints * FLOW_CONTEXT, transforms=self.transforms,
                                       hidden_features=[self.hidden, self.hidden], passes=self.passes)
        return self.network

    def _flow(self, output: Tensor, batch: Batch):
        context = output.reshape(batch.num_graphs, -1)
        return self.network(context.to(next(self.network.parameters()).dtype))

    def _draw(self, output: Tensor, batch: Batch, count: int, generator: torch.Generator | None,
              grad: bool = False) -> Tensor:
        flow = self._flow(output, batch)
        with torch.random.fork_rng(devices=[]):
            if generator is not None:
                _seed_global(int(torch.randint(2**62, (1,), generator=generator)), output.device)
            theta = flow.rsample((count,)) if grad else flow.sample((count,))
        return torch.remainder(theta.transpose(0, 1), 2 * math.pi).to(output.dtype)

    def candidates(self, output: Tensor, batch: Batch) -> tuple[Tensor, None]:
        # Reproducible: the same graphs give the same K samples (the flow's noise seeded by a fixed generator).
        return self._draw(output, batch, self.hypotheses, torch.Generator().manual_seed(0)), None

    def preview(self, output: Tensor, batch: Batch) -> Tensor:
        # one sample, not the K of select: sampling inverts the autoregressive splines joint by joint, about 6x a
        # likelihood pass per sample (32 samples of 1000 graphs: 3.0 s on one EPYC core, the likelihood 0.5 s)
        return self._draw(output, batch, 1, torch.Generator().manual_seed(0))[:, 0]

    def sample(self, output: Tensor, batch: Batch, count: int, generator: torch.Generator | None = None) -> Tensor:
        seeded = generator if generator is not None else torch.Generator().manual_seed(0)
        return self._draw(output, batch, count, seeded)

    def angle_term(self, output: Tensor, batch: Batch, weights: Tensor | None = None) -> Tensor:
        """The mean negative log-likelihood of the true angles, per joint (nats), in [-pi, pi)."""
        flow = self._flow(output, batch)
        theta = batch.y.reshape(batch.num_graphs, -1).to(next(self.network.parameters()).dtype)
        theta = torch.remainder(theta + math.pi, 2 * math.pi) - math.pi
        return -_mean(flow.log_prob(theta), weights) / theta.shape[-1]

    def loss_candidates(self, output: Tensor, batch: Batch) -> Tensor:
        # a few reparametrized samples, not K: each one inverts the splines joint by joint
        return self._draw(output, batch, FLOW_LOSS_SAMPLES, None, grad=True)


#: Values of ``model.head`` other than ``single`` (one configuration, the paper's) and their classes.
HEADS: dict[str, type[MultiHead]] = {"wta": HypothesesHead, "von_mises": VonMisesHead, "flow": FlowHead}


def output_head(name: str, hypotheses: int, target: str, flow_passes: int | None = None,
                flow_transforms: int = FLOW_TRANSFORMS, flow_hidden: int = FLOW_HIDDEN) -> MultiHead | None:
    """The head named ``name`` with ``hypotheses`` candidates, or ``None`` for ``single``; ``flow_passes``,
    ``flow_transforms`` and ``flow_hidden``: the flow head's (:class:`FlowHead`).

    Raises:
        UserInputError: an unknown name, fewer than one hypothesis, a ``single`` head with more than one, a
            ``wta`` or ``von_mises`` head on a target that is not ``sincos`` (the flow outputs angles itself),
            ``flow_passes``, ``flow_transforms`` or ``flow_hidden`` set on another head than the flow, or the latter
            two below 1.
    """
    if flow_passes is not None and name != "flow":
        raise UserInputError(f"model.flow_passes {flow_passes}: only the flow head samples in passes (model.head "
                             f"'{name}'); leave it null")
    for key, value, default in (("flow_transforms", flow_transforms, FLOW_TRANSFORMS),
                                ("flow_hidden", flow_hidden, FLOW_HIDDEN)):
        if value < 1:
            raise UserInputError(f"model.{key} {value}: expected >= 1")
        if value != default and name != "flow":
            raise UserInputError(f"model.{key} {value}: only the flow head has it (model.head '{name}'); leave it "
                                 f"at {default}")
    if name != "single" and name not in HEADS:
        raise UserInputError(f"model.head '{name}': expected one of single, {', '.join(HEADS)}")
    if hypotheses < 1:
        raise UserInputError(f"model.hypotheses {hypotheses}: expected >= 1")
    if name == "single":
        if hypotheses != 1:
            raise UserInputError(f"model.hypotheses {hypotheses}: the single head returns one configuration; set "
                                 f"model.head to one of {', '.join(HEADS)}")
        return None
    if target != "sincos" and name != "flow":
        raise UserInputError(f"model.head '{name}' predicts angles as (sin, cos) pairs: set model.target sincos "
                             f"(got '{target}')")
    if name == "flow":
        return FlowHead(hypotheses, flow_passes, flow_transforms, flow_hidden)
    return HEADS[name](hypotheses)
