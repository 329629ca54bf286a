"""Pure summaries of an evaluated split: the poses of predicted joint angles, their errors, the baselines' figures,
the share of samples a model made worse than its reference, and the rows of ``predictions.parquet``.

Nothing here reads a trainer or writes a file: :class:`graphmatic_pl.metrics.PoseMetrics` gathers a split and
calls these, :mod:`graphmatic_pl.metrics.report` writes and prints what they return.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa
import torch
from torch import Tensor
from torchmetrics.functional import r2_score

from graphmatic_pl.kinematics.dh import dh_chain
from graphmatic_pl.kinematics.family import DH_FIELDS, DHTable
from graphmatic_pl.kinematics.pose import pose_from_matrix
from graphmatic_pl.metrics.angles import angle_mse, angle_r2, wrapped_mean
from graphmatic_pl.metrics.pose_errors import euler_error_deg, geodesic_error_deg, position_error_cm, summarize

__all__ = ["forward_poses", "config_rows", "reach_m", "split_errors", "angle_summary", "error_summary",
           "baseline_constants", "baseline_metrics", "pose_metrics", "worse_than_reference", "predictions_table",
           "ERRORS", "ANGLE_METRICS", "STATS", "WORSE"]

#: Pose errors reported per split, named with their units: position (cm), position as a share of the
#: configuration's reach (the sum of its link lengths U_i, percent), Euler and geodesic orientation (deg).
ERRORS = ("pos_err_cm", "pos_err_reach_pct", "orn_err_deg", "geo_err_deg")
#: Joint-angle figures of a split: the paper's measure (angles as numbers) and the wrapped one
#: (:mod:`graphmatic_pl.metrics.angles`).
ANGLE_METRICS = ("loss", "r2", "loss_wrapped", "r2_wrapped")
#: Statistics of every error.
STATS = ("mean", "std", "median", "p95", "max")
#: The errors whose share of samples made worse than the reference is reported (RG): position (its share of
#: reach orders the samples of a configuration alike), Euler and geodesic orientation.
WORSE = ("pos_err_cm", "orn_err_deg", "geo_err_deg")
_POSE6 = ("x", "y", "z", "roll", "pitch", "yaw")


def forward_poses(theta: Tensor, config_id: Tensor, tables: dict[str, Tensor]) -> Tensor:
    """End-effector poses of predicted joint angles, from each sample's pytorch_kinematics chain.

    Args:
        theta: (B, n) joint angles, radians.
        config_id: (B,) configuration of every sample.
        tables: per-configuration D-H rows (``config_ids`` (C,), ``a``, ``d``, ``alpha``, ``theta_off`` (C, n)).

    Returns:
        (B, 10) poses ``[x, y, z, roll, pitch, yaw, qw, qx, qy, qz]`` in float64.
    """
    poses = torch.empty(theta.shape[0], 10, dtype=torch.float64)
    theta = theta.detach().to("cpu", torch.float64)
    config_id = config_id.cpu()
    for row, cid in enumerate(tables["config_ids"].tolist()):
        mask = config_id == cid
        if not mask.any():
            continue
        slides = tables.get("prismatic")
        table = DHTable(*(tables[k][row].numpy() for k in DH_FIELDS),
                        prismatic=None if slides is None else slides.numpy())
        chain = dh_chain(table, dtype=torch.float64)
        poses[mask] = pose_from_matrix(chain.forward_kinematics(theta[mask]).get_matrix())
    return poses


def config_rows(config_id: Tensor, tables: dict[str, Tensor]) -> Tensor:
    """The row of every sample's configuration in ``tables``, (B,) long, by one table lookup."""
    ids = tables["config_ids"].long()
    lookup = torch.full((int(ids.max()) + 1,), -1, dtype=torch.long)
    lookup[ids] = torch.arange(len(ids))
    return lookup[config_id.long().cpu()]


def reach_m(config_id: Tensor, tables: dict[str, Tensor]) -> Tensor:
    """The reach of every sample's configuration: the sum of its link lengths U_i, metres, (B,) float64."""
    return tables["length"].double().sum(1).index_select(0, config_rows(config_id, tables))


def split_errors(pred_theta: Tensor, target_pose: Tensor, config_id: Tensor,
                 tables: dict[str, Tensor]) -> dict[str, Tensor]:
    """Per-sample pose of the predicted joint angles and its errors against the target pose.

    Args:
        pred_theta: (B, n) predicted joint angles, radians.
        target_pose: (B, 10) target poses (metres, radians, quaternion w, x, y, z).
        config_id: (B,) configuration of every sample.
        tables: per-configuration D-H rows, see :func:`forward_poses`, with ``length`` (C, n), the link
            lengths U_i (m).

    Returns:
        ``pose`` (B, 10) float64, the pose of ``pred_theta``, and ``pos_err_cm``, ``pos_err_reach_pct``
        (the position error in percent of the configuration's reach, :func:`reach_m`), ``orn_err_deg``,
        ``geo_err_deg``, each (B,).
    """
    pred_pose = forward_poses(pred_theta, config_id, tables)
    target_pose = target_pose.detach().cpu().double()
    pos_err_cm = position_error_cm(pred_pose[:, :3], target_pose[:, :3])
    return {
        "pose": pred_pose,
        "pos_err_cm": pos_err_cm,
        "pos_err_reach_pct": pos_err_cm / reach_m(config_id.cpu(), tables),  # cm / m = percent
        "orn_err_deg": euler_error_deg(pred_pose[:, 3:6], target_pose[:, 3:6]),
        "geo_err_deg": geodesic_error_deg(pred_pose[:, 6:], target_pose[:, 6:]),
    }


def angle_summary(pred_theta: Tensor, target_theta: Tensor, measures: tuple[str, ...] = ("paper", "wrapped"),
                  slides: Tensor | None = None) -> dict[str, float]:
    """``loss``, ``r2`` (the paper's measure) and ``loss_wrapped``, ``r2_wrapped`` of (B, n) joint angles; the
    wrapped measure takes a sliding joint's (``slides``, (n,) bool) travel as a number."""
    pred = pred_theta.detach().cpu().double()
    target = target_theta.detach().cpu().double()
    out = {}
    if "paper" in measures:
        # loss: the training objective, the MSE of the joint angles as numbers (rad²), as the paper's Table I
        # reports it; r2 as torchmetrics computes it on the flattened angles (the module logs the same).
        out.update(loss=angle_mse(pred, target), r2=float(r2_score(pred.flatten(), target.flatten())))
    if "wrapped" in measures:
        wrapped = True if slides is None else ~slides.bool()
        out.update(loss_wrapped=angle_mse(pred, target, wrapped=wrapped),
                   r2_wrapped=angle_r2(pred, target, wrapped=wrapped))
    return out


def error_summary(pred_theta: Tensor, target_theta: Tensor, errors: dict[str, Tensor],
                  slides: Tensor | None = None) -> dict[str, float]:
    """The figures of :func:`pose_metrics` from the per-sample errors of :func:`split_errors` (``slides``: the
    sliding joints, :func:`angle_summary`)."""
    out = angle_summary(pred_theta, target_theta, slides=slides)
    for name in ERRORS:
        out.update({f"{name}_{stat}": value for stat, value in summarize(errors[name]).items()})
    return out


def baseline_constants(train_theta: Tensor, slides: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """The DE baselines fitted on the training split: the per-joint constant that is best under the paper's
    measure (the arithmetic mean) and under the wrapped one (:func:`wrapped_mean`), each (n,) radians.

    Args:
        train_theta: (N, n) joint angles of the training split, radians.
        slides: (n,) bool (a tensor or a NumPy array: a family's ``prismatic``), the sliding joints (their travel's
            arithmetic mean under both), or ``None``.
    """
    train_theta = train_theta.double()
    return train_theta.mean(0), wrapped_mean(train_theta, None if slides is None
                                             else ~torch.as_tensor(slides, dtype=torch.bool))


def baseline_metrics(target_theta: Tensor, target_pose: Tensor, config_id: Tensor, tables: dict[str, Tensor],
                     paper: Tensor, wrapped: Tensor) -> tuple[dict[str, float], dict[str, Tensor]]:
    """The figures of a baseline that needs no model, each under its own measure.

    Args:
        target_theta: (B, n) joint angles, radians.
        target_pose, config_id, tables: see :func:`split_errors`.
        paper, wrapped: the baseline's joint angles under the paper's and the wrapped measure, (B, n) (RG: both
            theta_ref) or (n,) constants (DE: :func:`baseline_constants`).

    Returns:
        ``(figures, errors)``: ``baseline_loss``, ``baseline_r2`` (paper's measure, of ``paper``),
        ``baseline_loss_wrapped``, ``baseline_r2_wrapped`` (of ``wrapped``) and ``baseline_<error>_<stat>``, the
        pose errors of ``wrapped`` (a constant's pose is that of its angles on the circle); and those per-sample
        errors, (B,) each, keyed ``baseline_<error>``.
    """
    size = target_theta.shape[0]
    paper, wrapped = (t.double().expand(size, -1) if t.dim() == 1 else t.double() for t in (paper, wrapped))
    errors = split_errors(wrapped, target_pose, config_id, tables)
    slides = tables.get("prismatic")
    figures = {**angle_summary(paper, target_theta, ("paper",)),
               **angle_summary(wrapped, target_theta, ("wrapped",), slides)}
    for name in ERRORS:
        figures.update({f"{name}_{stat}": v for stat, v in summarize(errors[name]).items()})
    return ({f"baseline_{k}": v for k, v in figures.items()},
            {f"baseline_{k}": v for k, v in errors.items() if k != "pose"})


def pose_metrics(pred_theta: Tensor, target_theta: Tensor, target_pose: Tensor, config_id: Tensor,
                 tables: dict[str, Tensor]) -> dict[str, float]:
    """All metrics of one split.

    Args:
        pred_theta, target_theta: (B, n) joint angles, radians.
        target_pose: (B, 10) target poses (metres, radians, quaternion w, x, y, z).
        config_id: (B,) configuration of every sample.
        tables: per-configuration D-H rows, see :func:`forward_poses`.

    Returns:
        ``loss`` (MSE of the joint angles, rad²), ``r2`` (over all joint angles, flattened), the same under the
        wrapped measure (``loss_wrapped``, ``r2_wrapped``, :mod:`graphmatic_pl.metrics.angles`) and
        ``<error>_<stat>`` for error in :data:`ERRORS` and stat in :data:`STATS`.
    """
    return error_summary(pred_theta, target_theta, split_errors(pred_theta, target_pose, config_id, tables),
                         tables.get("prismatic"))


def worse_than_reference(errors: dict[str, Tensor], reference: dict[str, Tensor]) -> dict[str, float]:
    """The share of samples the model made worse than the reference it was given (RG: theta_ref), per error.

    Args:
        errors: per-sample errors of the model's prediction (:func:`split_errors`), (B,) each.
        reference: the same errors of the reference, keyed as ``errors`` or with the prefix ``baseline_``
            (:func:`baseline_metrics`' second value), (B,) each, the samples in the same order.

    Returns:
        ``<error>_worse_than_ref_pct`` for error in :data:`WORSE`: the percentage of samples whose error is
        larger than the reference's (a tie is not worse).
    """
    out = {}
    for name in WORSE:
        ref = reference[name] if name in reference else reference[f"baseline_{name}"]
        worse = errors[name].double() > ref.double()
        out[f"{name}_worse_than_ref_pct"] = 100.0 * float(worse.double().mean()) if len(worse) else float("nan")
    return out


def predictions_table(data: dict[str, Tensor], tables: dict[str, Tensor], rows: int = 1 << 18):
    """The rows of ``predictions.parquet`` as Arrow record batches (see ``docs/metrics.md`` for the columns).

    Args:
        data: per-sample tensors of a split: ``sample`` (B,), ``config_id`` (B,), ``target``, ``pred``,
            ``baseline``, ``baseline_wrapped`` and, in RG mode, ``ref`` (B, n) joint angles; ``pose`` (B, 10)
            target poses;
            ``pred_pose`` (B, 10) and the errors of :func:`split_errors` for ``pred`` and, prefixed
            ``baseline_``, for ``baseline_wrapped`` (the pose of a constant is that of its angles on the circle).
        tables: per-configuration D-H rows, see :func:`forward_poses`.
        rows: rows per record batch.
    """
    n = data["target"].shape[1]
    conf_row = config_rows(data["config_id"], tables)
    reach = tables["length"].double().sum(1).index_select(0, conf_row)
    for start in range(0, len(data["sample"]), rows):
        cut = slice(start, start + rows)
        cols: dict[str, Any] = {"sample": data["sample"][cut].numpy().astype(np.int64),
                                "config_id": data["config_id"][cut].numpy().astype(np.int32),
                                "reach_m": reach[cut]}
        dh = {k: tables[k].index_select(0, conf_row[cut]).numpy() for k in DH_FIELDS}
        for i in range(n):
            cols[f"theta_true_{i + 1}"] = data["target"][cut, i]
            cols[f"theta_pred_{i + 1}"] = data["pred"][cut, i]
            if "ref" in data:
                cols[f"theta_ref_{i + 1}"] = data["ref"][cut, i]
            cols[f"theta_baseline_{i + 1}"] = data["baseline"][cut, i]
            cols[f"theta_baseline_wrapped_{i + 1}"] = data["baseline_wrapped"][cut, i]
            for k in DH_FIELDS:
                cols[f"{k}_{i + 1}"] = dh[k][:, i]
        for k, name in enumerate(_POSE6):
            cols[name] = data["pose"][cut, k]
        for k, name in enumerate(_POSE6):
            cols[f"{name}_pred"] = data["pred_pose"][cut, k]
        for name in ERRORS:
            cols[name] = data[name][cut]
        for name in ERRORS:
            cols[f"baseline_{name}"] = data[f"baseline_{name}"][cut]
        arrays = {k: np.ascontiguousarray(v.double().numpy() if torch.is_tensor(v) else v) for k, v in cols.items()}
        yield pa.record_batch({k: pa.array(v) for k, v in arrays.items()})
