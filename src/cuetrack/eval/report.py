"""Reports of an :class:`~cuetrack.eval.metrics.Evaluation`: Markdown summary, CSV, plots.

The plot shows error against frame like the paper's Figs. 10, 11 (angle over time) and 17
(joint angles): rotation error, translation error and mean vertex error, the silhouette IoU when
computed, and the joint-angle errors of articulated models; the failure frame is marked, and,
where the run recorded them, the errors of the pose each frame's refinement started from.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cuetrack.eval.metrics import Evaluation


def _fmt(value, digits=2) -> str:
    return (
        "–"
        if value is None or (isinstance(value, float) and not np.isfinite(value))
        else f"{value:.{digits}f}"
    )


def markdown_summary(evaluation: Evaluation) -> str:
    """The Markdown text of ``report.md``."""
    e = evaluation.errors
    lines = [f"# Evaluation: {evaluation.sequence}", "", f"Run: `{evaluation.run}`", ""]
    lines += [
        f"- frames evaluated: {e.frames.size} ({int(e.missing.sum()) if e.missing is not None else 0} missing)",
        f"- tracking failed at frame: **{evaluation.failure_frame}** ({evaluation.failure_reason})"
        if evaluation.failure_frame is not None
        else "- tracking failed at frame: **never** (tracked to the end)",
        f"- RBOT success rate (rotation < 5°, translation < 5 cm): {100 * evaluation.success_rate:.1f} %",
        f"- model diameter: {e.diameter_mm:.1f} mm",
    ]
    accuracy = evaluation.summary.get("accuracy")
    if accuracy:
        add_s = accuracy.get("add_s_auc_percent")
        lines.append(
            f"- ADD AUC (thresholds 0–10 cm): {_fmt(accuracy['add_auc_percent'])} %"
            + (f", ADD-S AUC: {_fmt(add_s)} %" if add_s is not None else "")
            + f"; ADD < 10 % of the diameter: {_fmt(accuracy['add_01d_percent'])} %"
        )
    lines += [
        "",
        "| metric | mean | median | std | max |",
        "|---|---|---|---|---|",
    ]
    labels = {
        "rotation_deg": "rotation error (°)",
        "translation_mm": "translation error (mm)",
        "vertex_mm": "mean vertex error, ADD (mm)",
        "closest_mm": "closest-point vertex error, ADD-S (mm)",
        "iou": "silhouette IoU",
        "all_joints_deg": "joint error, all (°)",
    }
    for key, label in labels.items():
        stats = evaluation.summary.get(key)
        if stats:
            lines.append(
                f"| {label} | {_fmt(stats['mean'])} | {_fmt(stats['median'])} | {_fmt(stats['std'])} | "
                f"{_fmt(stats['max'])} |"
            )
    joints = evaluation.summary.get("joints_deg")
    if joints:
        lines += ["", "| joint | mean ± std (°) | max (°) |", "|---|---|---|"]
        for name, stats in joints.items():
            lines.append(
                f"| {name} | {_fmt(stats['mean'])} ± {_fmt(stats['std'])} | {_fmt(stats['max'])} |"
            )
    start = evaluation.summary.get("refinement_start")
    if start:
        rotation, translation = evaluation.summary["rotation_deg"], evaluation.summary["translation_mm"]
        lines += [
            "",
            f"Where the results come from, over {start['frames']} frames: the pose the refinement "
            "started from (the motion cues' prediction, or the last pose where the prediction was "
            "rejected) against the final pose, by the RBOT limits (5°, 5 cm).",
            "",
            "| | final within the limits | final outside |",
            "|---|---|---|",
            f"| start within the limits | {start['kept']} kept | {start['lost_by_refinement']} lost by the refinement |",
            f"| start outside | {start['rescued']} rescued by the refinement | {start['not_rescued']} not rescued |",
            "",
            f"Refinement start: rotation error median {_fmt(start['rotation_deg']['median'])}° "
            f"(final {_fmt(rotation['median'])}°), translation error median "
            f"{_fmt(start['translation_mm']['median'])} mm (final {_fmt(translation['median'])} mm).",
        ]
    if evaluation.diagnostics:
        d = evaluation.diagnostics
        lines += [
            "",
            f"Diagnostics: {d.get('frames', 0)} frames, {d.get('lost_frames', 0)} flagged lost.",
        ]
        check = evaluation.summary.get("lost_detector")
        if check:
            lines.append(
                f"Lost-track detector against the failure limits: flagged {check['flagged_over_limits']} of "
                f"{check['frames_over_limits']} frames over them and {check['flagged_within_limits']} of "
                f"{check['frames_within_limits']} frames within them."
            )
        timings = d.get("mean_timings_s") or {}
        if timings:
            lines.append(
                "Mean timings per frame: " + ", ".join(f"{k} {v:.3f} s" for k, v in timings.items())
            )
    lines += [
        "",
        "Criteria:",
        f"- failure: {evaluation.criteria.get('failure', '')}",
        f"- RBOT success: {evaluation.criteria.get('rbot_success', '')}",
        f"- accuracy: {evaluation.criteria.get('accuracy', '')}",
        "",
    ]
    return "\n".join(lines)


def write_csv(evaluation: Evaluation, path) -> Path:
    """Per-frame errors as CSV (frame, rotation_deg, translation_mm, vertex_mm,
    start_rotation_deg and start_translation_mm of the refinement start when recorded,
    iou_<cam>…, joint_<name>…)."""
    e = evaluation.errors
    columns = {
        "frame": e.frames,
        "rotation_deg": e.rotation_deg,
        "translation_mm": e.translation_mm,
        "vertex_mm": e.vertex_mm,
    }
    if e.start_rotation_deg is not None:
        columns["start_rotation_deg"] = e.start_rotation_deg
        columns["start_translation_mm"] = e.start_translation_mm
    if e.iou is not None:
        for c in range(e.iou.shape[1]):
            columns[f"iou_cam{c}"] = e.iou[:, c]
    if e.joint_deg is not None:
        for j, name in enumerate(e.joint_names):
            columns[f"joint_{name}_deg"] = e.joint_deg[:, j]
    header = ",".join(columns)
    rows = []
    for i in range(e.frames.size):
        rows.append(
            ",".join(
                str(int(v[i])) if k == "frame" else ("" if not np.isfinite(v[i]) else f"{v[i]:.6g}")
                for k, v in columns.items()
            )
        )
    path = Path(path)
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def plot_errors(evaluation: Evaluation, path) -> Path:
    """Error against frame (matplotlib, Agg backend) -> PNG."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    e = evaluation.errors
    panels = [
        ("rotation error (°)", e.rotation_deg, e.start_rotation_deg),
        ("translation error (mm)", e.translation_mm, e.start_translation_mm),
        ("mean vertex error (mm)", e.vertex_mm, None),
    ]
    if e.iou is not None:
        panels.append(("silhouette IoU", e.mean_iou, None))
    has_joints = e.joint_deg is not None and e.joint_deg.shape[1] > 0
    fig, axes = plt.subplots(
        len(panels) + int(has_joints),
        1,
        figsize=(8, 2.0 * (len(panels) + has_joints)),
        sharex=True,
        squeeze=False,
    )
    axes = axes[:, 0]
    for ax, (label, values, start) in zip(axes, panels):
        if start is not None and np.isfinite(start).any():
            ax.plot(e.frames, start, lw=0.8, color="tab:gray", ls=":", label="refinement start")
        ax.plot(e.frames, values, lw=1.2, color="tab:blue", label="final")
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
        if start is not None and np.isfinite(start).any():
            ax.legend(fontsize=6)
    if has_joints:
        ax = axes[len(panels)]
        for j, name in enumerate(e.joint_names):
            ax.plot(e.frames, e.joint_deg[:, j], lw=0.8, label=name)
        ax.set_ylabel("joint error (°)", fontsize=8)
        ax.grid(alpha=0.3)
        if len(e.joint_names) <= 12:
            ax.legend(fontsize=6, ncol=4)
    if evaluation.failure_frame is not None:
        for ax in axes:
            ax.axvline(evaluation.failure_frame, color="tab:red", ls="--", lw=1)
    axes[-1].set_xlabel("frame")
    title = evaluation.sequence + (
        f" — failed at frame {evaluation.failure_frame}"
        if evaluation.failure_frame is not None
        else " — tracked"
    )
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(evaluation: Evaluation, out_dir) -> dict:
    """Write ``report.md``, ``errors.csv``, ``errors.png`` and ``evaluation.json`` into ``out_dir``.

    Returns
    -------
    dict name -> Path (keys ``markdown``, ``csv``, ``plot``, ``json``).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "markdown": out_dir / "report.md",
        "csv": out_dir / "errors.csv",
        "plot": out_dir / "errors.png",
        "json": out_dir / "evaluation.json",
    }
    paths["markdown"].write_text(markdown_summary(evaluation))
    write_csv(evaluation, paths["csv"])
    plot_errors(evaluation, paths["plot"])
    paths["json"].write_text(json.dumps(evaluation.to_dict(), indent=2))
    return paths
