"""Evaluation against ground truth: per-frame pose errors, failure frame, RBOT success, ADD(-S) AUC, reports."""

from cuetrack.eval.metrics import (
    Evaluation,
    PoseErrors,
    auc_percent,
    evaluate,
    evaluate_run,
    failure_frame,
    pose_errors,
    rbot_success,
    refinement_start_poses,
    silhouette_iou,
    start_attribution,
)
from cuetrack.eval.report import markdown_summary, plot_errors, write_report

__all__ = [
    "Evaluation",
    "PoseErrors",
    "auc_percent",
    "evaluate",
    "evaluate_run",
    "failure_frame",
    "markdown_summary",
    "plot_errors",
    "pose_errors",
    "rbot_success",
    "refinement_start_poses",
    "silhouette_iou",
    "start_attribution",
    "write_report",
]
