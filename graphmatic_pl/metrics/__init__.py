"""Metrics: pose errors between predicted and target end-effector poses, their summaries over a split
(:mod:`~graphmatic_pl.metrics.summaries`), the callback that gathers a split (:class:`PoseMetrics`) and what it
writes (:mod:`~graphmatic_pl.metrics.report`)."""

from graphmatic_pl.metrics.callback import PoseMetrics
from graphmatic_pl.metrics.pose_errors import (
    angle_difference,
    euler_error_deg,
    geodesic_error_deg,
    geodesic_error_deg_from_matrix,
    position_error_cm,
    summarize,
)
from graphmatic_pl.metrics.report import METRICS, PREDICTIONS, format_table
from graphmatic_pl.metrics.summaries import (
    ANGLE_METRICS,
    ERRORS,
    baseline_constants,
    baseline_metrics,
    forward_poses,
    pose_metrics,
    predictions_table,
    reach_m,
    split_errors,
    worse_than_reference,
)

__all__ = [
    "PoseMetrics",
    "pose_metrics",
    "split_errors",
    "forward_poses",
    "reach_m",
    "predictions_table",
    "baseline_constants",
    "baseline_metrics",
    "worse_than_reference",
    "format_table",
    "METRICS",
    "PREDICTIONS",
    "ERRORS",
    "ANGLE_METRICS",
    "angle_difference",
    "euler_error_deg",
    "geodesic_error_deg",
    "geodesic_error_deg_from_matrix",
    "position_error_cm",
    "summarize",
]
