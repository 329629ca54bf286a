"""A picture of every solution of one target: the arm drawn in 3-D in each distinct configuration (matplotlib).

``python -m graphmatic_pl solve ... --solutions K --plot target.png`` draws the input row ``--plot-target``; the
branches (shoulder left or right, elbow up or down, wrist flipped) are easier to see than to read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import torch

from graphmatic_pl.kinematics.dh import dh_frames
from graphmatic_pl.kinematics.family import DH_FIELDS, DHTable, Family

__all__ = ["plot_solutions", "joint_origins"]


def joint_origins(theta: np.ndarray, table: DHTable, family: Family | None = None) -> np.ndarray:
    """The origins of D-H frames 0..n of configurations ``theta`` (S, n): (S, n + 1, 3) metres, in the chain's base
    frame, or in the robot's (``family.base``) where a family with a base is given."""
    frames = dh_frames(torch.as_tensor(theta, dtype=torch.float64), table).numpy()
    if family is not None and family.base is not None:
        frames = family.base_matrix() @ frames
    return frames[:, :, :3, 3]


def plot_solutions(solutions: pa.Table, targets: pa.Table, dof: int, target: int, path: Path, *,
                   frame: str = "chain", family: Family | None = None) -> None:
    """Draw the arm of input row ``target`` in each of its solutions (the long output of ``solve --solutions``).

    Args:
        solutions: the output table (``target``, ``solution``, ``theta_i``, ``converged``, the input's columns).
        targets: the input table (its D-H values and pose).
        dof: joints.
        target: the input row drawn.
        path: the PNG file written.
        frame: ``"robot"`` draws in the robot's base frame (the family's ``base``), ``"chain"`` in D-H frame 0.
        family: the model's family (for ``frame="robot"``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    index = solutions.column("target").to_numpy()
    rows = solutions.filter(pa.array(index == target))
    theta = np.stack([rows.column(f"theta_{i}").to_numpy() for i in range(1, dof + 1)], axis=1)
    converged = rows.column("converged").to_numpy(zero_copy_only=False)
    row = targets.slice(target, 1)
    values = {k: np.array([row.column(f"{k}_{i}")[0].as_py() for i in range(1, dof + 1)], dtype=np.float64)
              for k in DH_FIELDS}
    slides = family.prismatic if family is not None else None  # the joint types are the family's
    table = DHTable(**values, prismatic=slides)
    points = joint_origins(theta, table, family if frame == "robot" else None)
    goal = np.array([row.column(c)[0].as_py() for c in ("x", "y", "z")])

    figure = plt.figure(figsize=(6.4, 5.6))
    axes = figure.add_subplot(projection="3d")
    colours = plt.get_cmap("tab10")
    for k, (chain, ok) in enumerate(zip(points, converged)):
        if slides is None:
            label = f"solution {k}: " + ", ".join(f"{np.degrees(t):.0f}" for t in theta[k]) + " deg"
        else:  # each value with its unit: a travel in millimetres
            label = f"solution {k}: " + ", ".join(f"{1000 * t:.0f} mm" if slide else f"{np.degrees(t):.0f} deg"
                                                  for t, slide in zip(theta[k], slides))
        axes.plot(*chain.T, marker="o", color=colours(k % 10), lw=2, ms=4,
                  label=label if ok else "closest (not solved)", ls="-" if ok else "--")
    axes.scatter(*goal, marker="*", s=160, color="black", label="target")
    everything = np.concatenate([points.reshape(-1, 3), goal[None]], axis=0)
    centre, half = everything.mean(0), max(np.ptp(everything, axis=0).max() / 2, 1e-3)
    for set_limits, c in zip((axes.set_xlim, axes.set_ylim, axes.set_zlim), centre):
        set_limits(c - half, c + half)
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.set_zlabel("z (m)")
    solved = int(converged.sum())
    axes.set_title(f"target {target}: {solved} distinct solution{'s' if solved != 1 else ''}")
    axes.legend(fontsize=7, loc="upper left")
    figure.tight_layout()
    partial = path.with_name(path.name + ".partial.png")
    figure.savefig(partial, dpi=110)
    plt.close(figure)
    partial.replace(path)
