"""``cuetrack bench``: the paper's experiments (Section VI) and the RBOT protocol, with reports.

The suite is a list of :class:`~cuetrack.eval.experiments.Experiment`, each a list of independent
runs (:mod:`cuetrack.eval.experiments`). :func:`run_bench` executes the runs that have no
``result.json`` yet — in this process (``workers=1``, no scheduler; Dask not needed), on a Dask
``LocalCluster`` of ``workers`` single-threaded processes, or on an existing Dask cluster
(``scheduler``) — and writes ``<out>/report.md``, a self-contained ``<out>/report.html`` and
``<out>/results.json``. Every table stands next to the numbers the paper publishes (DESIGN §6).

Failures: a run that raises is retried (``retries``) and, if it still fails, its error is
recorded in the report and the exit code is 1; the other runs go on. Losing track is a result,
not a failure. Finished runs are never repeated (their ``result.json`` is read back), so an
interrupted suite resumes where it stopped.

Every run limits OpenCV, BLAS and numba to one thread in its process (in every mode, so that the
results do not depend on the mode and N workers use N cores).
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import platform
import sys
import time
import traceback
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from cuetrack.errors import ConfigError
from cuetrack.eval.experiments import (
    THREAD_ENV,
    Experiment,
    RunSpec,
    bop_experiments,
    get_scale,
    load_result,
    paper_experiments,
    prepare_sequence,
    rbot_experiments,
    run_task,
)
from cuetrack.eval.html import Document
from cuetrack.synth.objects import check_object_name
from cuetrack.synth.presets import parse_size

#: Table I of the paper: frame where tracking failed (None: tracked to the end, 196 frames).
PAPER_TABLE1 = {
    "region": {0: 194, 20: 115, 40: 95, 60: 85, 80: 5},
    "region+flow": {0: None, 20: 115, 40: 115, 60: 75, 80: 5},
    "region+sift": {0: None, 20: 110, 40: 100, 60: 25, 80: 5},
    "all": {0: None, 20: 115, 40: 115, 60: 85, 80: 5},
}
#: Fig. 5 outcomes (qualitative, the paper's Fig. 5 panels).
PAPER_FIG5 = {
    "region": "fails (Fig. 5e)",
    "flow": "bad pose, motion only (Fig. 5d)",
    "sift": "fails: 1 keypoint on the box (Fig. 5f)",
    "flow+sift": "bad pose, motion only (Fig. 5d)",
    "region+flow": "tracks (Fig. 5c)",
    "region+sift": "not shown (too few SIFT keypoints)",
    "all": "tracks (Fig. 5c)",
}
PAPER_FIG7 = {
    "region": "fails (motion ≈ object size)",
    "region+flow": "tracked (flow prediction)",
    "region+sift": "tracked (SIFT prediction)",
    "all": "tracked",
}
PAPER_TURNTABLE = {"teapot": 2.3, "teapot-noise": 4.6, "car": 2.0}
PAPER_OCCLUSION = {True: "tracked (Figs. 12 bottom, 13)", False: "pose disturbed (Fig. 12 top)"}
#: Table II: knee + elbow error mean ± std (°) or the failure frame ("-(N)").
PAPER_TABLE2 = {
    120: {
        "flow": "-(30)",
        "region": "4.29±3.42",
        "region+sift": "4.35±3.31",
        "region+flow": "4.42±3.38",
        "all": "4.46±3.38",
    },
    40: {
        "flow": "-(30)",
        "region": "-(165)",
        "region+sift": "4.35±3.34",
        "region+flow": "4.31±3.43",
        "all": "4.29±3.38",
    },
    30: {
        "flow": "-(33)",
        "region": "-(118)",
        "region+sift": "4.86±4.29",
        "region+flow": "4.47±3.94",
        "all": "4.73±3.99",
    },
    24: {
        "flow": "-(21)",
        "region": "-(33)",
        "region+sift": "-(33)",
        "region+flow": "-(25)",
        "all": "5.83±4.91",
    },
}
PAPER_FIG14 = {"region": "underestimates the arm motion", "all": "tracks"}


@dataclass
class RunOutcome:
    """What became of one run: ``status`` ``"done"`` (run now), ``"resumed"`` (result read back) or
    ``"error"`` (with the error text and traceback)."""

    spec: RunSpec
    status: str
    result: dict | None = None
    error: str | None = None
    traceback: str | None = None


@dataclass
class BenchResult:
    """The outcome of :func:`run_bench`."""

    out_dir: Path
    suite: str
    scale: str
    experiments: list
    outcomes: dict
    wall_s: float
    mode: str
    paths: dict = field(default_factory=dict)
    config: tuple = ()

    @property
    def failed(self) -> list:
        return [o for o in self.outcomes.values() if o.status == "error"]

    @property
    def exit_code(self) -> int:
        return 1 if self.failed else 0

    def results(self, experiment: str | None = None) -> list[dict]:
        """Result dicts of the finished runs (of one experiment), in suite order."""
        return [
            o.result
            for o in self.outcomes.values()
            if o.result is not None and (experiment is None or o.spec.experiment == experiment)
        ]


# -- execution ------------------------------------------------------------------------------
def execute_runs(
    runs,
    out_dir,
    *,
    cache_dir=None,
    workers: int = 1,
    scheduler=None,
    retries: int = 1,
    progress: bool = True,
) -> dict:
    """Run every run without a stored result; returns ``{run_id: RunOutcome}`` in input order.

    Parameters
    ----------
    runs : list of RunSpec
    out_dir : path-like
    cache_dir : path-like or None
        Sequence cache; default ``<out_dir>/cache``.
    workers : int
        1 (and no ``scheduler``): in this process, without Dask. More: a Dask ``LocalCluster``
        of that many single-threaded worker processes.
    scheduler : str or None
        Address of a running Dask scheduler (its workers must see ``out_dir``).
    retries : int
        Extra attempts for a run that raises.
    progress : bool
        A progress bar on stderr.
    """
    out_dir = Path(out_dir)
    cache_dir = Path(cache_dir) if cache_dir is not None else out_dir / "cache"
    if int(workers) < 1:
        raise ConfigError(f"expected workers >= 1 for `workers`, got {workers}")
    if int(retries) < 0:
        raise ConfigError(f"expected retries >= 0 for `retries`, got {retries}")
    outcomes: dict[str, RunOutcome] = {}
    pending = []
    seen = set()
    for spec in runs:
        if spec.run_id in seen:
            continue
        seen.add(spec.run_id)
        stored = load_result(spec, out_dir)
        if stored is not None:
            outcomes[spec.run_id] = RunOutcome(spec, "resumed", stored)
        else:
            outcomes[spec.run_id] = None
            pending.append(spec)
    if pending:
        if scheduler is None and int(workers) == 1:
            done = _execute_local(pending, out_dir, cache_dir, retries, progress)
        else:
            done = _execute_dask(
                pending, out_dir, cache_dir, int(workers), scheduler, retries, progress
            )
        outcomes.update(done)
    return outcomes


def _error_outcome(spec, exc, tb=None) -> RunOutcome:
    text = f"{type(exc).__name__}: {exc}"
    if tb is None:
        tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return RunOutcome(spec, "error", None, text, tb)


def _bar(total, desc, progress):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="run", file=sys.stderr)


def _execute_local(pending, out_dir, cache_dir, retries, progress) -> dict:
    out = {}
    bar = _bar(len(pending), "bench (1 process)", progress)
    for spec in pending:
        if bar is not None:
            bar.set_postfix_str(spec.run_id[:40])
        for attempt in range(retries + 1):
            try:
                out[spec.run_id] = RunOutcome(spec, "done", run_task(spec, out_dir, cache_dir))
                break
            except KeyboardInterrupt:
                raise
            except Exception as exc:  # recorded, the suite goes on
                out[spec.run_id] = _error_outcome(spec, exc)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return out


def local_cluster(workers: int):
    """A Dask LocalCluster of ``workers`` single-threaded worker processes for the runs.

    The workers inherit ``THREAD_ENV`` (one thread for BLAS, OpenMP and numba). Dask's nanny
    would also start them with ``MALLOC_TRIM_THRESHOLD_=65536``, which makes glibc hand every
    freed large array back to the OS; the tracker's per-frame arrays then cost page faults, and
    a run took 1.33x as long as in one process (fig5 all cues: 22.4 s against 16.9 s). That
    variable is left out.
    """
    import dask
    from dask.distributed import LocalCluster

    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)  # inherited by the spawned worker processes
    try:
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
            return LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
                env=dict(THREAD_ENV),
            )
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _execute_dask(pending, out_dir, cache_dir, workers, scheduler, retries, progress) -> dict:
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:
        raise ConfigError(
            "expected Dask for --workers > 1 or --scheduler (pip install 'cuetrack[dask]'), got "
            f"ImportError: {exc}"
        ) from None
    cluster = None
    if scheduler is not None:
        client = Client(scheduler)
    else:
        cluster = local_cluster(workers)
        client = Client(cluster)
    token = uuid.uuid4().hex[:6]
    out = {}
    try:
        order = sorted(pending, key=lambda s: -s.cost)
        synth_futures, synth_priority = {}, {}
        for spec in order:
            key = spec.sequence_key
            if key is not None:
                synth_priority[key] = max(synth_priority.get(key, 0.0), spec.cost)
        for spec in order:
            key = spec.sequence_key
            if key is not None and key not in synth_futures:
                synth_futures[key] = client.submit(
                    prepare_sequence,
                    spec.preset,
                    spec.synth,
                    str(cache_dir),
                    key=f"synth-{key}-{token}",
                    pure=False,
                    retries=retries,
                    priority=int(1e6 + synth_priority[key]),
                )
        futures = {}
        for spec in order:
            future = client.submit(
                run_task,
                spec.to_dict(),
                str(out_dir),
                str(cache_dir),
                synth_futures.get(spec.sequence_key),
                key=f"run-{spec.run_id}-{token}",
                pure=False,
                retries=retries,
                priority=int(spec.cost),
            )
            futures[future] = spec
        bar = _bar(
            len(futures), f"bench ({workers if scheduler is None else 'cluster'} workers)", progress
        )
        for future in as_completed(list(futures)):
            spec = futures[future]
            try:
                out[spec.run_id] = RunOutcome(spec, "done", future.result())
            except KeyboardInterrupt:
                raise
            except Exception as exc:
                tb = future.traceback()
                text = "".join(traceback.format_tb(tb)) if tb is not None else ""
                out[spec.run_id] = _error_outcome(spec, exc, text + f"{type(exc).__name__}: {exc}")
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return out


# -- the suite ------------------------------------------------------------------------------
def build_suite(
    suite: str = "paper", scale="quick", *, data=None, seed: int = 0
) -> list[Experiment]:
    """The experiments of ``suite`` (``"paper"``, ``"rbot"`` or ``"bop"``) at ``scale``."""
    if suite == "paper":
        return paper_experiments(scale, seed=seed)
    if suite == "rbot":
        return rbot_experiments(scale, data=data, seed=seed)
    if suite == "bop":
        return bop_experiments(scale, data=data, seed=seed)
    raise ConfigError(f"expected suite 'paper', 'rbot' or 'bop' for `suite`, got {suite!r}")


def run_bench(
    suite: str = "paper",
    out="cuetrack-bench",
    *,
    scale="quick",
    data=None,
    workers: int = 1,
    scheduler: str | None = None,
    experiments: list | None = None,
    cache_dir=None,
    retries: int = 1,
    progress: bool = True,
    seed: int = 0,
    config: tuple = (),
) -> BenchResult:
    """Run a benchmark suite and write its report.

    Parameters
    ----------
    suite : str
        ``"paper"`` (Section VI), ``"rbot"`` (RBOT protocol) or ``"bop"`` (BOP scenes, ADD(-S) AUC).
    out : path-like
        Suite folder: ``cache/``, ``runs/``, ``report.md``, ``report.html``, ``results.json``.
    scale : str or Scale
        ``"full"`` (the presets' sizes and lengths), ``"quick"`` (320x240, a few frames) or
        ``"tiny"`` (160x120, 4-6 frames, two runs per experiment; for tests).
    data : path-like or None
        RBOT dataset root (``rbot`` suite; None: the synthetic ``rbot-style`` set), or the BOP
        dataset root, split or scene (``bop`` suite, required).
    workers, scheduler, retries, progress : see :func:`execute_runs`.
    experiments : list of Experiment or None
        Run these instead of the suite's own.
    cache_dir : path-like or None
        Sequence cache (default ``<out>/cache``).
    seed : int
        Seed of every synthetic sequence.
    config : tuple of str
        Tracker config overrides ``KEY=VALUE`` (``cuetrack bench --set``) for every run, e.g.
        to compare a setting with the defaults on the same suite; they become part of each
        run's id, so the default runs in the same folder stay as they are.

    Returns
    -------
    BenchResult
        ``exit_code`` is 1 when a run crashed.
    """
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scale_obj = get_scale(scale)
    if experiments is None:
        experiments = build_suite(suite, scale_obj, data=data, seed=seed)
    config = tuple(str(item) for item in config)
    if config:
        from cuetrack.tracking.run import build_config

        build_config(None, config)  # a bad key or value fails here, before any run starts
        fixed = [item for item in config if item.split("=", 1)[0].strip() in ("cues", "occlusion_detection")]
        if fixed:
            raise ConfigError(
                "expected overrides other than `cues` and `occlusion_detection`, which every run of a "
                f"suite sets itself (its experiment's cue combinations), got {fixed}"
            )
        experiments = [
            replace(e, runs=[replace(spec, config=config) for spec in e.runs]) for e in experiments
        ]
    runs = [spec for experiment in experiments for spec in experiment.runs]
    mode = (
        "1 process (no Dask)"
        if scheduler is None and int(workers) == 1
        else f"Dask scheduler {scheduler}"
        if scheduler is not None
        else f"Dask LocalCluster, {int(workers)} single-threaded worker processes"
    )
    outcomes = execute_runs(
        runs,
        out,
        cache_dir=cache_dir,
        workers=workers,
        scheduler=scheduler,
        retries=retries,
        progress=progress,
    )
    wall = time.perf_counter() - start
    result = BenchResult(out, suite, scale_obj.name, experiments, outcomes, wall, mode, config=config)
    result.paths = write_bench_report(result)
    return result


def default_workers(workers, scheduler=None) -> int:
    """``--workers`` as given, else one worker per usable core when Dask is installed (one
    run per core; a single core or no Dask: 1, in this process)."""
    if workers is not None or scheduler is not None:
        return 1 if workers is None else int(workers)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    if cores <= 1:
        return 1
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        return 1
    return cores


#: ``cuetrack bench --degrade`` options: write_preset keyword -> type.
RBOT_SYNTH_OPTIONS = {
    "motion_blur": float,
    "motion_blur_samples": int,
    "jpeg_quality": int,
    "noise": float,
    "uniform_noise": float,
    "blur": float,
    "every": int,
}


def parse_rbot_synth(items) -> tuple:
    """``KEY=VALUE`` strings of ``--degrade`` -> ``(key, value)`` pairs, checked (ConfigError)."""
    from cuetrack.synth.degradations import Degradations

    options = {}
    for item in items:
        key, sep, text = str(item).partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in RBOT_SYNTH_OPTIONS:
            raise ConfigError(
                f"expected --degrade KEY=VALUE with KEY one of {', '.join(RBOT_SYNTH_OPTIONS)}, "
                f"got {item!r}"
            )
        kind = RBOT_SYNTH_OPTIONS[key]
        try:
            value = kind(text.strip())
        except ValueError:
            message = f"expected {kind.__name__} for --degrade {key}, got {text!r}"
            raise ConfigError(message) from None
        if not math.isfinite(value):
            raise ConfigError(f"expected a finite value for --degrade {key}, got {text!r}")
        options[key] = value
    if options.get("every", 1) < 1:
        raise ConfigError(f"expected every >= 1 for --degrade every, got {options['every']}")
    Degradations(  # raises for values out of range
        noise_sigma=options.get("noise", 0.0),
        uniform_noise_fraction=options.get("uniform_noise", 0.0),
        blur_sigma=options.get("blur", 0.0),
        motion_blur=options.get("motion_blur", 0.0),
        motion_blur_samples=options.get("motion_blur_samples", 0),
        jpeg_quality=options.get("jpeg_quality", 0),
    )
    return tuple(sorted(options.items()))


def bench_command(args) -> int:
    """``cuetrack bench``: see ``cuetrack bench --help``."""
    scale = get_scale("quick" if getattr(args, "quick", False) else "full")
    synthetic_rbot = (
        getattr(args, "suite", "paper") == "rbot" and getattr(args, "data", None) is None
    )
    objects = getattr(args, "objects", None)
    if objects:
        if not synthetic_rbot:
            raise ConfigError("expected --objects with --suite rbot on the synthetic set (no --data)")
        names = tuple(name.strip() for name in objects.split(",") if name.strip())
        for name in names:
            check_object_name(name)
        scale = replace(scale, rbot_objects=names)
    degrade = getattr(args, "degrade", None)
    if degrade:
        if not synthetic_rbot:
            raise ConfigError(
                "expected --degrade with --suite rbot on the synthetic set (no --data)"
            )
        scale = replace(scale, rbot_synth=parse_rbot_synth(degrade))
    size = getattr(args, "size", None)
    if size is not None:
        if not synthetic_rbot:
            raise ConfigError("expected --size with --suite rbot on the synthetic set (no --data)")
        width, height = parse_size(tuple(size))  # raises for sizes no preset can render
        scale = replace(scale, rbot_size=f"{width}x{height}")
    result = run_bench(
        getattr(args, "suite", "paper"),
        getattr(args, "out", Path("cuetrack-bench")),
        scale=scale,
        data=getattr(args, "data", None),
        workers=default_workers(getattr(args, "workers", None), getattr(args, "scheduler", None)),
        scheduler=getattr(args, "scheduler", None),
        config=tuple(getattr(args, "set", None) or ()),
    )
    counts = {
        s: sum(1 for o in result.outcomes.values() if o.status == s)
        for s in ("done", "resumed", "error")
    }
    print(
        f"{len(result.outcomes)} runs: {counts['done']} run now, {counts['resumed']} from earlier, "
        f"{counts['error']} failed; wall time {result.wall_s:.1f} s ({result.mode})"
    )
    for outcome in result.failed:
        print(f"  failed: {outcome.spec.run_id}: {outcome.error}", file=sys.stderr)
    for path in result.paths.values():
        print(f"wrote {path}")
    return result.exit_code


# -- the report -----------------------------------------------------------------------------
def machine_info() -> dict:
    """CPU model, cores, Python and package versions."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }
    try:
        affinity = len(os.sched_getaffinity(0))
        info["cores_usable"] = affinity
    except AttributeError:
        pass
    from importlib import metadata

    for package, module in (
        ("numpy", "numpy"),
        ("opencv", "cv2"),
        ("numba", "numba"),
        ("scipy", "scipy"),
        ("cuetrack", "cuetrack"),
        ("dask", "dask"),
        ("distributed", "distributed"),
    ):
        try:
            mod = __import__(module)
            info[package] = getattr(mod, "__version__", None) or metadata.version(module)
        except Exception:
            info[package] = "not installed"
    return info


def _fmt(value, digits: int = 2, suffix: str = "") -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "–"
    if isinstance(value, (int, np.integer)):
        return f"{int(value)}{suffix}"
    return f"{float(value):.{digits}f}{suffix}"


def _failure_text(result: dict | None) -> str:
    if result is None:
        return "crashed"
    frame = result.get("failure_frame")
    return "full" if frame is None else str(frame)


def _by_group(
    result: BenchResult, experiment: str
) -> list[tuple[RunSpec, dict | None, RunOutcome]]:
    return [
        (o.spec, o.result, o) for o in result.outcomes.values() if o.spec.experiment == experiment
    ]


def _plot_png(draw) -> bytes | None:
    """PNG bytes of a matplotlib figure drawn by ``draw(figure)`` (Agg backend)."""
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        from matplotlib.figure import Figure
    except ImportError:  # pragma: no cover - matplotlib is a dependency
        return None
    figure = Figure(figsize=(8, 3.4), dpi=90)
    try:
        if draw(figure) is False:
            return None
        figure.tight_layout()
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png")
        return buffer.getvalue()
    except Exception:  # a broken plot must not lose the report
        return None


def _error_curves(rows) -> bytes | None:
    rows = [(spec, r) for spec, r, _ in rows if r is not None and r.get("curves", {}).get("frames")]
    if not rows:
        return None

    def draw(figure):
        left, right = figure.subplots(1, 2)
        for spec, r in rows:
            curves = r["curves"]
            frames = curves["frames"]
            rot = [np.nan if v is None else v for v in curves["rotation_deg"]]
            vert = [np.nan if v is None else v for v in curves["vertex_mm"]]
            left.plot(frames, rot, label=spec.label, lw=1.2)
            right.plot(frames, vert, label=spec.label, lw=1.2)
        left.set_xlabel("frame")
        left.set_ylabel("rotation error (°)")
        right.set_xlabel("frame")
        right.set_ylabel("mean vertex error (mm)")
        left.set_yscale("symlog", linthresh=1.0)
        right.set_yscale("symlog", linthresh=1.0)
        left.legend(fontsize=7)

    return _plot_png(draw)


def _add_plot(doc: Document, png, name: str, caption: str) -> None:
    if png is not None:
        doc.image(png, name, caption)


def _cue_runs_section(doc, result, experiment, tracked_header, error_key, error_header, paper, figure):
    """One row per cue combination: frames tracked, failure, mean errors, the paper's result."""
    rows = _by_group(result, experiment.key)
    table = []
    for spec, r, _ in rows:
        cues = spec.group.get("cues")
        n = r.get("num_frames") if r else None
        table.append(
            [
                cues,
                f"{r['frames_tracked']} / {n - 1}" if r else "crashed",
                _failure_text(r),
                _fmt(r and r.get("rotation_deg_mean")),
                _fmt(r and r.get(error_key)),
                paper.get(cues, "–"),
            ]
        )
    headers = [
        "cues",
        tracked_header,
        "failure frame",
        "mean rotation error (°)",
        error_header,
        f"paper ({figure})",
    ]
    doc.table(headers, table)
    _add_plot(
        doc, _error_curves(rows), f"{experiment.key}.png", f"{experiment.title}: error per frame"
    )


def _section_fig5(doc, result, experiment):
    _cue_runs_section(
        doc, result, experiment, "frames tracked / after frame 0", "translation_mm_mean",
        "mean translation error (mm)", PAPER_FIG5, "Fig. 5",
    )


def _section_fig7(doc, result, experiment):
    _cue_runs_section(
        doc, result, experiment, "frames tracked", "vertex_mm_mean", "mean vertex error (mm)",
        PAPER_FIG7, "Fig. 7",
    )


def _section_table1(doc, result, experiment):
    rows = _by_group(result, experiment.key)
    noises = sorted({spec.group["noise"] for spec, _, _ in rows})
    cues = list(dict.fromkeys(spec.group["cues"] for spec, _, _ in rows))
    cell = {(spec.group["cues"], spec.group["noise"]): r for spec, r, _ in rows}
    num_frames = next((r["num_frames"] for _, r, _ in rows if r), None)
    doc.paragraph(
        f"Each cell: **ours** / paper. Ours: frame of failure on {num_frames} frames ('full' = "
        "tracked to the end); the paper's sequence has 196 frames, 'full' = tracked."
    )
    table = []
    for c in cues:
        line = [c]
        for noise in noises:
            ours = _failure_text(cell.get((c, noise))) if (c, noise) in cell else "–"
            paper = (
                PAPER_TABLE1.get(c, {}).get(noise, "–") if noise in PAPER_TABLE1.get(c, {}) else "–"
            )
            line.append(f"**{ours}** / {'full' if paper is None else paper}")
        table.append(line)
    doc.table(["cues"] + [f"σ = {n}" for n in noises], table)
    detail = []
    for spec, r, _ in rows:
        detail.append(
            [
                spec.group["noise"],
                spec.group["cues"],
                _failure_text(r),
                (r or {}).get("failure_reason"),
                _fmt(r and r.get("rotation_deg_mean")),
                _fmt(r and r.get("translation_mm_mean")),
            ]
        )
    doc.table(
        [
            "σ",
            "cues",
            "failure frame",
            "reason",
            "mean rotation error (°)",
            "mean translation error (mm)",
        ],
        detail,
    )

    def draw(figure):
        axis = figure.subplots(1, 1)
        for i, c in enumerate(cues):
            ours = [(n, cell.get((c, n))) for n in noises]
            ys = [
                (r["failure_frame"] if r["failure_frame"] is not None else r["num_frames"])
                / r["num_frames"]
                if r
                else np.nan
                for _, r in ours
            ]
            (line,) = axis.plot(noises, ys, "o-", label=f"{c} (ours, {num_frames} frames)")
            paper = PAPER_TABLE1.get(c)
            if paper:
                axis.plot(
                    sorted(paper),
                    [1.0 if paper[n] is None else paper[n] / 196 for n in sorted(paper)],
                    "x--",
                    color=line.get_color(),
                    alpha=0.6,
                    label=f"{c} (paper, 196 frames)",
                )
        axis.set_xlabel("noise σ")
        axis.set_ylabel("fraction tracked before failure")
        axis.set_ylim(-0.02, 1.05)
        axis.legend(fontsize=7, ncol=2)

    _add_plot(
        doc,
        _plot_png(draw),
        f"{experiment.key}.png",
        "Table I: fraction of the sequence tracked before the failure, against noise",
    )


def _section_turntable(doc, result, experiment):
    rows = _by_group(result, experiment.key)
    table = []
    for spec, r, _ in rows:
        case = spec.group.get("case")
        table.append(
            [
                spec.label,
                _fmt(r and r.get("rotation_deg_mean")),
                _fmt(r and r.get("rotation_deg_median")),
                _fmt(r and r.get("translation_mm_mean")),
                _failure_text(r),
                _fmt(PAPER_TURNTABLE.get(case), 1, "°"),
            ]
        )
    doc.table(
        [
            "sequence",
            "mean rotation error (°)",
            "median (°)",
            "mean translation error (mm)",
            "failure frame",
            "paper: mean angle error",
        ],
        table,
    )
    _add_plot(
        doc, _error_curves(rows), f"{experiment.key}.png", f"{experiment.title}: error per frame"
    )


def _section_occlusion(doc, result, experiment):
    rows = _by_group(result, experiment.key)
    table = []
    for spec, r, _ in rows:
        detection = spec.group.get("occlusion_detection")
        table.append(
            [
                spec.label,
                _failure_text(r),
                _fmt(r and r.get("rotation_deg_mean")),
                _fmt(r and r.get("translation_mm_mean")),
                _fmt(r and r.get("vertex_mm_mean")),
                PAPER_OCCLUSION.get(detection, "–"),
            ]
        )
    doc.table(
        [
            "run",
            "failure frame",
            "mean rotation error (°)",
            "mean translation error (mm)",
            "mean vertex error (mm)",
            "paper",
        ],
        table,
    )
    _add_plot(
        doc, _error_curves(rows), f"{experiment.key}.png", f"{experiment.title}: error per frame"
    )


def _section_fig6(doc, result, experiment):
    rows = _by_group(result, experiment.key)
    objects = list(dict.fromkeys(spec.group["object"] for spec, _, _ in rows))
    thetas = sorted({spec.group["theta"] for spec, _, _ in rows})
    cell = {(spec.group["object"], spec.group["theta"]): r for spec, r, _ in rows}
    headers = ["θ"]
    for name in objects:
        headers += [
            f"{name}: initial vertex error (mm)",
            f"{name}: after refinement (mm)",
            f"{name}: rounds",
        ]
    table = []
    for theta in thetas:
        line = [theta]
        for name in objects:
            r = cell.get((name, theta))
            line += [
                _fmt(r and r.get("initial_vertex_mm")),
                _fmt(r and r.get("final_vertex_mm")),
                r.get("num_iter") if r else "–",
            ]
        table.append(line)
    doc.table(headers, table)
    diameters = {spec.group["object"]: r.get("diameter_mm") for spec, r, _ in rows if r}
    if diameters:
        doc.paragraph(
            "Object diameters: "
            + ", ".join(f"{k} {_fmt(v, 1)} mm" for k, v in diameters.items())
            + "."
        )

    def draw(figure):
        axis = figure.subplots(1, 1)
        for name in objects:
            ts = [t for t in thetas if cell.get((name, t))]
            if not ts:
                continue
            final = [cell[(name, t)]["final_vertex_mm"] for t in ts]
            initial = [cell[(name, t)]["initial_vertex_mm"] for t in ts]
            (line,) = axis.plot(ts, final, "o-", label=f"{name}: after refinement")
            axis.plot(ts, initial, ":", color=line.get_color(), label=f"{name}: initial")
        axis.set_xlabel("θ")
        axis.set_ylabel("mean vertex error (mm)")
        axis.legend(fontsize=7)

    _add_plot(
        doc,
        _plot_png(draw),
        f"{experiment.key}.png",
        "Fig. 6: mean vertex error after region-only refinement",
    )


def _section_table2(doc, result, experiment):
    rows = _by_group(result, experiment.key)
    fps = sorted({spec.group["fps"] for spec, _, _ in rows}, reverse=True)
    cues = list(dict.fromkeys(spec.group["cues"] for spec, _, _ in rows))
    cell = {(spec.group["fps"], spec.group["cues"]): r for spec, r, _ in rows}
    doc.paragraph(
        "Each cell: **ours** / paper; mean ± std of the knee and elbow angle errors (°), '-(N)' = "
        "failed at frame N."
    )
    table = []
    for f in fps:
        line = [f"{f} fps"]
        for c in cues:
            r = cell.get((f, c))
            if r is None:
                ours = "–"
            elif r.get("failure_frame") is not None:
                ours = f"-({r['failure_frame']}) {_fmt(r.get('knee_elbow_deg_mean'))}±{_fmt(r.get('knee_elbow_deg_std'))}"
            else:
                ours = f"{_fmt(r.get('knee_elbow_deg_mean'))}±{_fmt(r.get('knee_elbow_deg_std'))}"
            line.append(f"**{ours}** / {PAPER_TABLE2.get(f, {}).get(c, '–')}")
        table.append(line)
    doc.table(["frame rate"] + cues, table)
    _add_plot(
        doc, _error_curves(rows), f"{experiment.key}.png", f"{experiment.title}: error per frame"
    )


def _section_fig14(doc, result, experiment):
    rows = _by_group(result, experiment.key)
    table = [
        [
            spec.group.get("cues"),
            _failure_text(r),
            _fmt(r and r.get("joint_deg_mean")),
            _fmt(r and r.get("knee_elbow_deg_mean")),
            PAPER_FIG14.get(spec.group.get("cues"), "–"),
        ]
        for spec, r, _ in rows
    ]
    doc.table(
        ["cues", "failure frame", "mean joint error (°)", "mean elbow/knee error (°)", "paper"],
        table,
    )
    _add_plot(
        doc, _error_curves(rows), f"{experiment.key}.png", f"{experiment.title}: error per frame"
    )


def _section_rbot(doc, result, experiment):
    rows = _by_group(result, experiment.key)
    objects = list(dict.fromkeys(spec.group["object"] for spec, _, _ in rows))
    variants = list(dict.fromkeys(spec.group["variant"] for spec, _, _ in rows))
    steps = sorted({spec.group["step"] for spec, _, _ in rows})
    cell = {
        (spec.group["object"], spec.group["variant"], spec.group["step"]): r for spec, r, _ in rows
    }

    def rate(r):
        return None if r is None or r.get("success_rate") is None else 100.0 * r["success_rate"]

    for step in steps:
        doc.heading(f"Success rate (%), frame step S = {step}", 3)
        table = []
        for variant in variants:
            values = [rate(cell.get((o, variant, step))) for o in objects]
            finite = [v for v in values if v is not None]
            table.append(
                [variant]
                + [_fmt(v, 1) for v in values]
                + [_fmt(float(np.mean(finite)) if finite else None, 1)]
            )
        doc.table(["variant"] + objects + ["average"], table)
    doc.heading("Average success rate (%) per variant and frame step", 3)
    summary = []
    for variant in variants:
        line = [variant]
        for step in steps:
            values = [rate(cell.get((o, variant, step))) for o in objects]
            finite = [v for v in values if v is not None]
            line.append(_fmt(float(np.mean(finite)) if finite else None, 1))
        summary.append(line)
    doc.table(["variant"] + [f"S = {s}" for s in steps], summary)
    resets = [
        [
            spec.label,
            r.get("num_tracked"),
            r.get("num_failed"),
            _fmt(rate(r), 1),
            _fmt(r.get("rotation_deg_median")),
            _fmt(r.get("translation_mm_median")),
        ]
        for spec, r, _ in rows
        if r
    ]
    doc.table(
        [
            "run",
            "frames tracked",
            "resets (failures)",
            "success (%)",
            "median rotation error (°)",
            "median translation error (mm)",
        ],
        resets,
    )
    _rbot_attribution(doc, rows, variants, steps)

    def draw(figure):
        axis = figure.subplots(1, 1)
        for variant in variants:
            ys = []
            for step in steps:
                values = [rate(cell.get((o, variant, step))) for o in objects]
                finite = [v for v in values if v is not None]
                ys.append(float(np.mean(finite)) if finite else np.nan)
            axis.plot(steps, ys, "o-", label=variant)
        axis.set_xlabel("frame step S")
        axis.set_ylabel("success rate (%)")
        axis.set_xticks(steps)
        axis.legend(fontsize=7)

    _add_plot(
        doc,
        _plot_png(draw),
        "rbot.png",
        "RBOT protocol: average success rate against the frame step",
    )


def _rbot_attribution(doc, rows, variants, steps) -> None:
    """Frames by where their result comes from (:func:`cuetrack.eval.metrics.start_attribution`),
    summed over the objects, per variant and frame step."""
    keys = ("kept", "rescued", "lost_by_refinement", "not_rescued")
    table = []
    for variant in variants:
        for step in steps:
            totals = dict.fromkeys(keys, 0)
            starts = []
            for spec, r, _ in rows:
                start = (r or {}).get("refinement_start")
                if spec.group["variant"] != variant or spec.group["step"] != step or not start:
                    continue
                for key in keys:
                    totals[key] += int(start[key])
                starts.append(start["rotation_deg"]["median"])
            if not starts:
                continue
            failed = totals["lost_by_refinement"] + totals["not_rescued"]
            medians = [v for v in starts if v is not None]
            table.append(
                [variant, step, failed, totals["not_rescued"], totals["lost_by_refinement"],
                 totals["rescued"], _fmt(float(np.median(medians)) if medians else None)]
            )
    if not table:
        return
    doc.paragraph(
        "Where the failures come from: each frame's result against the pose its refinement "
        "started from (the motion cues' prediction, or the last pose where the prediction was "
        "rejected), by the same limits, summed over the objects."
    )
    doc.table(
        ["variant", "S", "failed frames", "start already outside (not rescued)",
         "start within, lost by the refinement", "start outside, rescued",
         "median start rotation error (°, median over objects)"],
        table,
    )


def _pooled_auc(rows, key: str) -> float | None:
    """AUC (%) of the per-frame ``key`` errors of several runs pooled, each run's first frame
    left out (the initialisation)."""
    from cuetrack.eval.metrics import auc_percent

    values = []
    for _, r, _ in rows:
        curve = ((r or {}).get("curves") or {}).get(key)
        if curve:
            values += [np.nan if v is None else float(v) for v in curve[1:]]
    return auc_percent(values) if values else None


def _section_bop(doc, result, experiment):
    rows = _by_group(result, experiment.key)
    objects = list(dict.fromkeys(spec.group["object"] for spec, _, _ in rows))
    table = []
    for object_id in sorted(objects):
        mine = [row for row in rows if row[0].group["object"] == object_id]
        frames = sum(max(len(((r or {}).get("curves") or {}).get("vertex_mm") or []) - 1, 0) for _, r, _ in mine)
        scenes = len({spec.group["scene"] for spec, _, _ in mine})
        table.append(
            [object_id, scenes, len(mine), frames, _fmt(_pooled_auc(mine, "vertex_mm"), 1),
             _fmt(_pooled_auc(mine, "closest_mm"), 1)]
        )
    table.append(
        ["all", len({spec.group["scene"] for spec, _, _ in rows}), len(rows), sum(t[3] for t in table),
         _fmt(_pooled_auc(rows, "vertex_mm"), 1), _fmt(_pooled_auc(rows, "closest_mm"), 1)]
    )
    doc.heading("ADD and ADD-S AUC (%) per object, thresholds 0-10 cm", 3)
    doc.table(["object", "scenes", "runs (instances)", "frames", "ADD AUC", "ADD-S AUC"], table)
    doc.table(
        ["run", "failure frame", "ADD AUC", "ADD-S AUC", "ADD < 0.1 d (%)", "median rotation error (°)",
         "ms / frame"],
        [
            [spec.label, _failure_text(r), _fmt(r and r.get("add_auc_percent"), 1),
             _fmt(r and r.get("add_s_auc_percent"), 1), _fmt(r and r.get("add_01d_percent"), 1),
             _fmt(r and r.get("rotation_deg_median")), _fmt(r and r.get("ms_per_frame_median"), 1)]
            for spec, r, _ in rows
        ],
    )


def _section_scaling(doc, result, experiment):
    """The scaling sweeps (:mod:`cuetrack.eval.scaling`): a table and slopes per sweep, a plot."""
    from cuetrack.eval.scaling import scaling_section

    pairs = []
    for spec in experiment.runs:  # a shared point appears in each of its sweeps
        outcome = result.outcomes.get(spec.run_id)
        pairs.append((spec, outcome.result if outcome is not None else None))
    scaling_section(doc, pairs)


SECTIONS = {
    "fig5": _section_fig5,
    "fig6": _section_fig6,
    "fig7": _section_fig7,
    "table1": _section_table1,
    "turntable": _section_turntable,
    "occlusion": _section_occlusion,
    "table2": _section_table2,
    "fig14": _section_fig14,
    "rbot": _section_rbot,
    "bop_known": _section_bop,
    "bop": _section_bop,
    "scaling": _section_scaling,
}


def _performance(doc: Document, result: BenchResult) -> None:
    finished = [o for o in result.outcomes.values() if o.result is not None]
    tracks = [o for o in finished if o.result.get("kind") == "track"]
    stages = list(dict.fromkeys(k for o in tracks for k in (o.result.get("stage_ms_median") or {})))
    doc.paragraph(
        "Medians over the frames of each run, from its `diagnostics.jsonl` (milliseconds). Runs read "
        "back from an earlier invocation keep the timings of that invocation."
    )
    by_experiment: dict[str, list] = {}
    for o in tracks:
        by_experiment.setdefault(o.spec.experiment, []).append(o.result)
    summary = []
    for key, results in by_experiment.items():
        ms = [r["ms_per_frame_median"] for r in results if r.get("ms_per_frame_median") is not None]
        line = [
            key,
            len(results),
            f"{results[0]['image_size'][0]}x{results[0]['image_size'][1]}",
            results[0].get("num_cameras"),
            _fmt(float(np.median(ms)) if ms else None, 1),
        ]
        for stage in stages:
            values = [
                r["stage_ms_median"][stage]
                for r in results
                if stage in (r.get("stage_ms_median") or {})
            ]
            line.append(_fmt(float(np.median(values)) if values else None, 1))
        summary.append(line)
    doc.heading("Per experiment (median over runs)", 3)
    doc.table(["experiment", "runs", "size", "cameras", "ms / frame"] + stages, summary)
    doc.heading("Per run", 3)
    table = []
    for o in tracks:
        r = o.result
        line = [o.spec.run_id, r.get("num_tracked"), _fmt(r.get("ms_per_frame_median"), 1)]
        line += [_fmt((r.get("stage_ms_median") or {}).get(stage), 1) for stage in stages]
        line.append(_fmt(r.get("wall_s"), 1))
        table.append(line)
    doc.table(["run", "frames", "ms / frame"] + stages + ["run wall (s)"], table)
    refines = [o for o in finished if o.result.get("kind") == "refine"]
    if refines:
        ms = [
            o.result["ms_per_iteration_median"]
            for o in refines
            if o.result.get("ms_per_iteration_median")
        ]
        doc.paragraph(
            f"Fig. 6 refinement: {len(refines)} runs, median {_fmt(float(np.median(ms)) if ms else None, 1)} "
            "ms per refinement round (render, region cue, solve)."
        )


def write_bench_report(result: BenchResult) -> dict:
    """Write ``report.md``, ``report.html`` and ``results.json`` into the suite folder."""
    out = Path(result.out_dir)
    info = machine_info()
    counts = {
        s: sum(1 for o in result.outcomes.values() if o.status == s)
        for s in ("done", "resumed", "error")
    }
    doc = Document(f"cuetrack bench — {result.suite} suite ({result.scale})")
    doc.paragraph(
        f"Generated {time.strftime('%Y-%m-%d %H:%M:%S %Z')}; total wall time **{result.wall_s:.1f} s**; "
        f"execution: {result.mode}."
    )
    if result.config:
        doc.paragraph(
            "Tracker config overrides for every run: "
            + ", ".join(f"`{item}`" for item in result.config)
            + "."
        )
    run_wall = sum(
        float(o.result.get("wall_s") or 0.0) for o in result.outcomes.values() if o.result
    )
    doc.paragraph(
        f"Runs: {len(result.outcomes)} — {counts['done']} run now, {counts['resumed']} read back from an "
        f"earlier invocation, **{counts['error']} crashed**; the runs' own wall times add up to "
        f"{run_wall:.1f} s (sequence synthesis included where a run prepared its sequence)."
    )
    doc.heading("Machine")
    doc.table(["item", "value"], [[k, v] for k, v in info.items()])
    doc.paragraph(
        "Failure criterion (our 'frame of failure'): the first frame with rotation error > 10°, mean "
        "vertex error > 10 % of the model diameter, or silhouette IoU < 0.5 "
        "(cuetrack.eval.metrics). Frames tracked = failure frame − 1 (frame 0 is the given pose)."
    )
    unavailable = []
    for experiment in result.experiments:
        if not experiment.available:
            unavailable.append(experiment)
            continue
        if not experiment.runs:
            continue
        doc.heading(experiment.title)
        doc.paragraph(f"Paper: {experiment.paper}")
        if experiment.note:
            doc.paragraph(experiment.note)
        presets = sorted({s.preset for s in experiment.runs if s.preset})
        sizes = sorted(
            {str(s.synth.get("size") or "preset default") for s in experiment.runs if s.preset}
        )
        if presets:
            doc.paragraph(
                f"Presets: {', '.join(presets)}; image size {', '.join(sizes)}; seed "
                f"{experiment.runs[0].synth.get('seed')}."
            )
        section = SECTIONS.get(experiment.key)
        if section is None:
            doc.table(
                ["run", "failure frame", "mean rotation error (°)"],
                [
                    [s.label, _failure_text(r), _fmt(r and r.get("rotation_deg_mean"))]
                    for s, r, _ in _by_group(result, experiment.key)
                ],
            )
        else:
            section(doc, result, experiment)
        crashed = [
            o
            for o in result.outcomes.values()
            if o.spec.experiment == experiment.key and o.status == "error"
        ]
        if crashed:
            doc.paragraph(
                f"**{len(crashed)} run(s) of this experiment crashed** (see Crashed runs)."
            )
    if unavailable:
        doc.heading("Not available")
        doc.table(
            ["experiment", "reason"],
            [[e.title, "its preset does not exist in this installation"] for e in unavailable],
        )
    doc.heading("Performance")
    _performance(doc, result)
    if result.failed:
        doc.heading("Crashed runs")
        doc.table(["run", "error"], [[o.spec.run_id, o.error] for o in result.failed])
        for o in result.failed:
            doc.paragraph(f"`{o.spec.run_id}`:")
            doc.code("\n".join((o.traceback or "").strip().splitlines()[-15:]))
    paths = doc.write(out, "report")
    results = {
        "suite": result.suite,
        "scale": result.scale,
        "wall_s": result.wall_s,
        "mode": result.mode,
        "config": list(result.config),
        "machine": info,
        "runs": [
            {
                "run_id": rid,
                "status": o.status,
                "error": o.error,
                "spec": o.spec.to_dict(),
                "result": o.result,
            }
            for rid, o in result.outcomes.items()
        ],
    }
    (out / "results.json").write_text(json.dumps(results, indent=1, default=str))
    paths["results"] = out / "results.json"
    return paths
