"""GraphMatic graph features from D-H rows and target poses: the one place every graph is built from.

A manipulator graph has one node per joint and all graphs of a family share one topology. Node i carries
the target pose and the joint's angular offset, ``[x, y, z, <orientation>, theta_off_i]`` (plus
``theta_ref_i`` in reference-guided ``rg`` mode); the target is ``theta_i``. The orientation is the
paper's roll, pitch, yaw or a singularity-free alternative (``orientation``, :data:`ORIENTATIONS`): the
unit quaternion ``qw, qx, qy, qz`` or the nine entries of the rotation matrix, row by row.
A family with prismatic joints (SCARA's quill, a linear axis) adds one column after theta_off, ``slides_i``: 1 on
a node whose joint slides, 0 on the others (families of revolute joints keep the paper's layout); a sliding
joint's target ``theta_i`` is its travel q_i, metres, added to d_i, its theta_off its fixed angle, and its edges'
U_i the row's fixed part, ``hypot(a_i, d_i)`` (``docs/robots.md``).
With ``feedback`` (ours, RG only) every node also carries the pose error of the reference,
``[p - p_ref, log(R R_ref^T)]`` (metres, radians, base frame): the target pose against the pose of
theta_ref on the configuration's chain (:func:`reference_feedback`), placed before theta_ref; the model
then learns a correction step from where theta_ref lands rather than the whole inverse.
A directed edge i -> j (sender i, receiver j) carries link geometry, chosen by ``edge_features``
(:data:`EDGE_FEATURES`; ``docs/data.md`` compares them by training):

* ``pair`` (default): ``[alpha_i, U_i, alpha_j, U_j]``, the twist and link length of both ends' links;
* ``receiver``: ``[alpha_j, U_j]``, the receiver's own link;
* ``sender``: ``[alpha_i, U_i]``, the sender's link (the paper's "alpha_i, l_i" read literally). In DE
  mode it makes joints 1 and 3 of ``dof3`` indistinguishable: equal node features, and one edge each,
  from joint 2, carrying the same link;
* ``sender_hop``: ``[alpha_i, U_i, j - i]``, the sender's link and the signed hop along the chain.

With ``neighbour`` connectivity the edges are the chain in both directions; with ``full`` every ordered
pair.

Units are the package's: metres and radians. Poses are in the base frame of the chain (frame 0 of the
D-H convention, see :mod:`graphmatic_pl.kinematics.dh`) in the layout of the stored samples,
``[x, y, z, roll, pitch, yaw, qw, qx, qy, qz]`` (:data:`graphmatic_pl.data.storage.POSE_COLUMNS`,
orientation convention of :mod:`graphmatic_pl.kinematics.pose`).

:class:`~graphmatic_pl.data.graphs.ManipulatorGraphs` builds its batches from these functions, and
:func:`graph_batch` builds the same ``Batch`` from tensors in memory (an IK solver's query, the inputs of
a symbolic distillation of phi_e and phi_v, a robot without a dataset): the tests check the two bit for
bit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Literal

import numpy as np
import torch
from torch import Tensor
from torch_geometric.data import Batch

from graphmatic_pl._compat import DataBatch, set_num_graphs
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.family import DH_FIELDS, DHTable, Family, dh_fields, joint_kinds
from graphmatic_pl.kinematics.pose import matrix_to_quat, matrix_to_rpy, rpy_to_matrix

__all__ = [
    "Mode", "Connectivity", "EdgeFeatures", "Orientation", "MODES", "CONNECTIVITIES", "ORIENTATIONS",
    "EDGE_FEATURES", "EDGE_LENGTH_COLUMNS", "DEFAULT_EDGE_FEATURES", "DH_FIELDS", "edge_template", "node_feature_count",
    "orientation_features", "stored_pose", "link_lengths", "edge_table", "node_features", "batch_topology",
    "uniform_batch", "graph_batch", "check_settings", "dh_rows", "reference_feedback", "FEEDBACK_SIZE",
    "check_feedback", "next_round", "feedback_error", "chain_rows",
]

Mode = Literal["de", "rg"]
Connectivity = Literal["neighbour", "full"]
EdgeFeatures = Literal["pair", "receiver", "sender", "sender_hop"]
Orientation = Literal["rpy", "quaternion", "matrix"]
#: Graph modes: direct estimation and reference guided (the node features carry theta_ref).
MODES = ("de", "rg")
#: Edge sets of a graph (see :func:`edge_template`).
CONNECTIVITIES = ("neighbour", "full")
#: Orientation inputs of the nodes and their sizes (see the module docstring).
ORIENTATIONS = {"rpy": 3, "quaternion": 4, "matrix": 9}
#: Edge feature designs and their sizes (see the module docstring).
EDGE_FEATURES = {"pair": 4, "receiver": 2, "sender": 2, "sender_hop": 3}
#: The columns of each edge design that hold a link length U (``model.message_lengths: linear`` multiplies them).
EDGE_LENGTH_COLUMNS = {"pair": (1, 3), "receiver": (1,), "sender": (1,), "sender_hop": (1,)}
DEFAULT_EDGE_FEATURES = "pair"
#: The D-H parameters of a joint, as :class:`~graphmatic_pl.kinematics.family.DHTable` names them.
#: Widths of the accepted pose layouts: stored, position + roll-pitch-yaw, position + quaternion.
_POSE_WIDTHS = (10, 6, 7)
#: Node features the reference's pose error adds (``feedback``): 3 of position, 3 of rotation vector.
FEEDBACK_SIZE = 6
#: ``config_id`` of graphs that do not come from a dataset's configuration.
NO_CONFIG = -1


def check_settings(mode: str, connectivity: str, edge_features: str, orientation: str) -> None:
    """Raise :class:`UserInputError` naming the first setting that is not one of its known values."""
    for name, value, known in (("mode", mode, MODES), ("connectivity", connectivity, CONNECTIVITIES),
                               ("edge_features", edge_features, EDGE_FEATURES),
                               ("orientation", orientation, ORIENTATIONS)):
        if value not in known:
            raise UserInputError(f"{name} '{value}': expected one of {', '.join(known)}")


def edge_template(num_nodes: int, connectivity: Connectivity) -> Tensor:
    """Edges of one graph, shape (2, E), rows (sender, receiver).

    ``neighbour``: (0,1), (1,0), (1,2), (2,1), ...; ``full``: every ordered pair i != j, by sender.
    """
    if connectivity == "neighbour":
        pairs = [(i, j) for i in range(num_nodes - 1) for (i, j) in ((i, i + 1), (i + 1, i))]
    elif connectivity == "full":
        pairs = [(i, j) for i in range(num_nodes) for j in range(num_nodes) if i != j]
    else:
        raise ValueError(f"unknown connectivity {connectivity!r}: expected 'neighbour' or 'full'")
    return torch.tensor(pairs, dtype=torch.long).reshape(-1, 2).t().contiguous()


def node_feature_count(mode: Mode, orientation: str = "rpy", feedback: bool = False, slides: bool = False) -> int:
    """Node feature size: position, orientation, theta_off (the joint-type flag where the family ``slides``, the
    reference's pose error with ``feedback``, and theta_ref in RG mode)."""
    return 3 + ORIENTATIONS[orientation] + 1 + bool(slides) + FEEDBACK_SIZE * bool(feedback) + (mode == "rg")


def chain_rows(dh: Tensor) -> dict[str, Tensor]:
    """A batch's ``dh`` (B, n, 4 or 5) as the mapping the kinematics take: ``a, d, alpha, theta_off`` (B, n) each,
    and ``prismatic`` (n,) bool where a fifth column holds the joint types (a family with sliding joints; the
    types are the family's, so the first graph's are every graph's)."""
    rows = {k: dh[:, :, j] for j, k in enumerate(DH_FIELDS)}
    if dh.shape[-1] > len(DH_FIELDS):
        rows["prismatic"] = dh[0, :, len(DH_FIELDS)] != 0
    return rows


def check_feedback(mode: str, feedback: bool) -> None:
    """Refuse ``feedback`` without a reference (DE mode)."""
    if feedback and mode != "rg":
        raise UserInputError("feedback: the pose error of theta_ref needs a reference: data.mode rg")


def reference_feedback(theta_ref: Tensor, dh: Mapping[str, Tensor], pose: Tensor) -> Tensor:
    """The pose error of the references: target pose against the pose of theta_ref on each sample's chain.

    Args:
        theta_ref: (B, n) reference angles, radians.
        dh: D-H rows ``a, d, alpha, theta_off``, each (n,) or (B, n) (metres, radians).
        pose: (B, 10) target poses, stored layout (the rotation is taken from the quaternion).

    Returns:
        (B, 6) ``[p - p_ref, log(R R_ref^T)]`` in ``pose``'s dtype, computed in float64 (metres, radians, base
        frame; :func:`graphmatic_pl.kinematics.jacobian.pose_error`).
    """
    from graphmatic_pl.kinematics.jacobian import dh_kinematics, pose_error
    from graphmatic_pl.kinematics.pose import quat_to_matrix

    rows = {k: torch.as_tensor(dh[k], dtype=torch.float64, device=pose.device) for k in DH_FIELDS}
    kinds = joint_kinds(dh)
    position, rotation, _ = dh_kinematics(theta_ref.double(), **rows,
                                          prismatic=None if kinds is None else torch.as_tensor(kinds,
                                                                                               device=pose.device))
    error, _, _ = pose_error(position, rotation, pose[:, :3].double(), quat_to_matrix(pose[:, 6:10].double()))
    return error.to(pose.dtype)


def orientation_features(pose: Tensor, orientation: str) -> Tensor:
    """The orientation input of stored poses.

    Args:
        pose: (S, 10) poses ``x, y, z, roll, pitch, yaw, qw, qx, qy, qz`` (metres, radians).
        orientation: one of :data:`ORIENTATIONS`.

    Returns:
        ``(S, 3)`` roll, pitch, yaw, ``(S, 4)`` the quaternion or ``(S, 9)`` the rotation matrix row by row
        (computed in float64 from the stored quaternion), in ``pose``'s dtype.
    """
    if orientation == "rpy":
        return pose[:, 3:6]
    if orientation == "quaternion":
        return pose[:, 6:10]
    from pytorch_kinematics.transforms import quaternion_to_matrix

    return quaternion_to_matrix(pose[:, 6:10].double()).reshape(-1, 9).to(pose.dtype)


def stored_pose(pose: Tensor) -> Tensor:
    """Poses in the stored layout, from any of the accepted layouts.

    The missing orientation is computed in float64 with the package's pose helpers
    (:mod:`graphmatic_pl.kinematics.pose`, pytorch_kinematics' transforms): the quaternion of roll, pitch,
    yaw (``w >= 0``), or roll, pitch, yaw of a quaternion (normalised first, then ``w >= 0``).

    Args:
        pose: (B, 10) ``[x, y, z, roll, pitch, yaw, qw, qx, qy, qz]`` (returned as it is), (B, 6)
            ``[x, y, z, roll, pitch, yaw]`` or (B, 7) ``[x, y, z, qw, qx, qy, qz]``; metres, radians,
            ``R = Rz(yaw) Ry(pitch) Rx(roll)``, quaternions (w, x, y, z).

    Returns:
        (B, 10) poses in ``pose``'s dtype.
    """
    if pose.dim() != 2 or pose.shape[1] not in _POSE_WIDTHS:
        raise ValueError(f"pose of shape {tuple(pose.shape)}: expected (B, 10) [x, y, z, roll, pitch, yaw, qw, qx, "
                         "qy, qz], (B, 6) [x, y, z, roll, pitch, yaw] or (B, 7) [x, y, z, qw, qx, qy, qz]")
    if pose.shape[1] == 10:
        return pose
    from pytorch_kinematics.transforms import quaternion_to_matrix, standardize_quaternion

    position, orientation = pose[:, :3], pose[:, 3:].double()
    if pose.shape[1] == 6:
        rpy, quat = orientation, matrix_to_quat(rpy_to_matrix(orientation))
    else:
        quat = standardize_quaternion(orientation / orientation.norm(dim=-1, keepdim=True))
        rpy = matrix_to_rpy(quaternion_to_matrix(quat))
    return torch.cat([position, rpy.to(pose.dtype), quat.to(pose.dtype)], dim=1)


def link_lengths(a: Tensor, d: Tensor, length: Family | Sequence[str]) -> Tensor:
    """The link lengths U_i of D-H rows: ``a_i`` or ``d_i``, whichever the family names joint i's length.

    The inverse of :meth:`Family.dh_table <graphmatic_pl.kinematics.family.Family.dh_table>`, which puts
    U_i into ``a_i`` or ``d_i`` by the joint's ``length`` key; a generated dataset's manifest stores the
    same values as ``link_lengths`` (bit for bit, the tests check it).

    Args:
        a: (..., n) D-H link lengths a_i, metres.
        d: (..., n) D-H offsets d_i, metres (same shape as ``a``).
        length: a :class:`Family`, or per joint ``"a"`` or ``"d"`` (the family file's ``length`` key; for a
            robot without a family, the parameter that is the link's length), or ``"ad"`` for
            ``hypot(a_i, d_i)`` (a real robot's row, read by the ``scale`` sampling).

    Returns:
        (..., n) link lengths, metres, in ``a``'s dtype.
    """
    keys = [joint.length for joint in length.joints] if isinstance(length, Family) else list(length)
    if len(keys) != a.shape[-1] or set(keys) - {"a", "d", "ad"}:
        raise ValueError(f"length {keys!r}: expected 'a', 'd' or 'ad' for each of the {a.shape[-1]} joints")
    from_a = torch.tensor([key == "a" for key in keys], device=a.device)
    out = torch.where(from_a, a, d)
    if "ad" in keys:  # a real robot's row (the scale sampling): the distance it moves the next joint's origin
        both = torch.tensor([key == "ad" for key in keys], device=a.device)
        out = torch.where(both, torch.hypot(a, d), out)
    return out


def edge_table(alpha: Tensor, length: Tensor, template: Tensor, edge_features: EdgeFeatures) -> Tensor:
    """Edge features of every configuration, shape (C, E, F_e).

    Args:
        alpha: (C, n) D-H twists, radians.
        length: (C, n) link lengths U_i, metres (see :func:`link_lengths`).
        template: (2, E) edges of one graph, rows (sender, receiver), see :func:`edge_template`.
        edge_features: the design, one of :data:`EDGE_FEATURES`.

    Returns:
        (C, E, F_e) in ``alpha``'s dtype, edges in ``template``'s order.
    """
    sender, receiver = template
    if edge_features not in EDGE_FEATURES:
        raise UserInputError(f"edge_features '{edge_features}': expected one of {', '.join(EDGE_FEATURES)}")
    ends = {"pair": (sender, receiver), "receiver": (receiver,), "sender": (sender,), "sender_hop": (sender,)}
    parts = [feature[:, end] for end in ends[edge_features] for feature in (alpha, length)]
    if edge_features == "sender_hop":
        parts.append((receiver - sender).to(alpha.dtype).expand(alpha.shape[0], -1))
    return torch.stack(parts, dim=-1)


def node_features(pose: Tensor, theta_off: Tensor, theta_ref: Tensor | None = None, *,
                  orientation: Orientation, feedback: Tensor | None = None, slides: Tensor | None = None) -> Tensor:
    """Node features of graphs: ``[x, y, z, <orientation>, theta_off_i(, slides_i)(, <feedback>)(, theta_ref_i)]``
    on node i.

    Args:
        pose: (B, 10) target poses in the stored layout (see :func:`stored_pose`), metres, radians.
        theta_off: (B, n) joint angle offsets of the D-H rows, radians.
        theta_ref: (B, n) reference joint angles, radians, for RG mode; ``None`` for DE mode.
        orientation: the orientation input, one of :data:`ORIENTATIONS`.
        feedback: (B, 6) the references' pose error (:func:`reference_feedback`), the same on every node, or
            ``None`` (default).
        slides: (n,) bool, the family's sliding joints, or ``None`` (default: every joint revolute, no column).

    Returns:
        (B, n, F) in ``pose``'s dtype, ``F = node_feature_count(mode, orientation, feedback is not None,
        slides is not None)``; theta_ref, if any, is the last feature.
    """
    size, n = theta_off.shape
    k = 3 + ORIENTATIONS[orientation]
    extra = 0 if feedback is None else FEEDBACK_SIZE
    flag = slides is not None
    x = torch.empty(size, n, k + 1 + flag + extra + (theta_ref is not None), dtype=pose.dtype, device=pose.device)
    x[:, :, :3] = pose[:, None, :3]
    x[:, :, 3:k] = orientation_features(pose, orientation)[:, None, :]
    x[:, :, k] = theta_off
    if flag:
        x[:, :, k + 1] = torch.as_tensor(slides, device=pose.device).to(pose.dtype)
        k += 1
    if feedback is not None:
        x[:, :, k + 1:k + 1 + extra] = feedback[:, None, :]
    if theta_ref is not None:
        x[:, :, -1] = theta_ref
    return x


def batch_topology(template: Tensor, num_nodes: int, size: int) -> tuple[Tensor, Tensor, Tensor]:
    """``edge_index`` (2, B E), ``batch`` (B n,) and ``ptr`` (B + 1,) of ``size`` graphs of one topology.

    Args:
        template: (2, E) edges of one graph (see :func:`edge_template`); the results are on its device.
        num_nodes: n, the nodes of one graph.
        size: B, the number of graphs.
    """
    device = template.device
    offsets = torch.arange(size, device=device) * num_nodes
    edge_index = (template[:, None, :] + offsets[None, :, None]).reshape(2, -1)
    return (edge_index, torch.arange(size, device=device).repeat_interleave(num_nodes),
            torch.arange(size + 1, device=device) * num_nodes)


def uniform_batch(x: Tensor, edge_attr: Tensor, template: Tensor, *, mode: Mode, pose: Tensor, sample: Tensor,
                  config_id: Tensor, y: Tensor | None = None,
                  topology: tuple[Tensor, Tensor, Tensor] | None = None, dh: Tensor | None = None) -> Batch:
    """A ``Batch`` of B graphs of one topology, equal to ``Batch.from_data_list`` of its graphs.

    It carries ``edge_template``, which makes ``GraphMaticModule.forward`` take its fast path
    (``GraphMaticConv.forward_uniform``).

    Args:
        x: (B, n, F) node features (see :func:`node_features`; in RG mode the last one is theta_ref).
        edge_attr: (B, E, F_e) edge features (see :func:`edge_table`).
        template: (2, E) edges of one graph.
        mode: ``"de"`` or ``"rg"``: whether the batch gets ``theta_ref``.
        pose: (B, 10) target poses, stored layout.
        sample: (B,) the graphs' sample indices.
        config_id: (B,) the graphs' configurations.
        y: (B, n) joint angles, radians, or ``None`` (then the batch has no ``y``).
        topology: ``batch_topology(template, n, B)`` if the caller caches it (shared, not copied).
        dh: (B, n, 4) float64 D-H rows ``a, d, alpha, theta_off`` of every graph, for models that evaluate the
            chain (the feedback rounds and the forward-kinematics loss of ``GraphMaticModule``); ``None``: the
            batch has none (default).

    Returns:
        A ``Batch`` with ``x`` (B n, F), ``edge_index`` (2, B E), ``edge_attr`` (B E, F_e), ``y`` (B n,) if
        given, in RG mode ``theta_ref`` (B n,), the references in radians (a view of the last column of ``x``:
        no copy, and the same numbers by construction), ``batch`` (B n,), ``ptr`` (B + 1,), per graph
        ``config_id`` (B,), ``pose`` (B, 10) and ``sample`` (B,), ``edge_template`` (2, E) and ``dh`` if given.
    """
    size, n = x.shape[:2]
    edge_index, batch_vector, ptr = topology if topology is not None else batch_topology(template, n, size)
    nodes = x.reshape(size * n, -1)
    attrs = {"x": nodes, "edge_index": edge_index, "edge_attr": edge_attr.reshape(size * template.shape[1], -1)}
    if y is not None:
        attrs["y"] = y.reshape(-1)
    if mode == "rg":
        attrs["theta_ref"] = nodes.select(1, -1)  # a view: no copy
    # type.__call__ = DataBatch(...) without the metaclass's per-call class lookup (see _compat.DataBatch).
    if dh is not None:
        attrs["dh"] = dh
    batch = type.__call__(DataBatch, **attrs, config_id=config_id, pose=pose, sample=sample, batch=batch_vector,
                          ptr=ptr, edge_template=template)
    set_num_graphs(batch, size)
    return batch


def dh_rows(dh: DHTable | Mapping[str, Tensor | np.ndarray], size: int,
             device: torch.device) -> tuple[dict[str, Tensor], bool]:
    """The D-H parameters as float64 tensors on ``device``, each (n,) when all poses share them, else (B, n)
    (a shared row among per-pose ones is repeated); and whether they are shared.

    Args:
        dh: a :class:`DHTable`, or a mapping with ``a``, ``d``, ``alpha``, ``theta_off``, each (n,) or (B, n).
        size: B, the number of poses.
        device: where the tensors go.
    """
    values = dh_fields(dh)
    rows = {k: torch.as_tensor(v, dtype=torch.float64, device=device) for k, v in values.items()}
    n = rows["a"].shape[-1] if rows["a"].dim() else 0
    for k, v in rows.items():
        if v.shape not in ((n,), (size, n)) or n == 0:
            raise ValueError(f"dh.{k} of shape {tuple(v.shape)}: expected ({n},) for every sample or ({size}, {n}), "
                             f"one row per pose, with n >= 1 joints")
    shared = all(v.dim() == 1 for v in rows.values())
    if not shared:
        rows = {k: v.expand(size, n) for k, v in rows.items()}
    return rows, shared


def graph_batch(
    dh: DHTable | Mapping[str, Tensor | np.ndarray],
    pose: Tensor,
    theta_ref: Tensor | None = None,
    *,
    length: Family | Sequence[str],
    mode: Mode,
    connectivity: Connectivity,
    edge_features: EdgeFeatures,
    orientation: Orientation,
    feedback: bool = False,
    theta: Tensor | None = None,
    config_id: Tensor | None = None,
    sample: Tensor | None = None,
    cache: dict | None = None,
) -> Batch:
    """The ``Batch`` of the graphs of target poses on given D-H rows, built in memory.

    The same ``Batch`` as :meth:`ManipulatorGraphs.batch <graphmatic_pl.data.graphs.ManipulatorGraphs.batch>`
    returns for the same D-H rows, poses and references (same attributes, float32, bit for bit), so a
    trained ``GraphMaticModule`` takes it as it takes a dataset's batch. The settings must be those the
    model was trained with (the data config's ``mode``, ``connectivity``, ``edge_features``,
    ``orientation``): they have no defaults, so that none is chosen silently.

    Args:
        dh: the D-H rows (metres, radians): a :class:`DHTable` of one configuration, or a mapping with
            ``a``, ``d``, ``alpha``, ``theta_off``, each (n,), shared by all poses, or (B, n), one row per
            pose (for example ``ManipulatorGraphs.chain_tables()`` indexed by the samples' ``config_row``).
        pose: the B target poses of the end effector in the chain's base frame (metres, radians): (B, 10)
            ``[x, y, z, roll, pitch, yaw, qw, qx, qy, qz]`` as the dataset stores them, (B, 6)
            ``[x, y, z, roll, pitch, yaw]`` or (B, 7) ``[x, y, z, qw, qx, qy, qz]`` (see :func:`stored_pose`).
        theta_ref: (B, n) reference joint angles, radians: required in RG mode, ``None`` in DE mode.
        length: which D-H parameter is each joint's link length U_i: a :class:`Family` or per joint ``"a"``
            or ``"d"`` (see :func:`link_lengths`).
        mode: ``"de"`` or ``"rg"``.
        connectivity: ``"neighbour"`` or ``"full"``.
        edge_features: one of :data:`EDGE_FEATURES`.
        orientation: one of :data:`ORIENTATIONS`.
        feedback: whether the nodes carry the references' pose error (ours, RG only; see the module docstring)
            (default: ``False``, the paper's graphs).
        theta: (B, n) known joint angles, radians, stored as ``y``; ``None`` (an IK query): the batch has
            no ``y`` (``batch.y`` is ``None``, so a loss on it fails instead of training on a placeholder)
            (default: ``None``).
        config_id: (B,) configuration ids (default: ``None``, ``-1`` for every graph: no dataset
            configuration).
        sample: (B,) sample ids (default: ``None``, ``0..B-1``).
        cache: a dict the caller keeps between calls (:class:`graphmatic_pl.ik.LearnedIK` does): what does not
            depend on the targets, kept there and taken from it: the edge template, each shared arm's edge features
            and each batch size's topology (default: ``None``: computed every call). The batch is the same.

    Returns:
        A ``Batch`` of B graphs as :func:`uniform_batch` describes, on ``pose``'s device; ``pose`` is (B, 10)
        in the stored layout.
    """
    check_settings(mode, connectivity, edge_features, orientation)
    check_feedback(mode, feedback)
    pose = stored_pose(torch.as_tensor(pose)).to(torch.float32)
    device = pose.device
    size = pose.shape[0]
    rows, shared = dh_rows(dh, size, device)
    n = rows["a"].shape[-1]
    if (theta_ref is None) != (mode == "de"):
        raise ValueError("theta_ref: expected (B, n) reference angles in 'rg' mode and None in 'de' mode")

    def per_joint(name: str, value: Tensor | None) -> Tensor | None:
        if value is None:
            return None
        value = torch.as_tensor(value).to(device=device, dtype=torch.float32)
        if value.shape != (size, n):
            raise ValueError(f"{name} of shape {tuple(value.shape)}: expected ({size}, {n}), one row per pose")
        return value

    theta_ref, theta = per_joint("theta_ref", theta_ref), per_joint("theta", theta)
    kinds = joint_kinds(dh)
    if kinds is None and isinstance(length, Family):  # the family's sliding joints
        kinds = length.prismatic
    slides = None if kinds is None else torch.as_tensor(kinds, device=device)
    if slides is not None:
        if slides.shape != (n,):
            raise ValueError(f"prismatic flags of shape {tuple(slides.shape)}: expected ({n},), one per joint")
        rows["prismatic"] = slides
    # What does not depend on the targets, from the caller's cache where it keeps one. Keys hold the length rule
    # (a family, by identity: one cache per family) and the settings, so a cache never answers for another.
    rule = id(length) if isinstance(length, Family) else tuple(length)
    template = _cached(cache, ("template", n, connectivity, str(device)),
                       lambda: edge_template(n, connectivity).to(device))
    if shared:  # one configuration: its edge features once, repeated
        arm = ("arm", rule, connectivity, edge_features, str(device),
               *(rows[k].cpu().numpy().tobytes() for k in DH_FIELDS))
        features, offsets = _cached(cache, arm, lambda: (edge_table(
            rows["alpha"][None], link_lengths(rows["a"], rows["d"], length)[None], template, edge_features).float(),
            rows["theta_off"].float()))
        edge_attr, theta_off = features.expand(size, -1, -1), offsets.expand(size, n)
    else:
        alpha, lengths = rows["alpha"], link_lengths(rows["a"], rows["d"], length)
        edge_attr = edge_table(alpha, lengths, template, edge_features).float()
        theta_off = rows["theta_off"].float()
    error = reference_feedback(theta_ref, rows, pose) if feedback else None
    x = node_features(pose, theta_off, theta_ref, orientation=orientation, feedback=error, slides=slides)
    config_id = (torch.full((size,), NO_CONFIG, device=device) if config_id is None
                 else torch.as_tensor(config_id, dtype=torch.long, device=device))
    sample = torch.arange(size, device=device) if sample is None else torch.as_tensor(sample, dtype=torch.long,
                                                                                      device=device)
    for name, value in (("config_id", config_id), ("sample", sample)):
        if value.shape != (size,):
            raise ValueError(f"{name} of shape {tuple(value.shape)}: expected ({size},), one per pose")
    dh = torch.stack([rows[k].expand(size, n) for k in DH_FIELDS]
                     + ([] if slides is None else [slides.to(torch.float64).expand(size, n)]), dim=-1)
    topology = _cached(cache, ("topology", n, connectivity, str(device), size),
                       lambda: batch_topology(template, n, size))
    return uniform_batch(x, edge_attr, template, mode=mode, pose=pose, sample=sample, config_id=config_id, y=theta,
                         dh=dh, topology=topology)


#: Entries a :func:`graph_batch` cache holds at most; when full it starts again (many arms or batch sizes seen).
CACHE_ENTRIES = 256


def _cached(cache: dict | None, key: tuple, make):
    """``cache[key]``, made by ``make()`` where missing; ``make()`` alone without a cache."""
    if cache is None:
        return make()
    value = cache.get(key)
    if value is None:
        if len(cache) >= CACHE_ENTRIES:
            cache.clear()
        value = cache[key] = make()
    return value


def next_round(batch: Batch, theta: Tensor) -> Batch:
    """The batch of the next feedback round: ``theta`` (total nodes,) as the new reference, and its pose error.

    A shallow copy of ``batch`` (graphs built with ``feedback``, carrying ``dh``) whose node features have the
    new theta_ref in their last column and its pose error (:func:`reference_feedback`) in the six before it;
    ``theta_ref`` is the view of that column, as in every batch.
    """
    import copy

    size, n = batch.num_graphs, batch.dh.shape[1]
    reference = theta.detach().to(batch.x.dtype).reshape(size, n)
    rows = chain_rows(batch.dh)
    x = batch.x.reshape(size, n, -1).clone()
    x[:, :, -1] = reference
    x[:, :, -1 - FEEDBACK_SIZE:-1] = reference_feedback(reference, rows, batch.pose)[:, None, :]
    out = copy.copy(batch)
    out.x = x.reshape(size * n, -1)
    out.theta_ref = out.x.select(1, -1)
    return out


def feedback_error(batch: Batch) -> Tensor:
    """The pose error of each graph's theta_ref as its feedback columns hold it: (B, 2), ``|p - p_ref|²`` (m²) and
    ``angle²`` (rad², ``angle`` the geodesic angle between target and reference rotation, the norm of the feedback's
    rotation vector), in the node features' dtype.

    Graphs built with ``feedback`` (:func:`graph_batch`, :func:`next_round`); every node of a graph carries the
    same feedback, so node 0's is read.
    """
    size = batch.num_graphs
    x = batch.x.reshape(size, -1, batch.x.shape[-1])
    error = x[:, 0, -1 - FEEDBACK_SIZE:-1].square()
    return torch.stack([error[:, :3].sum(-1), error[:, 3:].sum(-1)], dim=-1)
