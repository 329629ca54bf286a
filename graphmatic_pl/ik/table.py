"""IK on tables of targets: the columns ``solve`` reads and writes, checked before any work is done.

An input row holds one target on one arm:

* the arm's D-H values ``a_i, d_i, alpha_i, theta_off_i`` for i = 1..n, as the dataset files store them
  (metres, radians; standard D-H, :mod:`graphmatic_pl.kinematics.dh`);
* the target pose in the arm's base frame: ``x, y, z`` (metres) and ``roll, pitch, yaw`` (radians,
  ``R = Rz(yaw) Ry(pitch) Rx(roll)``) or ``qw, qx, qy, qz``; with both, as in the dataset files, the
  model gets both and the refinement aims at the quaternion;
* for an RG model, ``theta_ref_1 .. theta_ref_n`` (radians).

Other columns are carried over. The output adds ``theta_1 .. theta_n`` (radians, within the family's
joint limits), ``pos_err_mm``, ``rot_err_rad`` (geodesic), ``converged`` and ``iterations``; an input
column of one of these names (a dataset file's true ``theta_i``) is kept as ``<name>_input``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyarrow as pa
import torch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.ik.solver import DEFAULT_REFINE, LearnedIK, solve
from graphmatic_pl.kinematics.family import DH_FIELDS

__all__ = ["input_columns", "output_columns", "check_table", "solve_table", "INPUT_SUFFIX"]

#: Added to an input column's name where the output has a column of that name.
INPUT_SUFFIX = "_input"
_POSITION = ("x", "y", "z")
_RPY = ("roll", "pitch", "yaw")
_QUATERNION = ("qw", "qx", "qy", "qz")


def input_columns(dof: int, mode: str) -> dict[str, list[str]]:
    """The columns an input table needs, by role: ``dh``, ``position``, ``rpy``, ``quaternion`` (one of the two
    orientations suffices) and, in RG mode, ``theta_ref``."""
    columns = {"dh": [f"{k}_{i}" for i in range(1, dof + 1) for k in DH_FIELDS], "position": list(_POSITION),
               "rpy": list(_RPY), "quaternion": list(_QUATERNION)}
    if mode == "rg":
        columns["theta_ref"] = [f"theta_ref_{i}" for i in range(1, dof + 1)]
    return columns


def output_columns(dof: int) -> list[str]:
    """The columns ``solve`` adds."""
    return [*(f"theta_{i}" for i in range(1, dof + 1)), "pos_err_mm", "rot_err_rad", "converged", "iterations"]


def check_table(table: pa.Table, dof: int, mode: str, family: str, source: str) -> list[str]:
    """Refuse a table that cannot be solved, naming what is wrong; returns the pose columns to read.

    Raises:
        UserInputError: a missing column, D-H values of an arm with another number of joints, a column that
            is not numeric, or a value that is not finite.
    """
    names = set(table.column_names)
    needed = input_columns(dof, mode)
    joints = 0
    while f"a_{joints + 1}" in names or f"alpha_{joints + 1}" in names:
        joints += 1
    if joints != dof:
        raise UserInputError(f"{source}: D-H columns of {joints} joints (a_1 .. a_{joints}); the model's family "
                             f"'{family}' has {dof} (a_1 .. a_{dof}, d_i, alpha_i, theta_off_i)")
    has_quaternion, has_rpy = set(_QUATERNION) <= names, set(_RPY) <= names
    if not (has_quaternion or has_rpy):
        raise UserInputError(f"{source}: no orientation: expected the columns roll, pitch, yaw or qw, qx, qy, qz")
    pose = [*_POSITION, *(_RPY if has_rpy else ()), *(_QUATERNION if has_quaternion else ())]
    required = [*needed["dh"], *pose, *needed.get("theta_ref", [])]
    missing = [c for c in required if c not in names]
    if missing:
        what = " (an RG model needs the reference angles theta_ref_i)" if any("theta_ref" in c for c in missing) else ""
        raise UserInputError(f"{source}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}{what}")
    for name in required:
        column = table.column(name)
        if not (pa.types.is_floating(column.type) or pa.types.is_integer(column.type)):
            raise UserInputError(f"{source}: column {name} is {column.type}, expected numbers")
        values = column.to_numpy(zero_copy_only=False)
        bad = ~np.isfinite(values.astype(np.float64))
        if bad.any():
            raise UserInputError(f"{source}: column {name} has a value that is not a finite number (row "
                                 f"{int(np.argmax(bad))})")
    return pose


def _matrix(table: pa.Table, names: list[str]) -> torch.Tensor:
    return torch.from_numpy(np.stack([table.column(n).to_numpy(zero_copy_only=False).astype(np.float64)
                                      for n in names], axis=1))


def solve_table(model: LearnedIK, table: pa.Table, *, refine: int = DEFAULT_REFINE, pos_tol: float = 1e-3,
                rot_tol: float = 1e-2, restarts: int = 0, batch_size: int = 10_000, source: str = "input",
                progress: Callable[[int], None] | None = None) -> pa.Table:
    """Solve every row of a table of targets (the layout of the module docstring).

    Args:
        model: the learned solver.
        table: the targets.
        refine, pos_tol, rot_tol, restarts: as :func:`graphmatic_pl.solve` (the random starts are seeded by the
            batch's first row, so a table gives the same result whatever else runs).
        batch_size: rows solved at once.
        source: the table's name in error messages.
        progress: called with the number of rows after each batch.

    Returns:
        The input columns (renamed ``<name>_input`` where the output has the name) and the output columns.
    """
    if batch_size < 1:
        raise UserInputError(f"batch size {batch_size}: expected >= 1")
    dof, mode = model.dof, model.mode
    # x, y, z and roll, pitch, yaw and / or qw, qx, qy, qz: the (B, 6), (B, 7) or stored (B, 10) layout
    pose_names = check_table(table, dof, mode, model.family.name, source)
    columns = input_columns(dof, mode)
    results: dict[str, list[np.ndarray]] = {name: [] for name in output_columns(dof)}
    device = model.device
    for start in range(0, table.num_rows, batch_size):
        chunk = table.slice(start, batch_size)
        dh_values = _matrix(chunk, columns["dh"]).reshape(-1, dof, len(DH_FIELDS))
        dh = {k: dh_values[:, :, j].to(device) for j, k in enumerate(DH_FIELDS)}
        poses = _matrix(chunk, pose_names).to(device)
        reference = _matrix(chunk, columns["theta_ref"]).to(device) if mode == "rg" else None
        solution = solve(model, poses, dh, reference=reference, refine=refine, pos_tol=pos_tol, rot_tol=rot_tol,
                         restarts=restarts, seed=start)
        theta = solution.theta.cpu().numpy()
        for i in range(dof):
            results[f"theta_{i + 1}"].append(theta[:, i])
        results["pos_err_mm"].append(solution.pos_err.cpu().numpy() * 1000.0)
        results["rot_err_rad"].append(solution.rot_err.cpu().numpy())
        results["converged"].append(solution.converged.cpu().numpy())
        results["iterations"].append(solution.iterations.cpu().numpy().astype(np.int32))
        if progress is not None:
            progress(chunk.num_rows)
    added = output_columns(dof)
    carried = table.rename_columns([f"{n}{INPUT_SUFFIX}" if n in added else n for n in table.column_names])
    types = {"converged": np.bool_, "iterations": np.int32}
    for name in added:
        values = np.concatenate(results[name]) if results[name] else np.empty(0, dtype=types.get(name, np.float64))
        carried = carried.append_column(name, pa.array(values))
    return carried
