"""The paper's analysis of the 5 % worst samples of a run (``python -m graphmatic_pl analyze RUN_FOLDER``).

From an evaluation's ``predictions.parquet`` (written by ``test`` or ``predict`` into
``<fit>/eval/<command>-<split>/``) it draws, as the paper's Section V-C does:

* ``worst_position_hist.png`` / ``worst_orientation_hist.png``: histograms of the position errors of the
  5 % samples with the largest position error, and of the orientation errors (the paper's Euler measure,
  with the geodesic angle of the same samples beside it) of the 5 % with the largest orientation error;
* ``worst_positions.png``: the target positions of those samples, in 3-D and projected on the x-z plane;
  all of them by default (the paper drew every 100th "to avoid visual clutter", which leaves 20 points of a
  1,000-sample worst share and hides the structure its figures show; ``--every 100`` draws the paper's);
* for 3 DOF, ``worst_orientation_theta23.png``: theta_2 against theta_3 (targets, degrees) of the 5 % worst
  orientation errors, with the lines theta_2 + theta_3 = n pi, where the paper found them;
* ``euler_vs_geodesic.png``: the Euler and the geodesic error of every sample against theta_2 + theta_3
  (distance to the nearest n pi) and against the target pitch.

The folder given holds the ``predictions.parquet`` (``analyze FOLDER`` also takes a fit's folder with one
evaluation that has predictions: :func:`graphmatic_pl.run_folder.predictions_folder`). The PNG files, the same
figures as TensorBoard events (tag ``analysis/...``) and the figures' numbers (``analysis.json``) go into
``analysis/`` of the folder whose ``predictions.parquet`` was read: never among a fit's own files
(:mod:`graphmatic_pl.run_folder`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.metrics.report import PREDICTIONS

__all__ = ["analyze", "worst", "ANALYSIS"]

#: The subfolder of the analysed folder that the figures go into (one of ``graphmatic_pl.run_folder.DERIVED``).
ANALYSIS = "analysis"


def worst(values: np.ndarray, share: float = 0.05) -> np.ndarray:
    """Indices of the ``share`` largest values (at least one), largest first."""
    count = max(1, int(round(share * len(values))))
    return np.argsort(values, kind="stable")[::-1][:count]


def _distance_to_n_pi_deg(angle_deg: np.ndarray) -> np.ndarray:
    """Distance of angles (deg) to the nearest multiple of 180 deg."""
    r = np.mod(angle_deg, 180.0)
    return np.minimum(r, 180.0 - r)


def _read(folder: Path):
    import pandas as pd

    path = folder / PREDICTIONS
    if not folder.is_dir():
        raise UserInputError(f"analyze: '{folder}' is not a folder; expected an evaluation's folder with {PREDICTIONS}")
    if not path.is_file():
        raise UserInputError(f"analyze: '{folder}' has no {PREDICTIONS}; run 'test' (or 'predict') first, which "
                             "writes it to <fit>/eval/<command>-<split>/")
    try:
        frame = pd.read_parquet(path)
    except Exception as err:  # pyarrow raises several kinds for a damaged file
        raise UserInputError(f"analyze: '{path}' is not a readable Parquet file ({type(err).__name__})") from None
    needed = {"x", "y", "z", "pitch", "pos_err_cm", "orn_err_deg", "geo_err_deg", "theta_true_1"}
    if not needed <= set(frame.columns) or len(frame) == 0:
        raise UserInputError(f"analyze: '{path}' is not a predictions file of graphmatic_pl (expected the columns "
                             f"{', '.join(sorted(needed))} and at least one row)")
    bad = int((~np.isfinite(frame[["pos_err_cm", "orn_err_deg", "geo_err_deg"]].to_numpy())).any(axis=1).sum())
    if bad:
        raise UserInputError(f"analyze: '{path}' has {bad} samples with non-finite errors (a diverged model?); "
                             "expected finite predictions")
    return frame


def analyze(folder: Path, every: int = 1, share: float = 0.05, tensorboard: bool = True) -> dict[str, Any]:
    """Draw the figures of the module docstring for the ``predictions.parquet`` in ``folder``, into its
    ``analysis/``; returns their numbers, with ``folder``, where they were written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frame = _read(Path(folder))
    folder = Path(folder) / ANALYSIS
    dof = sum(1 for c in frame.columns if c.startswith("theta_true_"))
    pos, orn, geo = (frame[c].to_numpy() for c in ("pos_err_cm", "orn_err_deg", "geo_err_deg"))
    worst_pos, worst_orn = worst(pos, share), worst(orn, share)
    figures: dict[str, Any] = {}
    summary: dict[str, Any] = {"samples": len(frame), "dof": dof, "share": share, "every": every}

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.hist(pos[worst_pos], bins=40, color="#4c72b0")
    ax.set_xlabel("position error (cm)")
    ax.set_ylabel("samples")
    ax.set_title(f"{100 * share:g} % largest position errors ({len(worst_pos):,} samples)")
    figures["worst_position_hist"] = fig
    summary["worst_position"] = {"threshold_cm": float(pos[worst_pos].min()), "mean_cm": float(pos[worst_pos].mean())}

    fig, ax = plt.subplots(figsize=(5, 3.5))
    bins = np.linspace(0, 180, 46)
    ax.hist(orn[worst_orn], bins=bins, color="#4c72b0", label="Euler (paper)")
    ax.hist(geo[worst_orn], bins=bins, color="#dd8452", alpha=0.6, label="geodesic, same samples")
    ax.set_xlabel("orientation error (deg)")
    ax.set_ylabel("samples")
    ax.legend()
    ax.set_title(f"{100 * share:g} % largest orientation errors ({len(worst_orn):,} samples)")
    figures["worst_orientation_hist"] = fig
    summary["worst_orientation"] = {"threshold_deg": float(orn[worst_orn].min()),
                                    "euler_mean_deg": float(orn[worst_orn].mean()),
                                    "geodesic_mean_deg": float(geo[worst_orn].mean()),
                                    "median_abs_pitch_deg": float(np.median(np.degrees(np.abs(
                                        frame["pitch"].to_numpy()[worst_orn]))))}

    fig = plt.figure(figsize=(10, 4.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    for index, label, color in ((worst_pos, "largest position errors", "#c44e52"),
                                (worst_orn, "largest orientation errors", "#4c72b0")):
        picked = np.sort(index)[::every]
        xyz = frame[["x", "y", "z"]].to_numpy()[picked] * 100
        size, alpha = (4, 1.0) if len(picked) <= 2000 else (1, 0.3)  # thousands of points: small and translucent
        ax3.scatter(xyz[:, 0], xyz[:, 1], xyz[:, 2], s=size, alpha=alpha, color=color, label=label, linewidths=0)
        ax2.scatter(xyz[:, 0], xyz[:, 2], s=size, alpha=alpha, color=color, label=label, linewidths=0)
        summary.setdefault("worst_positions_plotted", {})[label] = int(len(picked))
    ax3.set_xlabel("x (cm)")
    ax3.set_ylabel("y (cm)")
    ax3.set_zlabel("z (cm)")
    ax2.set_xlabel("x (cm)")
    ax2.set_ylabel("z (cm)")
    ax2.legend(fontsize=7)
    shown = "all" if every == 1 else f"every {every}th"
    fig.suptitle(f"target positions of the {100 * share:g} % worst samples ({shown})")
    figures["worst_positions"] = fig

    theta = np.degrees(np.stack([frame[f"theta_true_{i}"].to_numpy() for i in range(1, dof + 1)], axis=1))
    if dof == 3:
        fig, ax = plt.subplots(figsize=(5, 4.5))
        ax.scatter(theta[worst_orn, 1], theta[worst_orn, 2], s=3, color="#4c72b0")
        for k in range(-1, 5):
            line = np.linspace(0, 360, 2)
            ax.plot(line, 180.0 * k - line, color="#999999", lw=0.8)
        ax.set_xlim(0, 360)
        ax.set_ylim(0, 360)
        ax.set_xlabel("theta_2 (deg)")
        ax.set_ylabel("theta_3 (deg)")
        ax.set_title(f"{100 * share:g} % largest orientation errors\n(grey: theta_2 + theta_3 = n 180 deg)",
                     fontsize=10)
        figures["worst_orientation_theta23"] = fig
        near = _distance_to_n_pi_deg(theta[:, 1] + theta[:, 2])
        summary["theta23"] = {"median_distance_to_n_pi_deg_worst": float(np.median(near[worst_orn])),
                              "median_distance_to_n_pi_deg_all": float(np.median(near))}

    if dof >= 3:
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
        x_axis = (_distance_to_n_pi_deg(theta[:, 1] + theta[:, 2]) if dof == 3
                  else np.degrees(np.abs(frame["pitch"].to_numpy())))
        axes[0].scatter(x_axis, orn, s=1, alpha=0.3, color="#4c72b0", label="Euler (paper)")
        axes[0].scatter(x_axis, geo, s=1, alpha=0.3, color="#dd8452", label="geodesic")
        axes[0].set_xlabel("distance of theta_2 + theta_3 to n 180 (deg)" if dof == 3 else "|pitch| (deg)")
        axes[0].set_ylabel("orientation error (deg)")
        axes[0].legend(markerscale=8)
        pitch = np.degrees(np.abs(frame["pitch"].to_numpy()))
        axes[1].scatter(pitch, orn, s=1, alpha=0.3, color="#4c72b0")
        axes[1].scatter(pitch, geo, s=1, alpha=0.3, color="#dd8452")
        axes[1].set_xlabel("|target pitch| (deg)")
        fig.suptitle("the same predictions, two orientation errors")
        figures["euler_vs_geodesic"] = fig
        high = orn > 60
        summary["euler_over_60"] = {"samples": int(high.sum()),
                                    "max_geodesic_deg": float(geo[high].max()) if high.any() else None,
                                    "min_abs_pitch_deg": float(pitch[high].min()) if high.any() else None}

    folder.mkdir(exist_ok=True)
    for name, fig in figures.items():
        fig.tight_layout()
        fig.savefig(folder / f"{name}.png", dpi=120)
    if tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(log_dir=str(folder), filename_suffix=".analysis")
        for name, fig in figures.items():
            writer.add_figure(f"analysis/{name}", fig)
        writer.close()
    for fig in figures.values():
        plt.close(fig)
    summary["figures"] = sorted(f"{name}.png" for name in figures)
    from graphmatic_pl.data.storage import write_json

    write_json(summary, folder / "analysis.json")
    return {**summary, "folder": str(folder)}
