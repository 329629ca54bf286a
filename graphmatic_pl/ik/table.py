"""IK on tables of targets: the columns ``solve`` reads and writes, checked before any work is done.

An input row holds one target on one arm:

* the arm's D-H values ``a_i, d_i, alpha_i, theta_off_i`` for i = 1..n, as the dataset files store them
  (metres, radians; standard D-H, :mod:`graphmatic_pl.kinematics.dh`);
* the target pose in the arm's base frame: ``x, y, z`` (metres) and ``roll, pitch, yaw`` (radians,
  ``R = Rz(yaw) Ry(pitch) Rx(roll)``) or ``qw, qx, qy, qz``; with both, as in the dataset files, the
  model gets both and the refinement aims at the quaternion. ``frame="chain"`` (the dataset files' frames): the
  pose of D-H frame n in D-H frame 0; ``frame="robot"``: the pose of the family's tool in the robot's base frame
  (a URDF's tip link in its base link, for a family made by ``family from-urdf``), which is
  ``base T_chain tool``; the two are the same for a family without ``base`` and ``tool``;
* for an RG model, ``theta_ref_1 .. theta_ref_n`` (radians).

Other columns are carried over. The output adds ``theta_1 .. theta_n`` (radians, a prismatic joint's metres,
within the family's joint limits), ``pos_err_mm``, ``rot_err_rad`` (geodesic), ``converged`` and ``iterations``,
and where the family keeps the robot's joint names (one made from a URDF) the same angles under those names too
(``shoulder_pan_joint``, ...); an input column of one of these names (a dataset file's true ``theta_i``) is kept as
``<name>_input``.

With ``solutions=K`` (every solution of each target, :mod:`graphmatic_pl.ik.solutions`) the output is long: one
row per distinct converged solution, with ``target`` (the input row's index), ``solution`` (0, 1, ... in the
solver's order: by distance to ``near_1 .. near_n`` where those columns are read, else by error), ``theta_1 ..
theta_n``, ``pos_err_mm``, ``rot_err_rad`` and ``converged``, beside the input row's columns; a target without a
solution has one row, its closest attempt, with ``converged`` false.

:func:`check_collisions` (``solve --check-collision``) adds ``collision``: ``free``, ``ground`` (a link below the
ground) or ``self`` (two links in contact), by the family's collision model (:mod:`graphmatic_pl.data.collision`:
the robot's own shapes where the family has them), or drops the rows that collide.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyarrow as pa
import torch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.ik.solver import DEFAULT_ITERATIONS, LearnedIK, robot_tolerances, solve
from graphmatic_pl.kinematics.family import DH_FIELDS, Family
from graphmatic_pl.kinematics.jacobian import dh_pose
from graphmatic_pl.kinematics.pose import pose_from_matrix, quat_to_matrix, rpy_to_matrix

__all__ = ["input_columns", "output_columns", "solutions_columns", "check_table", "solve_table", "table_dof",
           "table_method", "check_collisions", "INPUT_SUFFIX", "FRAMES", "COLLISION_OUTCOMES"]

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


def solutions_columns(dof: int) -> list[str]:
    """The columns ``solve --solutions`` adds (its output is long: one row per solution)."""
    return ["target", "solution", *(f"theta_{i}" for i in range(1, dof + 1)), "pos_err_mm", "rot_err_rad",
            "converged"]


def near_columns(dof: int) -> list[str]:
    """The columns of the joints each target's solutions are ordered by (``solve --near-columns``)."""
    return [f"near_{i}" for i in range(1, dof + 1)]


def check_table(table: pa.Table, dof: int, mode: str, family: str, source: str, near: bool = False) -> list[str]:
    """Refuse a table that cannot be solved, naming what is wrong; returns the pose columns to read.

    Raises:
        UserInputError: a missing column, D-H values of an arm with another number of joints, a column that
            is not numeric, or a value that is not finite.
    """
    names = set(table.column_names)
    needed = input_columns(dof, mode)
    joints = table_dof(table)
    if joints != dof:
        raise UserInputError(f"{source}: D-H columns of {joints} joints (a_1 .. a_{joints}); the family "
                             f"'{family}' has {dof} (a_1 .. a_{dof}, d_i, alpha_i, theta_off_i)")
    has_quaternion, has_rpy = set(_QUATERNION) <= names, set(_RPY) <= names
    if not (has_quaternion or has_rpy):
        raise UserInputError(f"{source}: no orientation: expected the columns roll, pitch, yaw or qw, qx, qy, qz")
    pose = [*_POSITION, *(_RPY if has_rpy else ()), *(_QUATERNION if has_quaternion else ())]
    required = [*needed["dh"], *pose, *needed.get("theta_ref", []), *(near_columns(dof) if near else ())]
    missing = [c for c in required if c not in names]
    if missing:
        what = " (an RG model needs the reference angles theta_ref_i)" if any("theta_ref" in c for c in missing) else ""
        if any(c.startswith("near_") for c in missing):
            what = " (--near-columns orders each target's solutions by its current joints near_i, radians)"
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


FRAMES = ("chain", "robot")


def _chain_targets(family, poses: torch.Tensor, names: list[str]) -> torch.Tensor:
    """Robot-frame targets (columns ``names``) as chain-frame ones in the same columns: ``base^-1 T tool^-1``."""
    base = torch.from_numpy(np.linalg.inv(family.base_matrix())).to(poses)
    tool = torch.from_numpy(np.linalg.inv(family.tool_matrix())).to(poses)
    column = {n: poses[:, k] for k, n in enumerate(names)}
    if set(_QUATERNION) <= set(names):
        rotation = quat_to_matrix(torch.stack([column[n] for n in _QUATERNION], dim=1))
    else:
        rotation = rpy_to_matrix(torch.stack([column[n] for n in _RPY], dim=1))
    target = torch.eye(4, dtype=poses.dtype, device=poses.device).repeat(len(poses), 1, 1)
    target[:, :3, :3], target[:, :3, 3] = rotation, torch.stack([column[n] for n in _POSITION], dim=1)
    chain = base @ target @ tool
    stored = pose_from_matrix(chain)  # x, y, z, roll, pitch, yaw, qw, qx, qy, qz
    order = [*_POSITION, *_RPY, *_QUATERNION]
    return torch.stack([stored[:, order.index(n)] for n in names], dim=1)


def _robot_errors(family, theta: torch.Tensor, dh: dict, poses: torch.Tensor, names: list[str]):
    """Position and geodesic errors of the tool in the robot frame against robot-frame targets."""
    position, rotation = dh_pose(theta.to(poses), *(dh[k].to(poses) for k in DH_FIELDS),
                                 prismatic=dh.get("prismatic"))
    chain = torch.eye(4, dtype=poses.dtype, device=poses.device).repeat(len(poses), 1, 1)
    chain[:, :3, :3], chain[:, :3, 3] = rotation, position
    tool = torch.from_numpy(family.base_matrix()).to(poses) @ chain @ torch.from_numpy(family.tool_matrix()).to(poses)
    column = {n: poses[:, k] for k, n in enumerate(names)}
    target_position = torch.stack([column[n] for n in _POSITION], dim=1)
    target = (quat_to_matrix(torch.stack([column[n] for n in _QUATERNION], dim=1)) if set(_QUATERNION) <= set(names)
              else rpy_to_matrix(torch.stack([column[n] for n in _RPY], dim=1)))
    pos_err = (tool[:, :3, 3] - target_position).norm(dim=1)
    cos = (((tool[:, :3, :3] * target).sum((1, 2)) - 1) / 2).clamp(-1.0, 1.0)
    return pos_err, torch.arccos(cos)


def table_dof(table: pa.Table) -> int:
    """The joints of a table's arms: how many ``a_1, a_2, ...`` (or ``alpha_i``) columns it has."""
    names, joints = set(table.column_names), 0
    while f"a_{joints + 1}" in names or f"alpha_{joints + 1}" in names:
        joints += 1
    return joints


def table_method(method: str, table: pa.Table, dof: int, source: str = "input",
                 family: Family | None = None) -> tuple[str, str]:
    """The method a table is solved by and why: ``method`` itself, or for ``"auto"`` ``"analytic"`` where EAIK
    decomposes every arm of the table, else ``"learned"``.

    Raises:
        UserInputError: an unknown method, or ``"analytic"`` on arms EAIK cannot solve (the reason, one line).
    """
    from graphmatic_pl.ik import analytic
    from graphmatic_pl.ik.solver import METHODS

    if method not in METHODS:
        raise UserInputError(f"method '{method}': expected one of {', '.join(METHODS)}")
    if method == "learned":
        return method, "asked for"
    joints = table_dof(table)
    if joints != dof:
        raise UserInputError(f"{source}: D-H columns of {joints} joints (a_1 .. a_{joints}); the family has {dof}")
    names = set(table.column_names)
    needed = [f"{k}_{i}" for i in range(1, dof + 1) for k in DH_FIELDS]
    if dof == 0 or any(n not in names for n in needed):
        reason = f"{source} has no complete D-H columns a_i, d_i, alpha_i, theta_off_i"
    else:
        values = _matrix(table, needed).reshape(-1, dof, len(DH_FIELDS))
        rows = {k: values[:, :, j] for j, k in enumerate(DH_FIELDS)}
        # the joint types are the family's, not the table's
        reason = analytic.why_not(rows, None if family is None else family.prismatic) if table.num_rows else None
    if method == "analytic":
        if reason is not None:
            raise UserInputError(f"method 'analytic': {source}: {reason}")
        return method, "asked for"
    return ("analytic", "EAIK decomposes every arm of the table") if reason is None else ("learned", reason)


def solve_table(model: LearnedIK | None, table: pa.Table, *, iterations: int = DEFAULT_ITERATIONS,
                pos_tol: float = 1e-3, rot_tol: float = 1e-2, restarts: int = 0, batch_size: int = 10_000,
                source: str = "input", progress: Callable[[int], None] | None = None, frame: str = "chain",
                solutions: int | None = None, near: bool = False, method: str = "learned",
                family: Family | None = None, draws: int | None = None) -> pa.Table:
    """Solve every row of a table of targets (the layout of the module docstring).

    Args:
        model: the learned solver (``None`` for ``method="analytic"``).
        table: the targets.
        iterations, pos_tol, rot_tol, restarts: as :func:`graphmatic_pl.solve` (the random starts are seeded by the
            batch's first row, so a table gives the same result whatever else runs).
        batch_size: rows solved at once.
        source: the table's name in error messages.
        progress: called with the number of rows after each batch.
        frame: ``"chain"`` or ``"robot"``, the frames of the targets (module docstring). With ``"robot"`` the
            targets are solved as chain-frame ones (the same joint angles reach both) to tolerances tight enough
            for the tool's, and the errors and ``converged`` are the tool's, in the robot frame.
        solutions: K: every distinct solution from K learned candidates per target, the long output of the
            module docstring (default: ``None``: one row per target).
        near: read each target's current joints from its ``near_i`` columns: every answer's multi-turn joints in
            the turn nearest them, and with ``solutions`` or ``analytic`` each target's solutions ordered by joint
            distance to them.
        method: ``"learned"`` (default), ``"analytic"`` (EAIK's exact sets: the long output, every solution) or
            ``"auto"`` (:func:`table_method`).
        family: the arms' family where there is no model (its joint limits, base and tool; default: the model's;
            without either, a full periodic turn per joint and no base or tool).
        draws: with ``solutions``, the candidates drawn per target, of which the K most spread are refined (as
            :func:`graphmatic_pl.solve`'s ``draws``).

    Returns:
        The input columns (renamed ``<name>_input`` where the output has the name) and the output columns.
    """
    if batch_size < 1:
        raise UserInputError(f"batch size {batch_size}: expected >= 1")
    if solutions is not None and (isinstance(solutions, bool) or not isinstance(solutions, int) or solutions < 1):
        raise UserInputError(f"solutions {solutions}: expected a number of candidates per target >= 1")
    family = model.family if family is None and model is not None else family
    dof = model.dof if model is not None else (family.dof if family is not None else table_dof(table))
    method, _ = table_method(method, table, dof, source, family)
    if method == "learned" and model is None:
        raise UserInputError("method 'learned' needs a checkpoint (--ckpt_path)")
    every_solution = solutions is not None or method == "analytic"
    if frame not in FRAMES:
        raise UserInputError(f"frame '{frame}': expected one of {', '.join(FRAMES)}")
    robot = frame == "robot" and family is not None and (family.base is not None or family.tool is not None)
    chain_pos_tol, chain_rot_tol = pos_tol, rot_tol
    if robot:
        chain_pos_tol, chain_rot_tol = robot_tolerances(family, pos_tol, rot_tol)
    mode = model.mode if model is not None and method == "learned" else "de"
    # x, y, z and roll, pitch, yaw and / or qw, qx, qy, qz: the (B, 6), (B, 7) or stored (B, 10) layout
    pose_names = check_table(table, dof, mode, family.name if family is not None else "of the table", source,
                             near=near)
    columns = input_columns(dof, mode)
    added = output_columns(dof) if not every_solution else solutions_columns(dof)
    # A family with the robot's joint names (from a URDF): its angles under those names too, beside theta_i.
    names = family.joint_names if family is not None else None
    if names:
        added = [*added, *(n for n in names if n not in added)]
    results: dict[str, list[np.ndarray]] = {name: [] for name in added}
    device = model.device if model is not None else torch.device("cpu")
    for start in range(0, table.num_rows, batch_size):
        chunk = table.slice(start, batch_size)
        dh_values = _matrix(chunk, columns["dh"]).reshape(-1, dof, len(DH_FIELDS))
        dh = {k: dh_values[:, :, j].to(device) for j, k in enumerate(DH_FIELDS)}
        if family is not None and family.prismatic is not None:  # the family's sliding joints
            dh["prismatic"] = torch.as_tensor(family.prismatic, device=device)
        poses = _matrix(chunk, pose_names).to(device)
        targets = _chain_targets(family, poses, pose_names) if robot else poses
        reference = _matrix(chunk, columns["theta_ref"]).to(device) if mode == "rg" else None
        current = _matrix(chunk, near_columns(dof)).to(device) if near else None
        if every_solution:
            every = solve(model, targets, dh, reference=reference, iterations=iterations, pos_tol=chain_pos_tol,
                          rot_tol=chain_rot_tol, restarts=restarts, seed=start, solutions=solutions, near=current,
                          method=method, family=family, draws=draws)
            _long_rows(results, every, start, dof, family if robot else None, dh, poses, pose_names, pos_tol,
                       rot_tol)
            if progress is not None:
                progress(chunk.num_rows)
            continue
        solution = solve(model, targets, dh, reference=reference, iterations=iterations, pos_tol=chain_pos_tol,
                         rot_tol=chain_rot_tol, restarts=restarts, seed=start, near=current)
        pos_err, rot_err, converged = solution.pos_err, solution.rot_err, solution.converged
        if robot:
            pos_err, rot_err = _robot_errors(family, solution.theta, dh, poses, pose_names)
            converged = (pos_err <= pos_tol) & (rot_err <= rot_tol)
        theta = solution.theta.cpu().numpy()
        for i in range(dof):
            results[f"theta_{i + 1}"].append(theta[:, i])
        results["pos_err_mm"].append(pos_err.cpu().numpy() * 1000.0)
        results["rot_err_rad"].append(rot_err.cpu().numpy())
        results["converged"].append(converged.cpu().numpy())
        results["iterations"].append(solution.iterations.cpu().numpy().astype(np.int32))
        if progress is not None:
            progress(chunk.num_rows)
    for i, name in enumerate(names or ()):
        if name not in (f"theta_{k}" for k in range(1, dof + 1)):
            results[name] = results[f"theta_{i + 1}"]
    carried = table.rename_columns([f"{n}{INPUT_SUFFIX}" if n in added else n for n in table.column_names])
    if every_solution:
        index = np.concatenate(results["target"]) if results["target"] else np.empty(0, dtype=np.int64)
        carried = carried.take(pa.array(index))
    types = {"converged": np.bool_, "iterations": np.int32, "target": np.int64, "solution": np.int32}
    for name in added:
        values = np.concatenate(results[name]) if results[name] else np.empty(0, dtype=types.get(name, np.float64))
        carried = carried.append_column(name, pa.array(values))
    return carried


#: The values of the ``collision`` column, by :mod:`graphmatic_pl.data.collision`'s outcome codes.
COLLISION_OUTCOMES = ("free", "ground", "self")


def check_collisions(out: pa.Table, family: Family, dof: int, drop: bool = False) -> tuple[pa.Table, np.ndarray]:
    """Check every row of ``solve``'s output for collisions, by the family's collision model.

    Args:
        out: :func:`solve_table`'s output (one row per target or per solution): its ``theta_i`` and the arm's D-H
            columns.
        family: the arms' family: its own shapes or its links' capsules, and its base (the ground).
        dof: the number of joints.
        drop: drop the rows that collide instead of flagging them.

    Returns:
        ``(table, outcome)``: the table with the column ``collision`` (:data:`COLLISION_OUTCOMES`; without the
        colliding rows where ``drop``), and the (rows,) outcome codes of the rows checked (0 free, 1 ground, 2 self).

    Raises:
        UserInputError: a family with its own shapes, and a row of another arm (the shapes fit its robot alone).
    """
    from graphmatic_pl.data.collision import LinkGeometry, make_checker
    from graphmatic_pl.kinematics.family import DHTable

    theta = np.stack([out.column(f"theta_{i}").to_numpy() for i in range(1, dof + 1)], 1) if out.num_rows else \
        np.empty((0, dof))
    dh = np.stack([out.column(f"{k}_{i}").to_numpy() for i in range(1, dof + 1) for k in DH_FIELDS], 1) \
        if out.num_rows else np.empty((0, dof * len(DH_FIELDS)))
    outcome = np.zeros(out.num_rows, dtype=np.uint8)
    # one geometry per arm (its pairs always in collision found once): the rows of one configuration together
    arms, which = np.unique(dh, axis=0, return_inverse=True)
    own = None
    if family.shapes:  # the robot's own shapes fit the robot alone: every row must be its arm
        nominal = family.nominal_table()
        own = np.stack([getattr(nominal, name) for name in DH_FIELDS], 1).reshape(-1)
    for k, row in enumerate(arms):
        rows = np.flatnonzero(which.reshape(-1) == k)
        if own is not None and not np.abs(row - own).max() <= 1e-9:
            raise UserInputError(f"--check-collision: row {int(rows[0])}'s D-H columns are not the arm of family "
                                 f"'{family.name}', whose own collision shapes fit that robot alone; expected its "
                                 "rows (within 1e-9), or a family of capsules around the D-H segments")
        values = row.reshape(dof, len(DH_FIELDS))
        table = DHTable(**{name: values[:, j] for j, name in enumerate(DH_FIELDS)}, prismatic=family.prismatic)
        outcome[rows] = make_checker(LinkGeometry.for_family(family, table)).check(theta[rows])
    if drop:
        return out.filter(pa.array(outcome == 0)), outcome
    labels = np.array(COLLISION_OUTCOMES, dtype=object)[outcome]
    return out.append_column("collision", pa.array(labels.tolist(), type=pa.string())), outcome


def _long_rows(results: dict[str, list[np.ndarray]], every, start: int, dof: int, family, dh: dict,
               poses: torch.Tensor, pose_names: list[str], pos_tol: float, rot_tol: float) -> None:
    """Append one row per distinct solution of ``every`` (a :class:`~graphmatic_pl.ik.solutions.MultiSolution` of
    the chunk starting at input row ``start``), and one closest attempt per target without any; with a robot
    ``family``, the errors and ``converged`` are the tool's in the robot frame."""
    size, count, _ = every.theta.shape
    rows = torch.maximum(every.count, torch.ones_like(every.count))  # a target without a solution: its closest
    target = torch.arange(size, device=rows.device).repeat_interleave(rows)
    solution = torch.cat([torch.arange(int(k), device=rows.device) for k in rows]) if size else rows[:0]
    theta = every.theta[target, solution]
    pos_err, rot_err, converged = every.pos_err[target, solution], every.rot_err[target, solution], \
        every.converged[target, solution] & every.distinct[target, solution]
    if family is not None:
        rows_dh = {k: v[target] if v.dim() == 2 else v for k, v in dh.items()}  # "prismatic" (n,) kept whole
        pos_err, rot_err = _robot_errors(family, theta, rows_dh, poses[target], pose_names)
        converged = converged & (pos_err <= pos_tol) & (rot_err <= rot_tol)
    results["target"].append((target + start).cpu().numpy().astype(np.int64))
    results["solution"].append(solution.cpu().numpy().astype(np.int32))
    values = theta.cpu().numpy()
    for i in range(dof):
        results[f"theta_{i + 1}"].append(values[:, i])
    results["pos_err_mm"].append(pos_err.cpu().numpy() * 1000.0)
    results["rot_err_rad"].append(rot_err.cpu().numpy())
    results["converged"].append(converged.cpu().numpy())
