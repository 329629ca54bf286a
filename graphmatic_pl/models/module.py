"""The GraphMatic LightningModule: a :class:`GraphMaticConv` predicting every joint angle (the paper's single layer,
or our rounds of it)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, Literal, Protocol

import lightning as L
import torch
from lightning.pytorch.trainer.states import TrainerFn
from torch import Tensor
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LRScheduler, OneCycleLR, ReduceLROnPlateau
from torch_geometric.data import Batch
from torchmetrics.regression import R2Score

from graphmatic_pl._compat import callable_builds as _builds
from graphmatic_pl._compat import cpu_gemm, cpu_has_native_bf16
from graphmatic_pl.data.features import feedback_error, next_round
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.models.conv import GEMMS, GraphMaticConv
from graphmatic_pl.models.heads import FLOW_HIDDEN, FLOW_TRANSFORMS, output_head
from graphmatic_pl.models.losses import LOSS_WEIGHTS, objective
from graphmatic_pl.models.targets import output_encoding, sliding_nodes

__all__ = ["GraphMaticModule", "OneCycleThenHold", "OptimizerFactory", "LRSchedulerFactory", "adamw", "one_cycle",
           "cpu_has_native_bf16", "ROUND_LOSSES", "LEGACY_HPARAMS"]


#: Values of ``model.message_precision``.
MESSAGE_PRECISIONS = ("auto", "32", "bf16")
#: Values of ``model.round_loss``: which feedback rounds the loss scores.
ROUND_LOSSES = ("every", "last")
#: What a checkpoint written before these options existed was trained and evaluated with: its model loads with them
#: (``on_load_checkpoint``, ``LearnedIK.from_checkpoint``), so that it predicts as its records say.
LEGACY_HPARAMS = {"round_loss": "last", "accept_if_better": False}
#: What a ``ReduceLROnPlateau`` watches unless it names its own ``monitor``: the loss of the early-stop split.
PLATEAU_MONITOR = "early_stop/loss"


class OptimizerFactory(Protocol):
    """``model.optimizer``: builds the optimizer of the module's parameters at the rate ``lr`` (``model.max_lr``).

    LightningCLI's ``OptimizerCallable`` (``Callable[[Iterable], Optimizer]``) with the rate left to the module: an
    optimizer class given in YAML (``class_path`` and ``init_args``) is parsed without its ``lr``, so
    ``model.max_lr`` is the one place the rate is set, whichever optimizer runs.
    """

    def __call__(self, params: Iterable, /, *, lr: float) -> Optimizer: ...


class LRSchedulerFactory(Protocol):
    """``model.lr_scheduler``: builds the schedule of an optimizer.

    LightningCLI's ``LRSchedulerCallable`` (``Callable[[Optimizer], LRScheduler]``), except that a one-cycle schedule
    (a ``OneCycleLR``) is also given its length by the module, ``total_steps`` (``model.schedule_epochs`` epochs of
    steps, see :meth:`GraphMaticModule.configure_optimizers`), so it is parsed without ``total_steps``.
    """

    def __call__(self, optimizer: Optimizer, /, *, total_steps: int = ...) -> LRScheduler: ...


class OneCycleThenHold(OneCycleLR):
    """torch's ``OneCycleLR`` peaking at the optimizer's own rate, holding its final rate once its ``total_steps`` are
    done instead of raising.

    The peak is each parameter group's ``lr`` when the schedule is built (``model.max_lr``). The module ends training
    at the horizon (``model.schedule_epochs``); the hold covers the steps Lightning still takes after that decision
    (the rest of the epoch under ``max_steps``, a validation-only resume).

    Args:
        optimizer: the optimizer, at its peak rate.
        total_steps: the length of the schedule in optimizer steps (filled in by
            :meth:`GraphMaticModule.configure_optimizers`).
        pct_start, anneal_strategy, cycle_momentum, base_momentum, max_momentum, div_factor, final_div_factor,
            three_phase, last_epoch: as ``OneCycleLR``'s (defaults: torch's; 30 % of the steps rising from
            ``lr / 25``, then falling to ``lr / 25 / 1e4``).
    """

    def __init__(self, optimizer: Optimizer, total_steps: int, pct_start: float = 0.3,
                 anneal_strategy: Literal["cos", "linear"] = "cos", cycle_momentum: bool = True,
                 base_momentum: float = 0.85, max_momentum: float = 0.95, div_factor: float = 25.0,
                 final_div_factor: float = 1e4, three_phase: bool = False, last_epoch: int = -1) -> None:
        super().__init__(optimizer, max_lr=[group["lr"] for group in optimizer.param_groups], total_steps=total_steps,
                         pct_start=pct_start, anneal_strategy=anneal_strategy, cycle_momentum=cycle_momentum,
                         base_momentum=base_momentum, max_momentum=max_momentum, div_factor=div_factor,
                         final_div_factor=final_div_factor, three_phase=three_phase, last_epoch=last_epoch)

    def step(self, epoch: int | None = None) -> None:
        # The last phase ends at step total_steps - 1; torch extrapolates its cosine beyond, then raises.
        if self.last_epoch < self.total_steps - 1:
            super().step()


# The plain-Python defaults are functions, not classes: jsonargparse 4.54 refuses a config's class_path for a
# callable whose default is a class once defaults.yaml is read as a default config file.

def adamw(params: Iterable, *, lr: float) -> torch.optim.AdamW:
    """The plain-Python default of ``model.optimizer``: torch's ``AdamW`` at ``lr``, otherwise at torch's defaults
    (weight decay 0.01); ``configs/defaults.yaml`` gives the same, fused."""
    return torch.optim.AdamW(params, lr=lr)


def one_cycle(optimizer: Optimizer, *, total_steps: int) -> OneCycleThenHold:
    """The plain-Python default of ``model.lr_scheduler``: :class:`OneCycleThenHold` at torch's defaults."""
    return OneCycleThenHold(optimizer, total_steps)


class GraphMaticModule(L.LightningModule):
    """GraphMatic inverse kinematics: the angle loss (MSE of the target) and, ours, a forward-kinematics loss; an
    optimizer at the rate ``max_lr``, and a schedule.

    Args:
        node_channels: node feature size; linked from the data (7 for DE, 8 for RG).
        edge_channels: edge feature size; linked from the data (``data.edge_features``).
        hidden_layers: hidden layers ``l`` of phi_e and phi_v (paper: 2 for 3 DOF, 4 for 5-6 DOF).
        hidden_units: units ``n`` per hidden layer (paper: 22, 32, 42; 35).
        message_size: size of the message vector m_ij (paper: 6).
        max_lr: the learning rate the optimizer is built with: the peak of a one-cycle schedule, the rate itself
            without a schedule, the initial rate of ``ReduceLROnPlateau`` (paper: "max. learning rate 0.002").
        schedule_epochs: the one-cycle horizon in epochs: the schedule spans this many epochs of steps and training
            ends with it, as it does at ``trainer.max_epochs``; ignored by other schedules (default: ``None``: the
            one-cycle spans the whole fit, ``trainer.estimated_stepping_batches``).
        optimizer: builds the optimizer, called as ``optimizer(parameters, lr=max_lr)``
            (:class:`OptimizerFactory`; default: :func:`adamw`, torch's ``AdamW``; ``configs/defaults.yaml`` makes it
            fused).
        lr_scheduler: builds the schedule, called as ``lr_scheduler(optimizer)``, a one-cycle one (a ``OneCycleLR``)
            as ``lr_scheduler(optimizer, total_steps=...)`` and stepped every batch, any other every epoch; a
            ``ReduceLROnPlateau`` watches its own ``monitor`` if it has one, else ``early_stop/loss``; ``None``
            keeps ``max_lr`` throughout (:class:`LRSchedulerFactory`; default: :func:`one_cycle`, a
            :class:`OneCycleThenHold`).
        compile: run the layer's fast path through ``torch.compile`` (the layer, not this module: compiling
            a LightningModule breaks ``self.log``) (default: ``False``; ``docs/performance.md`` measures it).
        message_precision: ``"auto"``, ``"32"`` or ``"bf16"``: the dtype of phi_e's hidden layers on the fast
            path; phi_v always runs in float32. ``"auto"`` is ``"bf16"`` when training on a CPU with native
            bfloat16 products (AVX-512 BF16 or AMX, :func:`cpu_has_native_bf16`) and ``"32"`` elsewhere, GPUs
            included, where it is not measured yet (default: ``"auto"``; ``docs/training.md`` compares the
            learned models, ``docs/performance.md`` the speed).
        gemm: ``"auto"``, ``"onednn"`` or ``"aten"``: what computes the fast path's float32 products
            (:data:`graphmatic_pl.models.conv.GEMMS`); ``"auto"`` is oneDNN on a CPU with AVX-512 and ATen (MKL)
            elsewhere, as measured (:func:`graphmatic_pl._compat.cpu_gemm`, ``docs/performance.md``) (default:
            ``"auto"``).
        chunk_rows: run the fast path's MLPs in float32 over blocks of this many rows, recomputing each block's
            activations in the backward pass instead of keeping them (:func:`graphmatic_pl.models.kernels.chunked_mlp`;
            the same function; ``docs/performance.md`` measures it), where a layer has more rows than one block;
            not used for phi_e where it runs in bfloat16 (``message_precision``: phi_v is float32 there too) or under
            autocast (default: ``None``, whole tensors; a model loaded for inference on the CPU,
            :meth:`graphmatic_pl.ik.LearnedIK.from_checkpoint`, takes blocks of 4,096 rows).
        target: what the layer outputs and the loss compares (:data:`graphmatic_pl.models.targets.TARGETS`):
            ``"angle"``, theta itself (the paper's); ``"residual"`` (ours, RG only), the residual
            ``wrap(theta - theta_ref)`` in [-pi, pi), the angle being ``theta_ref + residual``; ``"sincos"``
            (ours), ``(sin theta, cos theta)`` (two outputs per node), the angle being their ``atan2`` in
            [0, 2 pi). The MSE is on the output; ``forward``, the metrics and the predictions are angles whatever
            the target (default: ``"angle"``).
        head: how many configurations one pass returns per pose (ours, DE, :mod:`graphmatic_pl.models.heads`):
            ``"single"``, one (the paper's); ``"wta"``, ``hypotheses`` of them, trained by the relaxed
            winner-takes-all angle loss; ``"von_mises"``, the means of a ``hypotheses``-component von Mises mixture,
            trained by its negative log-likelihood (the ``angle_loss`` part); ``"flow"``, ``hypotheses`` samples of a
            conditional circular spline flow over the joints (zuko), trained by its negative log-likelihood. All need
            ``target: sincos``; with ``pose_loss`` every candidate's FK loss is averaged in (4 samples' for the
            flow). ``forward`` returns the candidate closest to the target by FK, :meth:`candidates` all of them
            (default: ``"single"``).
        hypotheses: candidates per pose of a multi ``head`` (default: 1).
        flow_passes: the flow head's passes to sample (zuko's ``passes``): ``None``, one per joint (autoregressive,
            each joint conditioned on all before it); 2, the joints in two groups (a coupling flow), sampling in 2
            sequential passes per transform instead of one per joint (``docs/models.md`` measures both) (default:
            ``None``).
        flow_transforms: the flow head's transforms (zuko's ``transforms``; default: 3).
        flow_hidden: the width of the two hidden layers of each of the flow's transform networks (default: 64).
        balance_solutions: a multi ``head``'s angle term weighted per sample by its arm's volume factor at its true
            angles (:func:`graphmatic_pl.models.heads.solution_weights`), so that every solution of a pose is equally
            likely in training; without it, data drawn uniformly in joint space favour the solutions near a
            singularity (``docs/models.md``) (default: ``False``).
        joints: joints of the family's arms, linked from the data (``data.num_joints``); needed by the flow head
            (default: ``None``).
        rounds: feedback rounds (ours; graphs built with ``data.feedback``): round 1 is the layer on the data's
            graphs; every further round applies the same layer (shared weights) to the graphs rebuilt with the last
            round's angles as theta_ref and their pose error as the feedback
            (:func:`graphmatic_pl.data.features.next_round`), a learned iterative solver; the loss scores the rounds
            ``round_loss`` says (default: 1, the paper's single pass).
        round_loss: ``"every"``: the training loss is the mean of every feedback round's loss, so that each round
            learns to improve on the one before it; ``"last"``: the last round's alone, the earlier ones without
            gradients. Outside training (the early-stop, test and predict losses) the last round's loss is reported
            either way, so that losses compare across settings (default: ``"every"``; a checkpoint written before
            the option existed loads with ``"last"``, :data:`LEGACY_HPARAMS`).
        accept_if_better: at inference (eval mode: validation, test, predict, the solver), a round's angles replace
            the previous ones (theta_ref before the first round) only where their pose error ``|dp|² + angle²`` (m²
            plus rad², as the FK loss weighs them; :func:`graphmatic_pl.data.features.feedback_error`, from the FK
            each feedback round computes) is smaller, graph by graph: a round never makes a graph's answer worse in
            that measure, so no prediction is worse than theta_ref in it (one error may still grow where the other
            falls more; ``docs/models.md`` measures how often). Needs ``feedback``; training is not guarded
            (default: ``None``: on with ``feedback``, off without; a checkpoint written before the option existed
            loads with it off, :data:`LEGACY_HPARAMS`).
        feedback: whether the graphs' nodes carry the pose error of theta_ref (``data.feedback``, linked from the
            data by the command line and read from a checkpoint's data settings by ``LearnedIK``), which every
            feedback round replaces; built by hand, it must say what the graphs are: the module cannot tell the
            feedback columns from others by their number (default: ``False``).
        message_rounds: rounds of message passing within one pass (ours), so that a node hears about links beyond
            its neighbours: every round's layer takes the node features and the last round's node state
            (``state_channels`` numbers, zero before the first round) and outputs the target and the new state;
            the last round's target is the output (default: 1, the paper's single layer).
        share_rounds: with ``message_rounds > 1``, one layer applied every round (shared weights), or one layer
            per round (default: ``True``).
        state_channels: size of the node state passed between message rounds (default: 8).
        angle_loss: weight of the MSE of the target (the paper's loss, see ``target``) (default: 1.0).
        message_l1: weight of an L1 penalty on the messages (ours, for symbolic distillation, after Cranmer et
            al. 2020, who use 1e-2): the mean absolute value of phi_e's outputs over every edge and component of the
            batch, so that few message components carry the information (default: 0.0, off).
        message_kl: weight of the KL bottleneck on the messages (ours, Cranmer et al. 2020's KL variant, with one
            learned variance per component): in training each message is phi_e's output plus Gaussian noise, and the
            penalty is its KL divergence from N(0, 1) summed over the components and averaged over the edges
            (:meth:`GraphMaticConv.add_message_noise`); evaluation uses phi_e's output (default: 0.0, off).
        message_pose: whether phi_e sees the target pose on both ends of an edge (the paper's ``[v_i, v_j, e_ij]``);
            ``False`` (ours, for symbolic distillation, ``docs/symbolic.md``): phi_e's weights on the pose columns are
            held at zero, so that a message carries the links' geometry (theta_off, alpha, U) and the node model,
            which sees the pose, does the rest (default: ``True``).
        pose_channels: the pose's columns at the start of the node features, linked from the data
            (``data.num_pose_features``); needed by ``message_pose: false`` (default: ``None``).
        message_lengths: ``"mlp"``: phi_e's output is the message (the paper's); ``"linear"`` (ours, for symbolic
            distillation, ``docs/symbolic.md``): every message is linear in its edge's link lengths U, phi_e blind
            to them and returning the ``message_size x L`` matrix that multiplies the edge's ``L`` lengths
            (:class:`GraphMaticConv`'s ``length_columns``), so that a message has the units of a length and a
            node model that divides by a length can be a short formula. An edge whose lengths are 0 (a zero-length
            link, PUMA 560's U_1) sends nothing; with ``message_kl`` the bottleneck's noise is added to the
            product, so in training the messages are linear in the lengths only on average (default: ``"mlp"``).
        length_columns: the edge features' columns that hold the lengths, linked from the data
            (``data.edge_length_columns``); needed by ``message_lengths: linear`` (default: ``None``).
        pose_loss: weight of the forward-kinematics loss (ours): per graph the squared position error (m²) of
            FK(theta_pred) on the graph's own D-H chain plus half the squared Frobenius distance of its rotation to
            the target's (rad², the squared geodesic angle for small errors; smooth where the angle is not), so
            that the model can settle on one of several IK solutions instead of their mean (default: 0.0, off).

    Batches cut by :meth:`ManipulatorGraphs.batch` carry their graphs' common ``edge_template`` and run
    through :meth:`GraphMaticConv.forward_uniform`; any other batch through PyG's ``propagate``. Both
    compute the same function (the tests check it).
    """

    def __init__(
        self,
        node_channels: int = 8,
        edge_channels: int = 2,
        hidden_layers: int = 2,
        hidden_units: int = 32,
        message_size: int = 6,
        max_lr: float = 0.002,
        schedule_epochs: int | None = None,
        optimizer: OptimizerFactory = adamw,
        lr_scheduler: LRSchedulerFactory | None = one_cycle,
        compile: bool = False,
        message_precision: Literal["auto", "32", "bf16"] = "auto",
        gemm: Literal["auto", "onednn", "aten"] = "auto",
        chunk_rows: int | None = None,
        target: Literal["angle", "residual", "sincos"] = "angle",
        head: Literal["single", "wta", "von_mises", "flow"] = "single",
        hypotheses: int = 1,
        flow_passes: int | None = None,
        flow_transforms: int = FLOW_TRANSFORMS,
        flow_hidden: int = FLOW_HIDDEN,
        balance_solutions: bool = False,
        joints: int | None = None,
        rounds: int = 1,
        feedback: bool = False,
        round_loss: Literal["every", "last"] = "every",
        accept_if_better: bool | None = None,
        message_rounds: int = 1,
        share_rounds: bool = True,
        state_channels: int = 8,
        angle_loss: float = 1.0,
        pose_loss: float = 0.0,
        message_l1: float = 0.0,
        message_kl: float = 0.0,
        message_pose: bool = True,
        pose_channels: int | None = None,
        message_lengths: Literal["mlp", "linear"] = "mlp",
        length_columns: list[int] | None = None,
    ) -> None:
        super().__init__()
        if message_precision not in MESSAGE_PRECISIONS:
            raise UserInputError(f"model.message_precision '{message_precision}': expected one of "
                                 f"{', '.join(MESSAGE_PRECISIONS)}")
        if schedule_epochs is not None and schedule_epochs < 1:
            raise UserInputError(f"model.schedule_epochs {schedule_epochs}: expected >= 1 or null")
        if max_lr <= 0:
            raise UserInputError(f"model.max_lr {max_lr}: expected a learning rate > 0")
        if gemm != "auto" and gemm not in GEMMS:
            raise UserInputError(f"model.gemm '{gemm}': expected one of auto, {', '.join(GEMMS)}")
        self.encoding = output_encoding(target)
        #: the head returning ``hypotheses`` configurations per graph (:mod:`graphmatic_pl.models.heads`); ``None``:
        #: the single configuration of ``target``
        self.head = output_head(head, hypotheses, target, flow_passes, flow_transforms, flow_hidden)
        if balance_solutions:
            if self.head is None:
                raise UserInputError("model.balance_solutions true: it weighs the solutions of a multi head's "
                                     "angle term; set model.head to one of wta, von_mises, flow")
            self.head.balance = True
        if self.head is not None and (rounds > 1 or feedback):
            raise UserInputError(f"model.head '{head}' returns configurations without a reference: it takes one round "
                                 "and no feedback (model.rounds 1, data.feedback false)")
        if rounds < 1:
            raise UserInputError(f"model.rounds {rounds}: expected >= 1")
        if rounds > 1 and not feedback:
            raise UserInputError(f"model.rounds {rounds}: each round after the first replaces the feedback of the "
                                 "graphs: it needs graphs with feedback (data.feedback true)")
        if round_loss not in ROUND_LOSSES:
            raise UserInputError(f"model.round_loss '{round_loss}': expected one of {', '.join(ROUND_LOSSES)}")
        if accept_if_better and not feedback:
            raise UserInputError("model.accept_if_better true compares each round's pose error with the one before, "
                                 "which the feedback holds: it needs graphs with feedback (data.feedback true)")
        if message_rounds < 1:
            raise UserInputError(f"model.message_rounds {message_rounds}: expected >= 1")
        if state_channels < 1:
            raise UserInputError(f"model.state_channels {state_channels}: expected >= 1")
        if message_l1 < 0:
            raise UserInputError(f"model.message_l1 {message_l1}: expected a weight >= 0")
        if message_kl < 0:
            raise UserInputError(f"model.message_kl {message_kl}: expected a weight >= 0")
        if message_kl > 0 and (message_rounds > 1 or rounds > 1):
            raise UserInputError(f"model.message_kl {message_kl}: the bottleneck's penalty is the last layer call's, "
                                 f"and model.message_rounds {message_rounds}, model.rounds {rounds} call the layer "
                                 "more than once; set both to 1")
        if message_lengths not in ("mlp", "linear"):
            raise UserInputError(f"model.message_lengths '{message_lengths}': expected one of mlp, linear")
        if message_lengths == "linear" and (not length_columns
                                            or not all(0 <= int(c) < edge_channels for c in length_columns)):
            raise UserInputError(f"model.message_lengths linear: model.length_columns {length_columns} must be the "
                                 f"lengths' columns of the {edge_channels} edge features (linked from the data)")
        if angle_loss < 0 or pose_loss < 0 or angle_loss + pose_loss == 0:
            raise UserInputError(f"model.angle_loss {angle_loss}, model.pose_loss {pose_loss}: expected weights >= 0, "
                                 "not both 0")
        # Under LightningCLI the hyperparameters are the config as parsed: optimizer and lr_scheduler as their
        # class_path and init_args, which a checkpoint then records and `test --ckpt_path` parses back.
        self.save_hyperparameters()
        self.optimizer = optimizer
        self.lr_scheduler = lr_scheduler
        self.out_channels = self.encoding.channels if self.head is None else self.head.channels
        #: a head's own parameters (the flow head's flow), ``None`` for the others
        self.head_network = self.head.build(joints) if self.head is not None else None
        state = state_channels if message_rounds > 1 else 0

        def layer() -> GraphMaticConv:
            return GraphMaticConv(node_channels + state, edge_channels, out_channels=self.out_channels + state,
                                  message_channels=message_size, hidden_layers=hidden_layers,
                                  hidden_units=hidden_units,
                                  length_columns=length_columns if message_lengths == "linear" else None)

        self.conv = layer()
        #: the layers of message rounds 2.. when they do not share the first's weights
        self.round_convs = torch.nn.ModuleList(layer() for _ in range(message_rounds - 1 if not share_rounds
                                                                      else 0))
        self.set_message_precision(torch.device("cpu"))
        if not message_pose:
            if pose_channels is None or not 0 < pose_channels < node_channels:
                raise UserInputError(f"model.message_pose false: model.pose_channels {pose_channels} must be the "
                                     f"pose's columns of the {node_channels} node features (linked from the data)")
            for conv in self.layers():
                conv.hide_from_messages(range(pose_channels))
        if chunk_rows is not None and chunk_rows < 1:
            raise UserInputError(f"model.chunk_rows {chunk_rows}: expected >= 1 or null")
        for conv in self.layers():
            conv.gemm = cpu_gemm() if gemm == "auto" else gemm
            conv.chunk_rows = chunk_rows
            conv.keep_message_norm = message_l1 > 0
            if message_kl > 0:
                conv.add_message_noise()
        # ModuleDict keys may not shadow Module attributes such as `train`, hence the suffix.
        self.r2 = torch.nn.ModuleDict({f"{stage}_r2": R2Score() for stage in ("train", "early_stop", "test")})
        self._uniform: dict[int, Any] = {}
        #: a distilled layer evaluated in place of ``conv`` (:meth:`use_symbolic`); ``None``: the MLPs
        self.symbolic: torch.nn.Module | None = None

    def use_symbolic(self, conv: torch.nn.Module | None) -> None:
        """Evaluate ``conv`` (a :class:`graphmatic_pl.symbolic.conv.SymbolicConv`, which has no parameters, so the
        state dict and checkpoints are unchanged) in place of the MLP layer in every feedback round; ``None``
        restores the MLPs."""
        if conv is not None and self.hparams.message_rounds != 1:
            raise UserInputError(f"model.message_rounds {self.hparams.message_rounds}: a distilled layer replaces "
                                 "the single layer of one message round")
        self.symbolic = conv

    def layers(self) -> list[GraphMaticConv]:
        """The layer of each message round, in order (``conv`` every round when they share weights)."""
        rounds = self.hparams.message_rounds
        return [self.conv, *self.round_convs] if len(self.round_convs) else [self.conv] * rounds

    def set_message_precision(self, device: torch.device) -> str:
        """Resolve ``message_precision`` for training on ``device`` and set phi_e's dtype; returns ``"32"`` or
        ``"bf16"``."""
        precision = self.hparams.message_precision
        if precision == "auto":
            precision = "bf16" if device.type == "cpu" and cpu_has_native_bf16() else "32"
        for conv in self.layers():
            conv.message_dtype = torch.bfloat16 if precision == "bf16" else None
        self._precision_device = device.type
        return precision

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # A checkpoint from before round_loss / accept_if_better existed runs as it was trained and recorded.
        saved = checkpoint.get("hyper_parameters")
        if isinstance(saved, dict):
            for name, value in LEGACY_HPARAMS.items():
                if name not in saved:
                    self.hparams[name] = value
        # Validate, test and predict restore only the weights: the callbacks' states (early stopping, the
        # checkpoint of the fit's own folder) belong to training, and Lightning warns when it restores a
        # ModelCheckpoint into an evaluation's folder. This hook runs before Lightning restores callbacks.
        if self._trainer is not None and self.trainer.state.fn != TrainerFn.FITTING:
            checkpoint.pop("callbacks", None)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        # "auto" is saved as given; what it resolved to on the training device is kept beside it.
        checkpoint["message_precision_used"] = "bf16" if self.conv.message_dtype == torch.bfloat16 else "32"

    def forward(self, batch: Batch) -> Tensor:
        """Predicted joint angles, shape (total nodes,), radians: the last round's, or at inference with
        :attr:`accept_if_better` the best round's of each graph (theta_ref where no round improved on it); with a
        multi ``head``, each graph's candidate closest to its target by FK."""
        if self.head is not None:
            return self.head.select(self.output(batch), batch).reshape(-1)
        return self.rounds(batch)[1]

    def candidates(self, batch: Batch, count: int | None = None,
                   generator: torch.Generator | None = None) -> Tensor:
        """``count`` configurations per graph, (B, count, n) radians: a multi ``head``'s candidates (most probable
        first where it weighs them), then, beyond its ``hypotheses``, draws around them
        (:meth:`graphmatic_pl.models.heads.MultiHead.sample`); the single head's one configuration, (B, 1, n).

        Args:
            batch: the graphs.
            count: how many (default: ``None``: ``hypotheses``).
            generator: seeds the draws beyond ``hypotheses``.
        """
        if self.head is None:
            return self(batch).reshape(batch.num_graphs, 1, -1)
        output = self.output(batch)
        return self.head.sample(output, batch, count or self.head.hypotheses, generator)

    @property
    def accept_if_better(self) -> bool:
        """Whether inference keeps a round's angles only where they lower the pose error (``accept_if_better``,
        resolved: ``None`` is ``feedback``)."""
        accept = self.hparams.accept_if_better
        return bool(self.hparams.feedback if accept is None else accept)

    def rounds(self, batch: Batch) -> tuple[list[tuple[Tensor, Tensor, Batch]], Tensor]:
        """Every feedback round on ``batch``: the rounds the loss scores and the predicted angles.

        Round 1 runs on ``batch``; each later round on :func:`~graphmatic_pl.data.features.next_round`'s graphs of
        the angles before it. In training every round follows the round before it. At inference with
        :attr:`accept_if_better`, a graph's angles of a round are accepted only where their pose error
        (:func:`~graphmatic_pl.data.features.feedback_error`, from the next round's FK) is below that of the
        angles accepted before (theta_ref's at first); the next round starts from the accepted angles, so a rejected
        graph's round is not taken further.

        Returns:
            ``(scored, theta)``: per round the loss scores (every round, or the last with ``round_loss: last``)
            ``(output, angles, graphs)`` (the layer's output (total nodes, channels), its decoded angles (total
            nodes,), the graphs it ran on), and the predicted angles (total nodes,).
        """
        count = self.hparams.rounds
        every = self.hparams.round_loss == "every" and self.training
        grad = torch.is_grad_enabled()
        guard = not self.training and self.accept_if_better
        scored, graphs = [], batch
        if guard:
            best, best_error = batch.theta_ref, feedback_error(batch)
        for k in range(count):
            # Each round's reference is detached (next_round): a round's gradients stop at its own input.
            with torch.set_grad_enabled(grad and (every or k == count - 1)):
                output = self.output(graphs)
                theta = self.decode(output, graphs)
            scored.append((output, theta, graphs))
            if not guard:
                if k < count - 1:
                    graphs = next_round(graphs, theta)
                continue
            following = next_round(graphs, theta)
            error = feedback_error(following)
            # The pose error |dp|² + angle², as the FK loss weighs it. Measured against the stricter rule (no worse in
            # either, better in one: nothing ends worse than theta_ref in either error, but the mean error grows by
            # a fifth), docs/models.md.
            better = error.sum(-1) < best_error.sum(-1)
            nodes = better.repeat_interleave(theta.shape[0] // better.shape[0])
            best, best_error = torch.where(nodes, theta, best), torch.where(better[:, None], error, best_error)
            if k < count - 1:
                following.x = torch.where(nodes[:, None], following.x, graphs.x)
                following.theta_ref = following.x.select(1, -1)
                graphs = following
        return (scored if every else scored[-1:]), (best if guard else theta)

    def decode(self, output: Tensor, batch: Batch) -> Tensor:
        """Joint angles (total nodes,) from the layer's output (total nodes, 1 or 2), by ``target``
        (:mod:`graphmatic_pl.models.targets`)."""
        return self.encoding.decode(output, batch)

    def encode(self, theta: Tensor, batch: Batch) -> Tensor:
        """What the layer is trained to output for joint angles ``theta`` (total nodes,): (total nodes, 1 or 2)."""
        return self.encoding.encode(theta, batch)

    def output(self, batch: Batch) -> Tensor:
        """The layer's output, shape (total nodes, 1 or 2): what the loss compares (see ``target``)."""
        if self.head is not None and sliding_nodes(batch) is not None:
            raise UserInputError(f"model.head '{self.hparams.head}' draws configurations on the torus of joint "
                                 "angles, and this family has a prismatic joint (a travel in metres); expected "
                                 "model.head single")
        if self.hparams.message_precision == "auto" and batch.x.device.type != self._precision_device:
            self.set_message_precision(batch.x.device)  # resolved for the device the model runs on
        layers = self.layers()
        if len(layers) == 1:
            return self._layer(layers[0], batch.x, batch)
        state = batch.x.new_zeros(batch.x.shape[0], self.hparams.state_channels)
        for conv in layers:
            out = self._layer(conv, torch.cat([batch.x, state], dim=-1), batch)
            state = out[:, self.out_channels:]
        return out[:, :self.out_channels]

    def _layer(self, conv: GraphMaticConv, x: Tensor, batch: Batch) -> Tensor:
        """One message round's layer on node features ``x`` (total nodes, F) of ``batch``'s graphs."""
        template = getattr(batch, "edge_template", None)
        conv = self.symbolic if self.symbolic is not None else conv
        if template is None:
            return conv(x, batch.edge_index, batch.edge_attr)
        if id(conv) not in self._uniform:
            # Static shapes: one graph per batch size (full, last and evaluation batches, a handful); inductor
            # fails on the oneDNN products with symbolic sizes (torch 2.13).
            self._uniform[id(conv)] = (torch.compile(conv.forward_uniform, dynamic=False)
                                       if self.hparams.compile and conv is not self.symbolic else conv.forward_uniform)
        size = batch.num_graphs
        x = x.reshape(size, -1, x.shape[-1])
        edge_attr = batch.edge_attr.reshape(size, template.shape[1], -1)
        return self._uniform[id(conv)](x, edge_attr, template).reshape(size * x.shape[1], -1)

    def objective(self, batch: Batch) -> tuple[Tensor, dict[str, Tensor], Tensor]:
        """The step's objective on ``batch`` (:func:`graphmatic_pl.models.losses.objective` over the rounds
        :meth:`rounds` scores, or a multi ``head``'s), its unweighted parts, and the predicted angles (total nodes,)."""
        weights = {name: getattr(self.hparams, name) for name in LOSS_WEIGHTS}
        if self.head is not None:
            output = self.output(batch)
            parts = self.head.objective(output, batch, weights)
            parts.update(self._message_penalties())
            total = sum(weights[name] * value for name, value in parts.items())
            with torch.no_grad():
                fitting = self.training or (self._trainer is not None and self.trainer.validating)
                pred = (self.head.preview if fitting else self.head.select)(output, batch).reshape(-1)
            return total, parts, pred
        scored, pred = self.rounds(batch)
        total, parts = objective(scored, batch, weights, self.encoding, self._message_penalties())
        return total, parts, pred

    def _message_penalties(self) -> dict[str, Tensor]:
        """The message penalties of the layer call just made (read after this batch's forward: the last message
        round of the last feedback round), by weight: ``message_l1``, the mean absolute message; ``message_kl``, the
        bottleneck's KL divergence summed over the components; those whose weight is 0, and all with a distilled
        layer, left out."""
        if self.symbolic is not None:
            return {}
        conv, out = self.layers()[-1], {}
        if self.hparams.message_l1 and conv.message_norm is not None:
            out["message_l1"] = conv.message_norm
        if self.hparams.message_kl and conv.message_kl is not None:
            out["message_kl"] = conv.message_kl.sum()
        return out

    def _step(self, batch: Batch, stage: str) -> tuple[Tensor, Tensor]:
        loss, parts, pred = self.objective(batch)
        if len(parts) > 1:
            for name, value in parts.items():  # synced across ranks as the total is
                self.log(f"{stage}/{name}", value, on_step=False, on_epoch=True, batch_size=batch.num_graphs,
                         sync_dist=stage != "train")
        metric = self.r2[f"{stage}_r2"]
        metric.update(pred.detach(), batch.y)
        on_step = stage == "train"
        self.log(f"{stage}/loss", loss, on_step=on_step, on_epoch=True, prog_bar=True, batch_size=batch.num_graphs,
                 sync_dist=not on_step)
        self.log(f"{stage}/r2", metric, on_step=False, on_epoch=True, batch_size=batch.num_graphs)
        return loss, pred

    def training_step(self, batch: Batch, batch_idx: int) -> Tensor:
        return self._step(batch, "train")[0]

    @property
    def horizon_epochs(self) -> int | None:
        """The epoch after which training ends because the schedule has run its course: ``schedule_epochs`` under a
        one-cycle ``lr_scheduler``, else ``None`` (no schedule, another schedule, or a one-cycle spanning the fit, which
        ends at ``trainer.max_epochs`` / ``max_steps`` anyway). The one place that decides it; callbacks ask here."""
        return self.hparams.schedule_epochs if _builds(self.lr_scheduler, OneCycleLR) else None

    def on_train_epoch_end(self) -> None:
        # The one-cycle schedule has run its course: its final rate (max_lr / 25 / 1e4) learns nothing more, and
        # early stopping without min_delta would count its last tiny improvements for hundreds of epochs.
        horizon = self.horizon_epochs
        if horizon is not None and self.current_epoch + 1 >= horizon:
            self.trainer.should_stop = True

    def validation_step(self, batch: Batch, batch_idx: int) -> Tensor:
        # Lightning's validation loop runs on the early-stop split (the paper's 20 % of training data).
        return self._step(batch, "early_stop")[1]

    def test_step(self, batch: Batch, batch_idx: int) -> Tensor:
        return self._step(batch, "test")[1]

    def predict_step(self, batch: Batch, batch_idx: int) -> dict[str, Tensor]:
        pred = self(batch)
        return {"sample": batch.sample, "config_id": batch.config_id,
                "theta": pred.reshape(batch.num_graphs, -1)}

    def configure_optimizers(self, steps_per_epoch: int | None = None) -> Optimizer | dict[str, Any]:
        """The injected optimizer at ``max_lr`` and, if any, the injected schedule, as Lightning takes them.

        Args:
            steps_per_epoch: optimizer steps of one training epoch, for a one-cycle's ``total_steps``
                (``schedule_epochs`` of them) (default: ``None``: counted from the trainer's training data, as
                Lightning counts them; a benchmark without a trainer passes its own).
        """
        optimizer = self.optimizer(self.parameters(), lr=self.hparams.max_lr)
        if self.lr_scheduler is None:
            return optimizer
        if _builds(self.lr_scheduler, OneCycleLR):
            scheduler = self.lr_scheduler(optimizer, total_steps=self._one_cycle_steps(steps_per_epoch))
            return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}
        scheduler = self.lr_scheduler(optimizer)
        config = {"scheduler": scheduler, "interval": "epoch"}
        if isinstance(scheduler, ReduceLROnPlateau):
            config["monitor"] = getattr(scheduler, "monitor", PLATEAU_MONITOR)  # LightningCLI's subclass has one
        return {"optimizer": optimizer, "lr_scheduler": config}

    def _one_cycle_steps(self, steps_per_epoch: int | None) -> int:
        """``total_steps`` of a one-cycle schedule: ``schedule_epochs`` epochs of steps, else every step of the fit."""
        if self.hparams.schedule_epochs is not None:
            return self.hparams.schedule_epochs * (steps_per_epoch or self._steps_per_epoch())
        steps = self.trainer.estimated_stepping_batches
        if not math.isfinite(steps):
            raise UserInputError("trainer.max_epochs / trainer.max_steps: the one-cycle schedule needs a finite "
                                 "number of steps; set max_epochs, max_steps or model.schedule_epochs")
        return max(int(steps), 1)

    def _steps_per_epoch(self) -> int:
        """Optimizer steps of one training epoch on this rank."""
        trainer = self.trainer
        if trainer.train_dataloader is None:
            trainer.fit_loop.setup_data()  # what estimated_stepping_batches does to count batches
        return max(1, math.ceil(trainer.num_training_batches / trainer.accumulate_grad_batches))
