"""The learned IK solver: a trained model's angles as the seed, refined by batched damped least squares.

One forward pass of the model gives angles for target poses on any arm of its family (each target may
have its own D-H values); :func:`~graphmatic_pl.ik.refine.refine` then takes them to the tolerances.
Nothing here needs Lightning's trainer: :meth:`LearnedIK.from_checkpoint` rebuilds the module from a
checkpoint's hyperparameters and weights, and the graphs from its data settings.

Example::

    from graphmatic_pl import solve
    sol = solve("runs/quickstart/version_0/checkpoints/last.ckpt", poses, dh, reference=theta_ref)
    sol.theta, sol.pos_err, sol.converged          # (B, n) radians, (B,) metres, (B,) bool
"""

from __future__ import annotations

import inspect
import math
import os
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from graphmatic_pl.data.datamodule import GRAPH_SETTINGS, LEGACY_SETTINGS
from graphmatic_pl.data.features import dh_rows, graph_batch, stored_pose
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.ik.refine import IKSolution, JointLimits, closeness, dh_arrays
from graphmatic_pl.ik.refine import refine as dls_refine
from graphmatic_pl.ik.solutions import MultiSolution, full_turn, refine_all, spread_out
from graphmatic_pl.kinematics.family import DHTable, Family, dh_fields, load_family
from graphmatic_pl.kinematics.pose import pose_from_matrix, quat_to_matrix, rpy_to_matrix
from graphmatic_pl.models.module import LEGACY_HPARAMS, GraphMaticModule

__all__ = ["LearnedIK", "solve", "target_frames", "robot_targets", "robot_tolerances", "METHODS", "FRAMES",
           "DEFAULT_ITERATIONS", "DEFAULT_REFINE"]

#: Refinement iterations at most per target, unless told otherwise.
DEFAULT_ITERATIONS = 30
#: The old name of :data:`DEFAULT_ITERATIONS`.
DEFAULT_REFINE = DEFAULT_ITERATIONS

#: Rows of a block of the inference MLPs on the CPU (:func:`graphmatic_pl.models.kernels.chunked_mlp`): 4,096 rows of
#: 35 float32 numbers are 0.55 MiB; 2,048 to 16,384 measured alike on two threads, 1,024 a little slower on one
#: (docs/performance.md).
INFERENCE_CHUNK_ROWS = 4096
#: The module's constructor arguments a checkpoint's hyperparameters give (the optimizer and schedule are not
#: needed to predict).
_MODEL_ARGS = tuple(p for p in inspect.signature(GraphMaticModule.__init__).parameters
                    if p not in ("self", "optimizer", "lr_scheduler"))


def target_frames(poses: Tensor) -> tuple[Tensor, Tensor]:
    """Target positions and rotations, float64, of poses in any accepted layout.

    Args:
        poses: (B, 10) ``[x, y, z, roll, pitch, yaw, qw, qx, qy, qz]`` (the dataset's layout), (B, 6)
            ``[x, y, z, roll, pitch, yaw]``, (B, 7) ``[x, y, z, qw, qx, qy, qz]`` or (B, 4, 4) homogeneous
            transforms; metres, radians, ``R = Rz(yaw) Ry(pitch) Rx(roll)``, base frame of the chain.

    Returns:
        ``(position, rotation)``: (B, 3) and (B, 3, 3); a 10-wide pose's rotation is taken from its quaternion.
    """
    poses = torch.as_tensor(poses)
    if poses.dim() == 3 and poses.shape[1:] == (4, 4):
        return poses[:, :3, 3].double(), poses[:, :3, :3].double()
    pose = stored_pose(poses.double()) if poses.dim() == 2 and poses.shape[1] != 6 else poses.double()
    if pose.dim() == 2 and pose.shape[1] == 6:
        return pose[:, :3], rpy_to_matrix(pose[:, 3:6])
    return pose[:, :3], quat_to_matrix(pose[:, 6:10])


def _model_poses(poses: Tensor) -> Tensor:
    """Poses in a layout :func:`graph_batch` takes: (B, 4, 4) transforms become the stored (B, 10)."""
    poses = torch.as_tensor(poses)
    if poses.dim() == 3 and poses.shape[1:] == (4, 4):
        return pose_from_matrix(poses.double())
    return poses


class LearnedIK:
    """A trained GraphMatic model with the data settings its graphs are built with: the solver's seed.

    Args:
        module: the trained module (in any mode; predictions run in eval mode without gradients).
        family: the manipulator family it was trained on: which D-H parameter is each joint's link length, and
            the joint limits.
        mode, connectivity, edge_features, orientation, feedback: the data settings it was trained with.
        data: every data setting of its fit (the data module's hyperparameters, as a checkpoint records them), when
            known (default: ``None``).
    """

    def __init__(self, module: GraphMaticModule, family: Family, *, mode: str, connectivity: str,
                 edge_features: str, orientation: str, feedback: bool = False, data: dict | None = None) -> None:
        self.module = module
        self.family = family
        self.data = data
        self.settings = {"mode": mode, "connectivity": connectivity, "edge_features": edge_features,
                         "orientation": orientation, "feedback": bool(feedback)}
        #: What the graphs of this model's targets share between calls: the edge template, each arm's edge
        #: features, each batch size's topology (:func:`graphmatic_pl.data.features.graph_batch`'s cache).
        self._graphs: dict = {}

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, map_location: str | torch.device = "cpu") -> LearnedIK:
        """The model of a checkpoint written by ``fit``, without a trainer.

        Raises:
            UserInputError: the file is missing, is not a GraphMatic checkpoint, or names a family file that no
                longer exists.
        """
        path = Path(path)
        if not path.is_file():
            raise UserInputError(f"checkpoint '{path}' does not exist")
        try:
            # weights_only: no code runs from a foreign pickle.
            checkpoint = torch.load(path, map_location=map_location, weights_only=True)
        except Exception as err:  # a truncated or foreign file: torch raises many kinds
            raise UserInputError(f"checkpoint '{path}' is not a readable checkpoint ({type(err).__name__})") from None
        hparams = checkpoint.get("hyper_parameters") if isinstance(checkpoint, dict) else None
        data = checkpoint.get("datamodule_hyper_parameters") if isinstance(checkpoint, dict) else None
        if not isinstance(hparams, dict) or not isinstance(data, dict) or "state_dict" not in checkpoint:
            raise UserInputError(f"checkpoint '{path}' is not a GraphMatic checkpoint (no model and data "
                                 "hyperparameters)")
        data = {**LEGACY_SETTINGS, **data}
        # Checkpoints written before model.feedback existed: the data's setting is the model's.
        module_args = {"feedback": bool(data["feedback"]), **LEGACY_HPARAMS,
                       **{k: hparams[k] for k in _MODEL_ARGS if k in hparams}}
        module = GraphMaticModule(**module_args)
        try:
            module.load_state_dict(checkpoint["state_dict"])
        except RuntimeError as err:
            raise UserInputError(f"checkpoint '{path}': its weights do not fit its hyperparameters "
                                 f"({str(err).splitlines()[0]})") from None
        module.to(map_location).eval()
        # Inference products by ATen (MKL), whatever the fit trained with: in inference mode (no backward, no
        # activations kept) oneDNN's 1x1-convolution form that pays in training loses here (measured on the AMD
        # EPYC, RG-N-6-4-35: 10,000 targets 36 ms against 49, one target 0.42 ms against 0.59; docs/performance.md).
        # On the CPU the MLPs after their first layers also run over blocks of rows that stay in the caches, where
        # a batch has more rows than a block (chunked_mlp; the same numbers): the bias copies and ReLUs of whole
        # layers were half the forward pass (torch.profiler); RG-N-6-4-35 on 10,000 targets 1.20x faster on two
        # threads of the AMD EPYC, 1.23x on one (docs/performance.md). A GPU keeps whatever the fit had (blocks
        # save memory there, not time).
        on_cpu = next(module.parameters()).device.type == "cpu"
        for conv in module.modules():
            if hasattr(conv, "gemm"):
                conv.gemm = "aten"
                if on_cpu and getattr(conv, "chunk_rows", None) is None:
                    conv.chunk_rows = INFERENCE_CHUNK_ROWS
        # The family the model was trained on, as the checkpoint keeps it (GraphMaticDataModule.state_dict); a
        # checkpoint written before it did names the family only, by its name or its file's path.
        stored = checkpoint.get("GraphMaticDataModule")
        if isinstance(stored, dict) and isinstance(stored.get("family"), dict):
            family = Family.from_dict(stored["family"], source=f"checkpoint '{path}'")
        else:
            family = load_family(data["family"])
        return cls(module, family, **{k: data[k] for k in GRAPH_SETTINGS if k != "family"}, data=data)

    @property
    def dof(self) -> int:
        return self.family.dof

    @property
    def mode(self) -> str:
        return self.settings["mode"]

    @property
    def device(self) -> torch.device:
        return next(self.module.parameters()).device

    def limits(self) -> JointLimits:
        """The family's joint limits, float64, on the model's device."""
        return JointLimits.of_family(self.family, device=self.device)

    def predict(self, poses: Tensor, dh: DHTable | Mapping[str, Tensor], reference: Tensor | None = None) -> Tensor:
        """The model's joint angles for target poses: (B, n) float64 radians, as the model gives them.

        Args:
            poses: target poses in a layout :func:`target_frames` takes, base frame.
            dh: the arm's D-H rows: a :class:`DHTable` or a mapping ``a, d, alpha, theta_off``, each (n,) or
                (B, n) (metres, radians).
            reference: (B, n) theta_ref, radians: required by an RG model, ``None`` for a DE model.
        """
        device = self.device
        poses = _model_poses(poses).to(device)
        if (reference is None) != (self.mode == "de"):
            raise ValueError(f"reference: a {self.mode.upper()} model "
                             + ("takes none" if self.mode == "de" else "needs theta_ref, (B, n) radians"))
        batch = graph_batch(dh, poses, None if reference is None else torch.as_tensor(reference).to(device),
                            length=self.family, **self.settings, cache=self._graphs)
        with torch.inference_mode():
            if self.module.training:  # once, not per call (eval() walks every submodule: 0.2 ms)
                self.module.eval()
            theta = self.module(batch)
        return theta.reshape(poses.shape[0], -1).double()

    @property
    def hypotheses(self) -> int:
        """Configurations one forward pass returns per pose: a multi head's ``hypotheses``, else 1."""
        head = self.module.head
        return 1 if head is None else head.hypotheses

    def spread_candidates(self, poses: Tensor, dh: DHTable | Mapping[str, Tensor], count: int,
                          draws: int | None = None, reference: Tensor | None = None,
                          generator: torch.Generator | None = None) -> Tensor:
        """The ``count`` of ``draws`` :meth:`candidates` per target that lie farthest apart in joint space
        (:func:`~graphmatic_pl.ik.solutions.spread_out`): what :func:`solve` refines with ``solutions=count``.
        ``draws`` defaults to :data:`DRAWS_PER_SOLUTION` times ``count`` for a head whose candidates are draws (the
        flow's), else ``count`` (ranked hypotheses, taken as they come)."""
        head = self.module.head
        if draws is None:
            draws = count * (DRAWS_PER_SOLUTION if head is not None and head.draws else 1)
        _check_draws(draws, count)
        drawn = self.candidates(poses, dh, draws, reference, generator)
        return spread_out(drawn, count, full_turn(self.limits()))

    def candidates(self, poses: Tensor, dh: DHTable | Mapping[str, Tensor], count: int,
                   reference: Tensor | None = None, generator: torch.Generator | None = None) -> Tensor:
        """``count`` learned configurations per target: (B, count, n) float64 radians, in the joint limits.

        A model with a multi head (``model.head``) gives its candidates (most probable first where it weighs them)
        and, beyond its ``hypotheses``, draws around them; any other model gives its one answer (an RG model's
        ``reference`` next to it), then random starts in the joint limits.
        """
        size = torch.as_tensor(poses).shape[0]
        limits = self.limits()
        if self.module.head is None:
            learned = self.predict(poses, dh, reference)[:, None]
            if reference is not None:
                learned = torch.cat([learned, torch.as_tensor(reference).to(learned)[:, None]], dim=1)
            learned = learned[:, :count]
            missing = count - learned.shape[1]
            if missing:
                extra = limits.sample(size * missing, generator).reshape(size, missing, self.dof)
                learned = torch.cat([learned, extra.to(learned)], dim=1)
            return limits.project(learned)
        device = self.device
        if (reference is None) != (self.mode == "de"):
            raise ValueError(f"reference: a {self.mode.upper()} model "
                             + ("takes none" if self.mode == "de" else "needs theta_ref, (B, n) radians"))
        given = None if reference is None else torch.as_tensor(reference).to(device)
        batch = graph_batch(dh, _model_poses(poses).to(device), given, length=self.family, **self.settings,
                            cache=self._graphs)
        with torch.inference_mode():
            if self.module.training:
                self.module.eval()
            theta = self.module.candidates(batch, count, generator)
        return limits.project(theta.double())


#: With ``solutions``, the candidates a sampling head (the flow) draws per refined one: the refined are the most
#: spread of them (``docs/models.md``: at K = 32 on dof6 and the UR5 family, 1-2 points of coverage over K draws).
DRAWS_PER_SOLUTION = 4


def _check_draws(draws, solutions: int) -> None:
    """Refuse a ``draws`` that is not a number of candidates of at least ``solutions``."""
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < solutions:
        raise ValueError(f"draws {draws!r}: expected a number of candidates drawn per target >= solutions "
                         f"({solutions})")


#: :func:`solve`'s methods: the learned seed refined, EAIK's exact sets, or the first where the arm decomposes.
METHODS = ("learned", "analytic", "auto")
FRAMES = ("chain", "robot")


def solve(model: LearnedIK | str | os.PathLike | None, poses: Tensor, dh: DHTable | Mapping[str, Tensor],
          reference: Tensor | None = None, iterations: int = DEFAULT_ITERATIONS, pos_tol: float = 1e-3,
          rot_tol: float = 1e-2, restarts: int = 0, seed: int = 0, solutions: int | None = None,
          near: Tensor | None = None, *, method: str = "learned", frame: str = "chain",
          family: Family | str | os.PathLike | None = None, refine: int | None = None,
          draws: int | None = None) -> IKSolution | MultiSolution:
    """Joint angles that reach target poses: the model's prediction, refined by damped least squares; with
    ``solutions``, every distinct solution its candidates reach; with ``method="analytic"``, every exact solution
    (EAIK, on the arms it decomposes).

    Args:
        model: a :class:`LearnedIK`, or the path of a checkpoint (loaded on every call: load it once with
            :meth:`LearnedIK.from_checkpoint` to solve many batches); ``None`` for ``method="analytic"``.
        poses: B target poses of the end effector in the arm's base frame (D-H frame 0): (B, 10) as the
            dataset stores them, (B, 6) position and roll-pitch-yaw, (B, 7) position and quaternion (w, x, y, z)
            or (B, 4, 4) transforms; metres, radians (see :func:`target_frames`).
        dh: the arm's D-H rows, standard convention (:mod:`graphmatic_pl.kinematics.dh`): a :class:`DHTable` or
            a mapping ``a, d, alpha, theta_off``, each (n,) for one arm or (B, n) for one arm per target, any
            configuration of the model's family (metres, radians).
        reference: (B, n) theta_ref (radians) for an RG model, ``None`` for a DE model.
        iterations: refinement iterations at most per target (0: the learned angles alone, with their errors).
        pos_tol: position tolerance, metres (default: 1 mm).
        rot_tol: rotation tolerance, geodesic, radians (default: 0.01).
        restarts: for the targets the learned seed does not take to the tolerances, this many more refinements
            from random starts in the joint limits (default: 0: the learned seed alone; for an RG model theta_ref
            is always tried, see below).
        seed: seed of the random starts (and of a head's draws beyond its hypotheses).
        solutions: K: refine K learned candidates per target (:meth:`LearnedIK.candidates`) in one batch, plus
            ``restarts`` random starts per target, and return every distinct converged configuration
            (:mod:`graphmatic_pl.ik.solutions`) (default: ``None``: one answer per target, as below).
        near: (B, n) current joints, radians: each target's distinct solutions are ordered by joint distance to
            its row (closest first) instead of by error (with ``solutions`` or an analytic solve), and every
            answer's multi-turn joints (a range of a turn or more, as a UR's +-2 pi) take the turn nearest it
            (:meth:`JointLimits.nearest_turn`; without ``near``, nearest ``reference``) (default: ``None``).
        method: ``"learned"`` (default: the model's seed, refined), ``"analytic"`` (EAIK's exact solution sets,
            :mod:`graphmatic_pl.ik.analytic`; no model needed; always a :class:`MultiSolution`) or ``"auto"``:
            analytic where EAIK is installed and decomposes every arm of ``dh``, else learned; in the form
            ``solutions`` asks for (one answer per target: the solution closest to ``near``, else to
            ``reference``, else the most accurate). The result's ``method`` says which ran.
        frame: ``"chain"`` (default: the poses of D-H frame n in D-H frame 0) or ``"robot"``: poses of the
            family's tool in the robot's base frame (``base T_chain tool``), solved as chain-frame targets to
            tolerances that keep the tool's within ``pos_tol`` and ``rot_tol`` (the returned errors are the
            chain's).
        family: the arm's family (a :class:`Family`, a bundled name or a YAML file) where there is no model: its
            joint limits and, for ``frame="robot"``, its base and tool (default: the model's; without either, a
            full periodic turn per joint).
        refine: the old name of ``iterations`` (before 0.6; it shadowed :func:`refine`), with a warning.
        draws: with ``solutions``, the candidates the model draws per target, of which the ``solutions`` farthest
            apart in joint space are refined (:func:`~graphmatic_pl.ik.solutions.spread_out`) (default: ``None``:
            :data:`DRAWS_PER_SOLUTION` times ``solutions`` for a head whose candidates are draws, the flow's;
            ``solutions`` for the others, whose candidates are ranked hypotheses).

    Returns:
        With ``solutions`` or from ``analytic``, a :class:`~graphmatic_pl.ik.solutions.MultiSolution`: ``theta``
        (B, K, n), ``pos_err``, ``rot_err``, ``converged`` (B, K) and ``count`` (B,), distinct solutions first.
        Otherwise an :class:`IKSolution` on the model's device: ``theta`` (B, n) radians within the family's joint
        limits, ``pos_err`` (B,) metres, ``rot_err`` (B,) radians, ``converged`` (B,), ``iterations`` (B,) (over
        all attempts), and ``start``, the learned angles (in the limits). An unconverged target keeps the closest
        angles of its attempts (the larger of its two errors in tolerance units).

    Raises:
        ValueError: an unknown method or frame, ``analytic`` on an arm EAIK cannot solve (the reason), or a model
            missing where one is needed.

    The solver never does worse than what it was given: for an RG model and ``iterations > 0``, every target the
    learned seed does not take to the tolerances is refined from its ``reference`` too (unless the seed is the
    reference, as where a guarded model kept it), and the closer result is kept, before any random restart.
    """
    if refine is not None:
        warnings.warn("solve(refine=...) is now solve(iterations=...)", DeprecationWarning, stacklevel=2)
        iterations = refine
    if method not in METHODS:
        raise ValueError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    if frame not in FRAMES:
        raise ValueError(f"frame {frame!r}: expected one of {', '.join(FRAMES)}")
    if model is not None and not isinstance(model, LearnedIK):
        model = LearnedIK.from_checkpoint(model)
    if family is not None and not isinstance(family, Family):
        family = load_family(family)
    family = model.family if model is not None and family is None else family
    if frame == "robot":
        if family is None:
            raise ValueError("frame 'robot' needs the family's base and tool: pass a model or family=")
        poses, pos_tol, rot_tol = robot_targets(family, poses, pos_tol, rot_tol)
    size = torch.as_tensor(poses).shape[0]
    n = torch.as_tensor(dh_fields(dh)["a"]).shape[-1]
    if family is not None and family.dof != n:
        raise ValueError(f"dh has {n} joints; the family '{family.name}' has {family.dof}")
    for name, given in (("near", near), ("reference", reference)):
        given = None if given is None else torch.as_tensor(given)
        if given is not None and (tuple(given.shape) != (size, n) or not torch.isfinite(given).all()):
            raise ValueError(f"{name} of shape {tuple(given.shape)}: expected ({size}, {n}) finite joint angles, "
                             "one row per target")
    if draws is not None:  # checked before any path is taken
        if solutions is None:
            raise ValueError(f"draws {draws!r}: the candidates drawn for solutions=K, expected a number >= K; pass "
                             "solutions too")
        _check_draws(draws, solutions)
    if method != "learned":
        from graphmatic_pl.ik import analytic

        dh_rows(dh, size, torch.device("cpu"))  # the shapes checked: (n,) or (B, n) a field
        raw = dh_arrays(dh)
        reason = analytic._reason(dh, raw, None if family is None else family.prismatic)
        if method == "analytic" and reason is not None:
            raise ValueError(f"method 'analytic': {reason}")
        if reason is None:
            device = model.device if model is not None else torch.device("cpu")
            limits = (JointLimits.of_family(family) if family is not None else
                      JointLimits(torch.full((n,), -math.pi, dtype=torch.float64),
                                  torch.full((n,), math.pi, dtype=torch.float64), torch.ones(n, dtype=torch.bool)))
            position, rotation = target_frames(torch.as_tensor(poses))
            order = near if near is not None else reference  # the current joints: the order and the turns
            every = analytic._solve_checked(position, rotation, raw, limits, pos_tol, rot_tol,
                                            None if order is None else torch.as_tensor(order).double(), 1, "auto")
            every = _to(every, device)
            return every if method == "analytic" or solutions is not None else every.best()
        if model is None:
            raise ValueError(f"method 'auto' without a model takes analytic, but {reason}")
    if model is None:
        raise ValueError("method 'learned' needs a model (a LearnedIK or a checkpoint path)")
    device = model.device
    rows, _ = dh_rows(dh, size, device)
    if rows["a"].shape[-1] != model.dof:
        raise ValueError(f"dh has {rows['a'].shape[-1]} joints; the model's family '{model.family.name}' has "
                         f"{model.dof}")
    if restarts < 0:
        raise ValueError(f"restarts {restarts}: expected >= 0")
    if solutions is not None:
        return _solve_all(model, poses, rows, reference, iterations, pos_tol, rot_tol, restarts, seed, solutions,
                          near, draws)
    learned = model.predict(poses, rows, reference)
    position, rotation = target_frames(torch.as_tensor(poses).to(device))
    limits = model.limits()
    tol = {"max_iterations": iterations, "pos_tol": pos_tol, "rot_tol": rot_tol}
    sol = dls_refine(learned, position, rotation, rows, limits, **tol)
    sol.method = "learned"

    def try_again(starts, skip: Tensor | None = None) -> bool:
        """Refine the unconverged targets (but ``skip``) from ``starts(indices)`` and keep what is closer; False: none
        left."""
        todo = (~sol.converged & (~skip if skip is not None else True)).nonzero().squeeze(1)
        if len(todo) == 0:
            return False
        sub_rows = {k: v if v.dim() == 1 else v[todo] for k, v in rows.items()}
        again = dls_refine(starts(todo), position[todo], rotation[todo], sub_rows, limits, **tol)
        sol.iterations[todo] += again.iterations
        closer = closeness(again.pos_err, again.rot_err, pos_tol, rot_tol) < closeness(
            sol.pos_err[todo], sol.rot_err[todo], pos_tol, rot_tol)
        take = todo[closer]
        for name in ("theta", "pos_err", "rot_err", "converged"):
            getattr(sol, name)[take] = getattr(again, name)[closer]
        return True

    if reference is not None and iterations > 0:
        given = torch.as_tensor(reference).to(device=device, dtype=torch.float64)
        # the seed already is the reference (to the model's float32) where a guarded model kept theta_ref
        same = torch.isclose(learned, given, rtol=0, atol=1e-6).all(-1)
        try_again(lambda todo: given[todo], skip=same)
    generator = torch.Generator(device=device).manual_seed(seed)
    for _ in range(restarts):
        if not try_again(lambda todo: limits.sample(len(todo), generator)):
            break
    toward = near if near is not None else reference
    if toward is not None:  # multi-turn joints in the turn nearest the current joints (a joint move, not a spin)
        sol.theta = limits.nearest_turn(sol.theta, torch.as_tensor(toward).to(sol.theta))
    return sol


def robot_targets(family: Family, poses: Tensor, pos_tol: float, rot_tol: float) -> tuple[Tensor, float, float]:
    """Robot-frame poses (the family's tool in its base frame) as chain-frame (B, 4, 4) targets
    ``base^-1 T tool^-1``, with the chain's tolerances that keep the tool's within ``pos_tol`` and ``rot_tol``:
    the tool at distance t from D-H frame n misses by at most dp + t dR (``|R t - t| = 2 sin(dR / 2) t``), so
    ``(pos_tol / 2, min(rot_tol, pos_tol / 2t))``; unchanged for a family without base and tool."""
    if family.base is None and family.tool is None:
        return poses, pos_tol, rot_tol
    position, rotation = target_frames(poses)
    target = torch.eye(4, dtype=torch.float64, device=position.device).repeat(len(position), 1, 1)
    target[:, :3, :3], target[:, :3, 3] = rotation, position
    base = torch.from_numpy(np.linalg.inv(family.base_matrix())).to(target)
    tool = torch.from_numpy(np.linalg.inv(family.tool_matrix())).to(target)
    return (base @ target @ tool, *robot_tolerances(family, pos_tol, rot_tol))


def robot_tolerances(family: Family, pos_tol: float, rot_tol: float) -> tuple[float, float]:
    """The chain's tolerances that keep the family's tool within ``pos_tol`` and ``rot_tol`` (:func:`robot_targets`):
    ``(pos_tol / 2, min(rot_tol, pos_tol / 2t))`` for a tool at distance t from D-H frame n, else unchanged."""
    reach = float(np.linalg.norm(family.tool_matrix()[:3, 3]))
    if reach > 0:
        return pos_tol / 2, min(rot_tol, pos_tol / (2 * reach))
    return pos_tol, rot_tol


def _to(every: MultiSolution, device: torch.device) -> MultiSolution:
    if device.type == "cpu":
        return every
    return MultiSolution(**{k: v.to(device) if isinstance(v, Tensor) else v for k, v in vars(every).items()})


def _solve_all(model: LearnedIK, poses: Tensor, rows: dict[str, Tensor], reference: Tensor | None, iterations: int,
               pos_tol: float, rot_tol: float, restarts: int, seed: int, solutions: int,
               near: Tensor | None, draws: int | None = None) -> MultiSolution:
    """:func:`solve` with ``solutions``: K candidates (the K most spread of ``draws``) and ``restarts`` random starts
    per target, refined in one batch, polished and merged."""
    if isinstance(solutions, bool) or not isinstance(solutions, int) or solutions < 1:
        raise ValueError(f"solutions {solutions!r}: expected a number of candidates per target >= 1")
    device = model.device
    size = torch.as_tensor(poses).shape[0]
    if near is not None:
        near = torch.as_tensor(near)
        if near.shape != (size, model.dof):
            raise ValueError(f"near of shape {tuple(near.shape)}: expected ({size}, {model.dof}), the current joints "
                             "of each target")
        near = near.to(device=device, dtype=torch.float64)
    generator = torch.Generator(device=device).manual_seed(seed)
    limits = model.limits()
    starts = model.spread_candidates(poses, rows, solutions, draws, reference, generator)
    if restarts:
        extra = limits.sample(size * restarts, generator).reshape(size, restarts, model.dof)
        starts = torch.cat([starts, extra.to(starts)], dim=1)
    position, rotation = target_frames(torch.as_tensor(poses).to(device))
    every = refine_all(starts, position, rotation, rows, limits, max_iterations=iterations, pos_tol=pos_tol,
                       rot_tol=rot_tol, near=near)
    every.method = "learned"
    toward = near if near is not None else reference
    if toward is not None:  # each solution's multi-turn joints in the turn nearest the current joints
        every.theta = limits.nearest_turn(every.theta, torch.as_tensor(toward).to(every.theta)[:, None, :])
    return every
