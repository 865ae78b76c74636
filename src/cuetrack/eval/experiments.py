"""The experiments of the paper's Section VI and the RBOT protocol, as lists of independent runs.

Each experiment of DESIGN §6 is a list of *runs*; a run is one synthetic (or RBOT) sequence
tracked with one cue combination, or, for the paper's Fig. 6, one region-only refinement from a
perturbed pose. A run is described by a :class:`RunSpec` (JSON-friendly, hashable through its
:meth:`RunSpec.run_id`) and executed by :func:`run_task`, a plain function that a process pool or
a Dask worker can call:

- the sequence is synthesised once per ``(preset, synthesis options incl. seed)`` and cached
  under ``<cache>/<preset>-<hash>/`` (:func:`prepare_sequence`; written to a temporary folder and
  renamed, under a file lock, so concurrent workers never see half a sequence);
- the run writes ``<out>/runs/<run id>/`` (``poses.jsonl``, ``diagnostics.jsonl`` and
  ``config.yaml`` from :func:`cuetrack.tracking.run.track_sequence`, then ``result.json``);
  a run whose ``result.json`` exists is not run again;
- the result dict holds the failure frame (the criterion of :mod:`cuetrack.eval.metrics`), the
  mean and median rotation / translation / vertex errors, the RBOT success rate, the median
  milliseconds per frame and per stage (from ``diagnostics.jsonl``), and per-frame error curves.

Paper experiments (synthetic analogues, :mod:`cuetrack.synth.presets`): Fig. 5 (``teabox-fast``,
every cue combination), Fig. 7 (``puncher-noise``), Table I (``stereo-noise`` at σ = 0..80),
Figs. 10–11 (turntables), Figs. 12–13 (``occluders`` with and without occlusion detection),
Fig. 6 (region-only refinement from perturbed poses, see :func:`perturbation_twist`) and, when
the articulated presets exist, Table II / Figs. 14 and 17; the run-time sweeps ``scaling`` (ms per
frame against image size, cameras, mesh size and DOF, :mod:`cuetrack.eval.scaling`), whose
runs are short timed tracking runs (``kind="scaling"``). RBOT protocol (Tjaden et al.):
tracking with a reset to the ground truth after every failure (rotation error > 5° or
translation error > 5 cm) and the success rate per object and variant, at frame steps S.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import time
import traceback
import uuid
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from cuetrack.errors import ConfigError, InputError

#: Cue combinations of the paper's Fig. 5 (every non-empty subset) and Table I.
ALL_CUE_SETS = (
    ("region",),
    ("flow",),
    ("sift",),
    ("region", "flow"),
    ("region", "sift"),
    ("flow", "sift"),
    ("region", "flow", "sift"),
)
TABLE1_CUE_SETS = (("region",), ("region", "flow"), ("region", "sift"), ("region", "flow", "sift"))
TABLE1_NOISE = (0, 20, 40, 60, 80)

#: Threads of the tracker inside one run (its per-camera threads). Runs are the unit of
#: parallelism: one core each, so that ``workers`` cores run ``workers`` runs at once and the
#: timings in the report are single-core figures.
RUN_THREADS = 1

#: Environment variables that keep numerical libraries to one thread per worker process.
THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}

#: Result keys that depend on the machine (timings), not on the computation.
TIMING_KEYS = (
    "ms_per_frame_median",
    "stage_ms_median",
    "wall_s",
    "ms_per_iteration_median",
    "host",
    "pid",
    "frame_ms",
)


def cue_label(cues) -> str:
    """``("region", "flow")`` -> ``"region+flow"``; all three -> ``"all"``."""
    cues = tuple(cues)
    if set(cues) == {"region", "flow", "sift"}:
        return "all"
    return "+".join(cues)


def _stable_hash(data, length: int = 10) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:length]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", str(text)).strip("-") or "run"


# -- run descriptions -----------------------------------------------------------------------
@dataclass(frozen=True)
class RunSpec:
    """One independent run of an experiment.

    Parameters
    ----------
    experiment : str
        Key of the experiment it belongs to (e.g. ``"table1"``).
    label : str
        Human-readable name of the run within the experiment (e.g. ``"sigma=20 region+flow"``).
    kind : str
        ``"track"`` (track a sequence), ``"refine"`` (Fig. 6: region-only refinement of one frame
        from a perturbed pose), ``"scaling"`` (a short timed tracking run, one point of a scaling
        sweep: :func:`scaling_experiment`).
    preset : str or None
        Synthetic preset (:func:`cuetrack.synth.list_presets`); None with ``data`` (real RBOT).
    synth : dict
        Options of :func:`cuetrack.synth.write_preset`: ``seed``, ``frames``, ``noise``,
        ``uniform_noise``, ``every``, ``size`` (``"WxH"``), ``blur``, ``object_name``.
    variant : str or None
        Sub-folder of a multi-sequence preset (``rbot-style``) or the RBOT variant.
    data : str or None
        Root of a real RBOT dataset (then ``object_name`` and ``variant`` select the sequence),
        or a BOP scene folder (then ``object_name`` is the BOP ``obj_id`` or ``"ID:INSTANCE"``).
    object_name : str or None
        RBOT object or BOP object id (real data).
    max_frames : int or None
        Real data: keep only the first frames.
    cues : tuple of str
        Tracker cues.
    occlusion_detection : bool
    reset_on_failure : bool
        RBOT protocol: restart from the ground truth after a failure (5°, 5 cm).
    step : int
        Track every ``step``-th frame (RBOT's frame step S); 1 = every frame.
    params : dict
        Kind-specific parameters (``refine``: ``theta``, ``frame``, ``max_num_iter``,
        ``initial_refinement``; ``scaling``: ``cameras`` (the first N cameras), ``faces`` (target face count of the
        subdivided tracking model, None: the sequence's own), ``joints`` (``"all"``, ``"upper"``,
        ``"none"``: the free joints), ``frames`` (tracked range 0..frames-1), ``warmup`` (tracked
        frames not timed)).
    group : dict
        Coordinates of the run in its experiment's table (e.g. ``{"noise": 20}``).
    config : tuple of str
        Tracker config overrides ``KEY=VALUE`` (as ``cuetrack track --set``), applied before
        the run's own cues and occlusion switch; part of the run's identity only when given.
    known_objects : bool
        Also track the sequence's known objects (the occluder of RBOT's ``d_occlusion``), each
        hiding what it covers of the others (``track_sequence(known_objects=True)``); part of
        the run's identity only when set.
    """

    experiment: str
    label: str
    kind: str = "track"
    preset: str | None = None
    synth: dict = field(default_factory=dict)
    variant: str | None = None
    data: str | None = None
    object_name: str | None = None
    max_frames: int | None = None
    cues: tuple = ("region", "flow", "sift")
    occlusion_detection: bool = True
    reset_on_failure: bool = False
    step: int = 1
    params: dict = field(default_factory=dict)
    group: dict = field(default_factory=dict)
    config: tuple = ()
    known_objects: bool = False

    def __post_init__(self):
        if self.kind not in ("track", "refine", "scaling"):
            raise ConfigError(
                f"expected kind 'track', 'refine' or 'scaling' for `kind`, got {self.kind!r}"
            )
        if self.preset is None and self.data is None:
            raise ConfigError(f"expected a `preset` or `data` for run {self.label!r}, got neither")
        if int(self.step) < 1:
            raise ConfigError(f"expected step >= 1 for `step`, got {self.step}")
        object.__setattr__(self, "cues", tuple(self.cues))
        object.__setattr__(self, "config", tuple(str(item) for item in self.config))

    def to_dict(self) -> dict:
        out = asdict(self)
        out["cues"] = list(self.cues)
        out["config"] = list(self.config)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> RunSpec:
        data = dict(data)
        data["cues"] = tuple(data.get("cues", ()))
        data["config"] = tuple(data.get("config", ()))
        return cls(**data)

    def computation(self) -> dict:
        """The fields that determine the result (``group`` and ``label`` excluded)."""
        out = self.to_dict()
        out.pop("group")
        out.pop("label")
        if not out["config"]:
            out.pop("config")  # runs without overrides keep the ids they had before the field
        if not out["known_objects"]:
            out.pop("known_objects")  # likewise
        return out

    def tracker_config(self):
        """The run's TrackerConfig: defaults, then :attr:`config`, cues and occlusion switch."""
        from cuetrack.tracking.run import build_config

        return replace(
            build_config(None, self.config).with_cues(self.cues),
            occlusion_detection=bool(self.occlusion_detection),
            num_threads=RUN_THREADS,
        )

    @property
    def run_id(self) -> str:
        """``<experiment>-<label>-<hash of the computation>``: a folder name, stable across runs."""
        return f"{_slug(self.experiment)}-{_slug(self.label)}-{_stable_hash(self.computation(), 8)}"

    @property
    def sequence_key(self) -> str | None:
        """Cache folder name of the synthetic sequence, None for real data."""
        if self.preset is None or self.data is not None:
            return None
        return sequence_cache_key(self.preset, self.synth)

    @property
    def cost(self) -> float:
        """Rough relative cost (for scheduling the long runs first)."""
        size = self.synth.get("size") or "640x480"
        try:
            w, h = (int(v) for v in str(size).lower().split("x"))
        except ValueError:
            w, h = 640, 480
        frames = self.synth.get("frames") or self.max_frames or 100
        frames = frames / max(1, int(self.synth.get("every") or 1)) / self.step
        if self.kind == "refine":
            frames = 0.6 * self.params.get(
                "max_num_iter", 30
            )  # a round costs about a frame's refinement
        return float(frames) * (w * h) / (640 * 480)


@dataclass
class Experiment:
    """A named experiment: its runs and how to present them.

    Attributes
    ----------
    key : str
        Short name (``"fig5"``, ``"table1"``, ``"rbot"``...).
    title : str
    paper : str
        What the paper reports (prose), shown above the table.
    runs : list of RunSpec
    available : bool
        False when a needed preset is missing (listed as not available in the report).
    note : str
    """

    key: str
    title: str
    paper: str
    runs: list
    available: bool = True
    note: str = ""


# -- scales ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scale:
    """Sizes and frame counts of a suite (``full``, ``quick`` or ``tiny``).

    ``size`` None keeps each preset's own image size; ``frames`` maps preset -> frames (None:
    the preset's default); ``subset`` keeps that many runs of each experiment (spread over
    it); ``articulated_size``, ``refine_size`` and ``rbot_size`` override ``size`` for the
    articulated presets, the Fig. 6 refinement and the RBOT-style set (None: ``size`` for the
    articulated presets, the preset's own size for the other two).

    The ``scaling_*`` fields size the ``scaling`` experiment (:func:`scaling_experiment`): frames
    per run (``scaling_frames``, frame 0 included) of which the first ``scaling_warmup`` tracked
    ones are not timed, the rigid sweeps' base size ``scaling_size``, the image sizes, camera
    counts, target face counts (None: the model's own mesh) and joint sets of the sweeps, the
    image size of the body presets (``scaling_body_size``) and whether ``running-4cam`` is in it
    (``scaling_body``). ``subset`` does not thin this experiment (a sweep needs its points).

    ``rbot_synth``: extra :func:`cuetrack.synth.write_preset` options of the synthetic
    RBOT-style set, ``(name, value)`` pairs (``cuetrack bench --degrade``: motion blur, JPEG
    compression, noise, frame-rate subsampling).
    """

    name: str
    size: str | None
    frames: dict
    thetas: tuple
    table1_noise: tuple = TABLE1_NOISE
    fig5_cues: tuple = ALL_CUE_SETS
    table1_cues: tuple = TABLE1_CUE_SETS
    refine_num_iter: int = 30
    rbot_objects: tuple = ("spot", "tea_box", "teapot", "toy_car")
    rbot_frames: int | None = None
    rbot_real_objects: int | None = None
    rbot_steps: tuple = (1, 2, 3, 4)
    rbot_size: str | None = None
    rbot_synth: tuple = ()
    subset: int | None = None
    articulated_every: tuple = (1, 3, 4, 5)
    articulated_size: str | None = None
    refine_size: str | None = None
    scaling_frames: int = 10
    scaling_warmup: int = 2
    scaling_size: str = "640x480"
    scaling_sizes: tuple = ("320x240", "640x480", "1280x960")
    scaling_cameras: tuple = (1, 2, 4)
    scaling_faces: tuple = (None, 1000, 5000, 20000, 80000)
    scaling_joints: tuple = ("none", "upper", "all")
    scaling_body_size: str = "320x240"
    scaling_body: bool = True


SCALES = {
    "full": Scale(
        "full",
        None,
        {},
        tuple(range(1, 41)),
        refine_num_iter=30,
        articulated_size="320x240",
    ),
    "quick": Scale(
        "quick",
        "320x240",
        {
            "teabox-fast": 12,
            "puncher-noise": 20,
            "stereo-noise": 16,
            "teapot-turntable": 20,
            "car-turntable": 20,
            "occluders": 20,
            "running-4cam": 10,
            "waving-2cam": 12,
        },
        (1, 5, 10, 15, 20, 25, 30, 35, 40),
        refine_num_iter=15,
        rbot_objects=("spot", "tea_box"),
        rbot_frames=24,
        rbot_real_objects=2,
        rbot_size="320x256",
        articulated_every=(5,),
        scaling_frames=6,
        scaling_warmup=1,
        scaling_size="320x240",
        scaling_sizes=("160x120", "320x240", "640x480"),
        scaling_faces=(None, 1000, 5000, 20000),
    ),
    "tiny": Scale(
        "tiny",
        "160x120",
        {
            "teabox-fast": 5,
            "puncher-noise": 5,
            "stereo-noise": 5,
            "teapot-turntable": 5,
            "car-turntable": 5,
            "occluders": 5,
            "running-4cam": 4,
            "waving-2cam": 4,
        },
        (2, 30),
        table1_noise=(0, 80),
        fig5_cues=(("region",), ("region", "flow", "sift")),
        table1_cues=(("region",),),
        refine_num_iter=4,
        rbot_objects=("spot",),
        rbot_frames=6,
        rbot_real_objects=1,
        rbot_steps=(1, 2),
        rbot_size="160x128",
        refine_size="160x120",
        subset=2,
        articulated_every=(5,),
        scaling_frames=5,
        scaling_warmup=1,
        scaling_size="160x120",
        scaling_sizes=("160x120", "320x240"),
        scaling_cameras=(1, 2),
        scaling_faces=(None, 1000),
        scaling_joints=("upper", "all"),
        scaling_body_size="160x120",
        scaling_body=False,
    ),
}


def get_scale(scale) -> Scale:
    if isinstance(scale, Scale):
        return scale
    if scale not in SCALES:
        raise ConfigError(f"expected a scale in {sorted(SCALES)} for `scale`, got {scale!r}")
    return SCALES[scale]


def available_presets() -> set:
    from cuetrack.synth import list_presets

    return {name for name, _ in list_presets()}


def _synth(scale: Scale, preset: str, seed: int = 0, **options) -> dict:
    out = {
        "seed": int(seed),
        "frames": scale.frames.get(preset),
        "size": scale.size,
        "noise": None,
        "uniform_noise": None,
        "every": 1,
        "blur": None,
        "object_name": None,
    }
    out.update(options)
    return out


# -- the paper's experiments (DESIGN §6) ----------------------------------------------------
def paper_experiments(scale="full", *, seed: int = 0) -> list[Experiment]:
    """The experiments of the paper's Section VI at a :class:`Scale` (``full``, ``quick``, ``tiny``).

    Returns
    -------
    list of Experiment
        ``fig5``, ``fig6``, ``fig7``, ``table1``, ``turntable``, ``occlusion``, the articulated
        ``table2`` / ``fig14`` (``available=False`` when their presets do not exist) and the
        run-time sweeps ``scaling``.
    """
    scale = get_scale(scale)
    experiments = []

    runs = [
        RunSpec(
            "fig5",
            cue_label(cues),
            preset="teabox-fast",
            synth=_synth(scale, "teabox-fast", seed),
            cues=cues,
            group={"cues": cue_label(cues)},
        )
        for cues in scale.fig5_cues
    ]
    experiments.append(
        Experiment(
            "fig5",
            "Fig. 5 — tea box with ~30 px motion, every cue combination (teabox-fast)",
            "Region only fails (Fig. 5e), motion-based tracking alone gives a bad pose (Fig. 5d), SIFT "
            "alone has too few keypoints (1 on the box, Fig. 5f); region + motion cues track (Fig. 5c).",
            runs,
        )
    )

    runs = []
    for kind, preset, options in (
        ("textured", "teabox-fast", {}),
        ("homogeneous", "puncher-noise", {"noise": 0.0}),
    ):
        for coarse_to_fine in (False, True):
            label = f"{kind}, coarse to fine" if coarse_to_fine else kind
            params = {"frame": 0, "max_num_iter": scale.refine_num_iter}
            if coarse_to_fine:
                params["initial_refinement"] = True
            for theta in scale.thetas:
                runs.append(
                    RunSpec(
                        "fig6",
                        f"{label} theta={theta}",
                        kind="refine",
                        preset=preset,
                        synth=_synth(scale, preset, seed, frames=2, size=scale.refine_size, **options),
                        cues=("region",),
                        params={"theta": int(theta)} | params,
                        group={"object": label, "theta": int(theta)},
                    )
                )
    experiments.append(
        Experiment(
            "fig6",
            "Fig. 6 — region-only refinement from perturbed poses",
            "Perturbing twist 0.016·(10,10,10,0.5,0.5,0.5)·θ, θ = 1..40: small perturbations are "
            "recovered, medium ones still give good poses, large ones end in local minima (the curve "
            "of the mean mesh-point error rises with θ).",
            runs,
            note="Translation part scaled to the object: the paper's translation unit is taken as "
            "1/20 of the object's diameter (1 cm for a 20 cm tea box), i.e. v = 0.008·θ·d per axis; "
            "rotation part 0.008·θ rad per axis; the twist acts in the object frame about the model's "
            "centre. Textured object: teabox-fast frame 0 (stereo); homogeneous: puncher-noise frame 0 "
            "without noise (one camera). Region cue only, solve with contour correspondences until the "
            "pose changes by less than the tracker's refinement tolerance or max_num_iter rounds. "
            "\"Coarse to fine\": the tracker's initial refinement (`--refine-initial`, not in the "
            "paper): the same rounds on images halved while the silhouette stays at least "
            "initial_refinement_min_size_px, then at full size, with the initial_refinement_* settings.",
        )
    )

    runs = [
        RunSpec(
            "fig7",
            cue_label(cues),
            preset="puncher-noise",
            synth=_synth(scale, "puncher-noise", seed),
            cues=cues,
            group={"cues": cue_label(cues)},
        )
        for cues in TABLE1_CUE_SETS
    ]
    experiments.append(
        Experiment(
            "fig7",
            "Fig. 7 — homogeneous puncher, moving camera, noise σ = 60 (puncher-noise)",
            "Motion between frames almost the size of the object: region-only pose estimation fails; "
            "with the optical-flow prediction or the SIFT prediction the puncher is tracked.",
            runs,
        )
    )

    runs = []
    for noise in scale.table1_noise:
        for cues in scale.table1_cues:
            runs.append(
                RunSpec(
                    "table1",
                    f"sigma={noise} {cue_label(cues)}",
                    preset="stereo-noise",
                    synth=_synth(scale, "stereo-noise", seed, noise=float(noise)),
                    cues=cues,
                    group={"noise": int(noise), "cues": cue_label(cues)},
                )
            )
    experiments.append(
        Experiment(
            "table1",
            "Table I — sensitivity to noise: frame where tracking fails (stereo-noise)",
            "196 frames; region: 194/115/95/85/5; region+flow: tracked/115/115/75/5; region+SIFT: "
            "tracked/110/100/25/5; all: tracked/115/115/85/5 for σ = 0/20/40/60/80.",
            runs,
        )
    )

    runs = [
        RunSpec(
            "turntable",
            "teapot",
            preset="teapot-turntable",
            synth=_synth(scale, "teapot-turntable", seed),
            group={"case": "teapot"},
        ),
        RunSpec(
            "turntable",
            "teapot 50% uniform noise",
            preset="teapot-turntable",
            synth=_synth(scale, "teapot-turntable", seed, uniform_noise=0.5),
            group={"case": "teapot-noise"},
        ),
        RunSpec(
            "turntable",
            "car",
            preset="car-turntable",
            synth=_synth(scale, "car-turntable", seed),
            group={"case": "car"},
        ),
    ]
    experiments.append(
        Experiment(
            "turntable",
            "Figs. 10–11 — turntables: mean rotation error",
            "Mean angle error 2.3° (teapot), 4.6° with 50 % of the pixels replaced by uniform noise, "
            "2° (toy car).",
            runs,
        )
    )

    runs = [
        RunSpec(
            "occlusion",
            "with occlusion detection",
            preset="occluders",
            synth=_synth(scale, "occluders", seed),
            occlusion_detection=True,
            group={"occlusion_detection": True},
        ),
        RunSpec(
            "occlusion",
            "without occlusion detection",
            preset="occluders",
            synth=_synth(scale, "occluders", seed),
            occlusion_detection=False,
            group={"occlusion_detection": False},
        ),
    ]
    experiments.append(
        Experiment(
            "occlusion",
            "Figs. 12–13 — moving occluders with and without occlusion detection (occluders)",
            "Without occlusion detection the flow of the occluders disturbs the pose; with it the "
            "teapot is tracked.",
            runs,
        )
    )

    experiments.extend(articulated_experiments(scale, seed=seed))
    if scale.subset is not None:
        for experiment in experiments:
            experiment.runs = _spread(experiment.runs, scale.subset)
    experiments.append(scaling_experiment(scale, seed=seed))
    return experiments


def _spread(runs: list, count: int) -> list:
    """``count`` runs spread over the list (first and last kept)."""
    if len(runs) <= count:
        return runs
    index = np.unique(np.round(np.linspace(0, len(runs) - 1, count)).astype(int))
    return [runs[i] for i in index]


def articulated_experiments(scale="full", *, seed: int = 0) -> list[Experiment]:
    """Table II (``running-4cam``) and Fig. 14 (``waving-2cam``), if those presets exist."""
    scale = get_scale(scale)
    presets = available_presets()
    out = []
    cue_sets = (
        ("flow",),
        ("region",),
        ("region", "sift"),
        ("region", "flow"),
        ("region", "flow", "sift"),
    )
    runs = []
    if "running-4cam" in presets:
        for every in scale.articulated_every:
            for cues in (
                cue_sets if scale.name == "full" else (("region",), ("region", "flow", "sift"))
            ):
                runs.append(
                    RunSpec(
                        "table2",
                        f"{120 // every}fps {cue_label(cues)}",
                        preset="running-4cam",
                        synth=_synth(
                            scale,
                            "running-4cam",
                            seed,
                            every=int(every),
                            size=scale.articulated_size or scale.size,
                            frames=(scale.frames.get("running-4cam") or None)
                            and scale.frames["running-4cam"] * int(every),
                        ),
                        cues=cues,
                        group={"fps": 120 // int(every), "cues": cue_label(cues)},
                    )
                )
    out.append(
        Experiment(
            "table2",
            "Table II / Fig. 17 — full body running, 4 cameras, knee and elbow angle errors",
            "Mean ± std of the knee and elbow errors (°) for all cues: 4.46±3.38 (120 fps), 4.29±3.38 "
            "(40), 4.73±3.99 (30), 5.83±4.91 (24); flow only fails (frame 30/30/33/21), region only "
            "fails at 40 fps (frame 165), 30 (118) and 24 (33).",
            runs,
            available="running-4cam" in presets,
        )
    )
    runs = []
    if "waving-2cam" in presets:
        for cues in (("region",), ("region", "flow", "sift")):
            runs.append(
                RunSpec(
                    "fig14",
                    cue_label(cues),
                    preset="waving-2cam",
                    synth=_synth(
                        scale, "waving-2cam", seed, size=scale.articulated_size or scale.size
                    ),
                    cues=cues,
                    group={"cues": cue_label(cues)},
                )
            )
    out.append(
        Experiment(
            "fig14",
            "Fig. 14 — upper body waving arms, 2 views",
            "Region only underestimates the arm motion and loses the arms; the combined system tracks.",
            runs,
            available="waving-2cam" in presets,
        )
    )
    return out


# -- run time against image size, cameras, mesh size and DOF -------------------------------
#: Cameras of the rigid preset of the scaling sweeps (``teabox-fast`` is a stereo preset).
SCALING_RIGID = ("teabox-fast", 2)


def scaling_experiment(scale="full", *, seed: int = 0) -> Experiment:
    """Run time against image size, number of cameras, mesh size and DOF (:mod:`cuetrack.eval.scaling`).

    Each run is one short tracking run (``kind="scaling"``, all cues, one core) with one
    parameter changed; ``group`` holds its ``sweep``, ``series`` and ``value``. Points that are
    the same computation in several sweeps (the base rigid run, for instance) share one run id
    and run once. The sweeps (sizes from ``scale.scaling_*``):

    - ``size``: ``teabox-fast``, camera 0, at ``scaling_sizes``;
    - ``cameras``: the first 1, 2 cameras of ``teabox-fast`` (``scaling_size``) and, with
      ``scaling_body``, the first 1, 2, 4 of ``running-4cam`` (``scaling_body_size``);
    - ``faces``: ``teabox-fast``, camera 0, its model subdivided to about ``scaling_faces``,
      tracked as given (``max_faces=0``) and, above the default ``max_faces``, also with the
      default (the tracker's simplified copy);
    - ``dof``: ``waving-2cam`` (legs still) with the free joints ``scaling_joints`` (``"none"``
      6 DOF, ``"upper"`` 20, ``"all"`` 32) on the same images, and the presets ``teabox-fast``
      (camera 0, 6 DOF), ``waving-2cam`` (upper body, 20) and ``running-4cam`` (32) at
      ``scaling_body_size``.
    """
    scale = get_scale(scale)
    presets = available_presets()
    rigid, rigid_cameras = SCALING_RIGID
    frames = int(scale.scaling_frames)
    runs = []

    def point(sweep, series, value, preset, size, cameras, faces=None, joints="all", config=()):
        label = f"{preset} {size} {cameras}cam"
        if faces is not None:
            label += f" {faces}faces"
        if joints != "all":
            label += f" joints={joints}"
        if config:
            label += " " + " ".join(config)
        runs.append(
            RunSpec(
                "scaling",
                label,
                kind="scaling",
                preset=preset,
                synth=_synth(scale, preset, seed, frames=frames, size=size),
                config=tuple(config),
                params={
                    "cameras": int(cameras),
                    "faces": faces,
                    "joints": joints,
                    "frames": frames,
                    "warmup": int(scale.scaling_warmup),
                },
                group={"sweep": sweep, "series": series, "value": value},
            )
        )

    base = scale.scaling_size
    for size in scale.scaling_sizes:
        point("size", f"{rigid}, 1 camera", size, rigid, size, 1)
    for count in scale.scaling_cameras:
        if count <= rigid_cameras:
            point("cameras", f"{rigid} (rigid, {base})", count, rigid, base, count)
    body = scale.scaling_body_size
    if scale.scaling_body and "running-4cam" in presets:
        for count in scale.scaling_cameras:
            point("cameras", f"running-4cam (body, {body})", count, "running-4cam", body, count)
    # the mesh as given (``max_faces`` 0), and where it has more faces than the default
    # ``max_faces``, the tracker's simplified copy
    from cuetrack.tracking.config import TrackerConfig

    cap = TrackerConfig().max_faces
    for faces in scale.scaling_faces:
        point("faces", f"{rigid}, 1 camera, {base}", faces or "model", rigid, base, 1, faces=faces,
              config=("max_faces=0",))
        if faces is not None and faces > cap:
            point("faces", f"{rigid}, 1 camera, {base}, simplified to max_faces", faces, rigid, base, 1,
                  faces=faces)
    if "waving-2cam" in presets:
        for joints in scale.scaling_joints:
            point(
                "dof",
                f"waving-2cam, joints frozen ({body})",
                joints,
                "waving-2cam",
                body,
                2,
                joints=joints,
            )
    series = f"presets ({body})"
    point("dof", series, "rigid", rigid, body, 1)
    if "waving-2cam" in presets:
        point("dof", series, "upper body", "waving-2cam", body, 2, joints="upper")
    if scale.scaling_body and "running-4cam" in presets:
        point("dof", series, "full body", "running-4cam", body, 4)
    return Experiment(
        "scaling",
        "Scaling — ms per frame against image size, cameras, mesh size and DOF",
        "The paper reports no run-time measurements; these sweeps time this implementation.",
        runs,
        note="Mesh size: the rendered images stay the same, only the tracking model is split into "
        "n² triangles per face (the same surface), tracked as given (`max_faces=0`); the "
        "'simplified to max_faces' series is the default, which tracks a mesh of more faces "
        "than `max_faces` with a simplified copy. Cameras: the first N cameras of each preset. "
        "DOF: waving-2cam keeps its legs still, so freezing the leg joints (20 DOF) loses nothing; "
        "with every joint frozen (6 DOF) the rigid model cannot follow the arms. The presets series "
        "changes cameras and mesh with the DOF.",
    )


# -- RBOT ----------------------------------------------------------------------------------
def _rbot_objects_in(root: Path) -> list[str]:
    if (root / "frames").is_dir():
        return [root.name]
    return (
        sorted(p.name for p in root.iterdir() if (p / "frames").is_dir()) if root.is_dir() else []
    )


#: The RBOT-protocol row of ``d_occlusion`` tracked with its occluder as a known object.
MODELLED_OCCLUSION = "d_occlusion_modelled"


def _rbot_runs(variants, occluder_known: bool) -> list[tuple[str, bool]]:
    """(variant folder, known_objects) of the RBOT-protocol runs: every variant as it is, and
    ``d_occlusion`` once more with its occluder tracked alongside where its model is known."""
    out = [(v, False) for v in variants]
    if occluder_known and "d_occlusion" in variants:
        out.append(("d_occlusion", True))
    return out


def rbot_experiments(scale="full", *, data=None, seed: int = 0) -> list[Experiment]:
    """The RBOT protocol on the synthetic ``rbot-style`` set, or on a real RBOT dataset at ``data``.

    One run per object × variant × frame step S (``scale.rbot_steps``), each tracked with all
    cues and ``reset_on_failure=True``; ``d_occlusion`` also with its occluder tracked alongside
    (:data:`MODELLED_OCCLUSION`, where the occluder's model and poses are known).
    """
    from cuetrack.io.rbot import RBOT_VARIANTS

    scale = get_scale(scale)
    runs = []
    if data is not None:
        root = Path(data)
        if (root / "frames").is_dir():
            roots, objects = [root.parent], [root.name]
        else:
            roots, objects = [root], _rbot_objects_in(root)
        if not objects:
            raise InputError(
                f"expected an RBOT dataset (object folders with frames/) at {root}, got none"
            )
        if scale.rbot_real_objects is not None:
            objects = objects[: scale.rbot_real_objects]
        for name in objects:
            frames_dir = roots[0] / name / "frames"
            variants = [v for v in RBOT_VARIANTS if (frames_dir / f"{v}0000.png").exists()]
            occluder_known = all(
                (roots[0] / name / f).is_file() or (roots[0] / f).is_file()
                for f in ("squirrel_small.obj", "poses_second.txt")
            )
            for variant, known in _rbot_runs(variants, occluder_known):
                for step in scale.rbot_steps:
                    group_variant = MODELLED_OCCLUSION if known else variant
                    runs.append(
                        RunSpec(
                            "rbot",
                            f"{name} {group_variant} S={step}",
                            data=str(roots[0].resolve()),
                            object_name=name,
                            variant=variant,
                            max_frames=scale.rbot_frames,
                            reset_on_failure=True,
                            step=int(step),
                            group={"object": name, "variant": group_variant, "step": int(step)},
                            known_objects=known,
                        )
                    )
        source = f"the RBOT dataset at {root}"
    else:
        from cuetrack.synth.objects import object_labels

        for name, label in zip(scale.rbot_objects, object_labels(scale.rbot_objects)):
            synth = _synth(
                scale,
                "rbot-style",
                seed,
                frames=scale.rbot_frames,
                size=scale.rbot_size,
                object_name=name,
                **dict(scale.rbot_synth),
            )
            for variant, known in _rbot_runs(RBOT_VARIANTS, True):
                for step in scale.rbot_steps:
                    group_variant = MODELLED_OCCLUSION if known else variant
                    runs.append(
                        RunSpec(
                            "rbot",
                            f"{label} {group_variant} S={step}",
                            preset="rbot-style",
                            synth=synth,
                            variant=variant,
                            reset_on_failure=True,
                            step=int(step),
                            group={"object": label, "variant": group_variant, "step": int(step)},
                            known_objects=known,
                        )
                    )
        source = "the synthetic rbot-style set (cuetrack.synth preset)"
        if scale.rbot_size:
            source += f" at {scale.rbot_size}"
        if scale.rbot_synth:
            source += ", written with " + ", ".join(f"{k} = {v}" for k, v in scale.rbot_synth)
    return [
        Experiment(
            "rbot",
            "RBOT protocol — success rate per object and variant",
            f"Data: {source}. Success: rotation error < 5° and translation error < 5 cm; after a "
            "failure the tracker restarts from the ground truth (Tjaden et al.). Frame step S: every "
            f"S-th frame is tracked. {MODELLED_OCCLUSION}: d_occlusion with its occluder tracked "
            "alongside as a known object, started at its true pose and restarted where it fails "
            "(the 'modeled' occlusion runs of SRT3D's RBOT evaluation; cuetrack.tracking.multi); the other rows find "
            "the occluder from the object's appearance alone. The paper itself reports no RBOT numbers.",
            runs,
        )
    ]


# -- BOP ------------------------------------------------------------------------------------
def bop_experiments(scale="full", *, data=None, seed: int = 0) -> list[Experiment]:
    """Tracking through BOP scenes: every object (instance) annotated in a scene's first image, started at
    its true pose there and tracked through the scene with all cues, never reset (the protocol of
    the YCB-Video tracking evaluations); ADD and ADD-S AUC per object.

    ``data``: a BOP dataset root (its ``test/`` scenes), a split folder or one scene. The
    ``quick`` and ``tiny`` scales keep the first ``rbot_frames`` images and ``rbot_real_objects``
    runs. Scenes with several objects add the experiment ``bop_known``: each object tracked with
    the others as known objects (``RunSpec.known_objects``).
    """
    from cuetrack.io.bop import bop_scenes, objects_in_first_image

    scale = get_scale(scale)
    if data is None:
        raise InputError("expected a BOP dataset, split or scene folder for the bop suite (--data), got none")
    root = Path(data)
    scenes = bop_scenes(root)
    if not scenes:
        raise InputError(f"expected BOP scenes (folders with scene_camera.json) at {root} or {root / 'test'}, got none")
    runs, together, skipped = [], [], []
    for scene in scenes:
        if not (scene / "scene_gt.json").is_file():
            skipped.append(scene.name)  # ground truth withheld: nothing to start from or compare with
            continue
        annotated = objects_in_first_image(scene)
        for object_id, instance in annotated:
            name = f"{object_id}:{instance}" if instance else str(object_id)
            for known, out in ((False, runs), (True, together)):
                if known and len(annotated) < 2:
                    continue
                out.append(
                    RunSpec(
                        "bop_known" if known else "bop",
                        f"{scene.parent.name}/{scene.name} obj {name}" + (" with the others" if known else ""),
                        data=str(scene.resolve()),
                        object_name=name,
                        max_frames=scale.rbot_frames,
                        group={"scene": f"{scene.parent.name}/{scene.name}", "object": object_id},
                        known_objects=known,
                    )
                )
    if scale.rbot_real_objects is not None:
        runs = runs[: scale.rbot_real_objects]
        together = together[: scale.rbot_real_objects]
    joint = [
        Experiment(
            "bop_known",
            "BOP scenes — every object tracked with the others as known occluders",
            "The runs above in the scenes with several objects, each object tracked together with the "
            "others annotated in the first image (each started at its true pose there, never reset), "
            "every one hiding what it covers of the others (cuetrack.tracking.multi; not in the paper). "
            "The same measures.",
            together,
        )
    ] if together else []
    return [
        Experiment(
            "bop",
            "BOP scenes — ADD and ADD-S AUC per object",
            f"Data: the BOP scenes at {root}. Each object annotated in a scene's first image starts "
            "at its true pose there and is tracked through the scene with all cues, never reset. "
            "ADD: mean distance of the model's vertices at the estimated and the true pose; ADD-S: "
            "to the nearest vertex (symmetric objects); AUC: area under the accuracy curve for "
            "thresholds 0-10 cm (YCB-Video convention), over the frames after the first, pooled "
            "over an object's scenes. The paper itself reports no BOP numbers."
            + (f" Scenes without scene_gt.json left out: {', '.join(skipped)}." if skipped else ""),
            runs,
        )
    ] + joint


# -- sequences ------------------------------------------------------------------------------
class SteppedSequence:
    """Every ``step``-th frame of a sequence, renumbered 0, 1, 2, ... (RBOT's frame step S).

    Offers what :func:`cuetrack.tracking.run.track_sequence` uses: ``model``, ``cameras``,
    ``num_frames``, ``images``, ``gt_poses``, ``initial_pose``, ``name``, ``fps``, ``path``,
    ``known_objects``.
    """

    def __init__(self, base, step: int):
        if int(step) < 1:
            raise ConfigError(f"expected step >= 1 for `step`, got {step}")
        self.base = base
        self.step = int(step)
        self.num_frames = -(-int(base.num_frames) // self.step)
        self.cameras = base.cameras
        self.name = f"{base.name}-S{self.step}"
        self.fps = float(getattr(base, "fps", 30.0)) / self.step
        self.path = base.path
        self._gt = None

    @property
    def model(self):
        return self.base.model

    def images(self, frame: int, grey: bool = False):
        return self.base.images(int(frame) * self.step, grey=grey)

    def mask(self, frame: int, camera=0):
        return self.base.mask(int(frame) * self.step, camera)

    @property
    def gt_poses(self):
        if self._gt is None:
            gt = self.base.gt_poses
            if gt:
                self._gt = {
                    i: gt[i * self.step] for i in range(self.num_frames) if i * self.step in gt
                }
        return self._gt

    @property
    def initial_pose(self):
        return self.base.initial_pose

    @property
    def known_objects(self):
        """The base's known objects with their poses renumbered like the frames."""
        from cuetrack.io.sequence import KnownObject

        return [
            KnownObject(o.name, o.role, o.model,
                        {i: o.poses[i * self.step] for i in range(self.num_frames) if i * self.step in o.poses})
            for o in getattr(self.base, "known_objects", [])
        ]


def _lock(path: Path):
    """An exclusive lock file (fcntl where available); returns the open handle or None."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return None
    handle = open(path, "a+")
    fcntl.flock(handle, fcntl.LOCK_EX)
    return handle


#: Version of the written sequence folders in the cache key (2: with the occluders' models
#: and poses, ``objects/``), so that caches written before are not reused.
SEQUENCE_LAYOUT = 2


def sequence_cache_key(preset: str, synth: dict) -> str:
    """The cache folder name of a synthesised preset: its name and a hash of its options and
    of :data:`SEQUENCE_LAYOUT`."""
    return f"{_slug(preset)}-{_stable_hash({'preset': preset, 'layout': SEQUENCE_LAYOUT, **synth})}"


def prepare_sequence(preset: str, synth: dict, cache_dir) -> str:
    """Synthesise a preset once into ``<cache_dir>/<key>/`` and return that folder.

    A finished folder is reused; writing happens in a temporary folder that is renamed when
    complete, under a lock, so concurrent callers (Dask workers) wait for one writer.
    """
    from cuetrack.synth import write_preset

    key = sequence_cache_key(preset, synth)
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    final = cache_dir / key
    if (final / "synth.json").exists():
        return str(final)
    handle = _lock(cache_dir / f".{key}.lock")
    try:
        if (final / "synth.json").exists():
            return str(final)
        if final.exists():  # a folder without its marker: an interrupted old layout
            shutil.rmtree(final)
        limit_threads()
        start = time.perf_counter()
        temporary = cache_dir / f".{key}.tmp-{uuid.uuid4().hex[:8]}"
        options = {k: v for k, v in synth.items() if v is not None}
        write_preset(preset, temporary, progress=False, **options)
        (temporary / "synth.json").write_text(
            json.dumps(
                {
                    "preset": preset,
                    "options": synth,
                    "wall_s": round(time.perf_counter() - start, 3),
                },
                indent=2,
            )
        )
        os.replace(temporary, final)
        return str(final)
    finally:
        if handle is not None:
            handle.close()


def open_run_sequence(spec: RunSpec, sequence_dir=None):
    """The sequence a run tracks (stepped by ``spec.step``)."""
    from cuetrack.io.bop import is_bop_scene, open_bop
    from cuetrack.io.sequence import open_sequence

    if spec.data is not None and is_bop_scene(spec.data):
        sequence = open_bop(spec.data, spec.object_name, num_frames=spec.max_frames)
    elif spec.data is not None:
        from cuetrack.io.rbot import import_rbot

        sequence = import_rbot(
            spec.data,
            object_name=spec.object_name,
            variant=spec.variant or "a_regular",
            frames=spec.max_frames,
        )
    else:
        if sequence_dir is None:
            raise InputError(f"expected a sequence folder for run {spec.label!r}, got None")
        folder = Path(sequence_dir) / spec.variant if spec.variant else Path(sequence_dir)
        sequence = open_sequence(folder)
    return SteppedSequence(sequence, spec.step) if spec.step > 1 else sequence


# -- execution ------------------------------------------------------------------------------
def limit_threads(num_threads: int = 1) -> None:
    """Keep OpenCV, BLAS and numba to ``num_threads`` threads in this process.

    Environment variables only reach libraries loaded later (numba's thread pool, used only by
    parallel kernels, reads ``NUMBA_NUM_THREADS`` when it starts); OpenCV is limited directly,
    BLAS through threadpoolctl when it is installed.
    """
    for key in THREAD_ENV:
        os.environ[key] = str(num_threads)
    try:
        import cv2

        cv2.setNumThreads(int(num_threads))
    except Exception:  # pragma: no cover - OpenCV always present in the package
        pass
    try:
        import threadpoolctl

        threadpoolctl.threadpool_limits(int(num_threads))
    except ImportError:
        pass


def run_dir_of(spec: RunSpec, out_dir) -> Path:
    return Path(out_dir) / "runs" / spec.run_id


def load_result(spec: RunSpec, out_dir) -> dict | None:
    """The stored result of a finished run, or None."""
    path = run_dir_of(spec, out_dir) / "result.json"
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        return None


def _clean(value):
    """JSON-friendly copy: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def _write_json_atomic(path: Path, data: dict) -> None:
    temporary = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}")
    temporary.write_text(json.dumps(_clean(data), indent=1))
    os.replace(temporary, path)


def run_task(spec, out_dir, cache_dir=None, sequence_dir=None) -> dict:
    """Execute one run (a Dask task or a plain call) and return its result dict.

    Parameters
    ----------
    spec : RunSpec or dict
    out_dir : path-like
        The suite folder; the run writes ``<out_dir>/runs/<run id>/``.
    cache_dir : path-like or None
        Sequence cache (default ``<out_dir>/cache``).
    sequence_dir : str or None
        The prepared sequence (:func:`prepare_sequence`); prepared here when None.

    Returns
    -------
    dict
        See the module docstring; ``result.json`` in the run folder holds the same. An exception
        is written to ``error.json`` and raised again (so that a scheduler can retry the run).
    """
    limit_threads()
    spec = spec if isinstance(spec, RunSpec) else RunSpec.from_dict(spec)
    out_dir = Path(out_dir)
    cache_dir = Path(cache_dir) if cache_dir is not None else out_dir / "cache"
    run_dir = run_dir_of(spec, out_dir)
    existing = load_result(spec, out_dir)
    if existing is not None:
        return existing
    if run_dir.exists():
        shutil.rmtree(run_dir)  # an unfinished attempt: start it again from scratch
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "spec.json").write_text(json.dumps(spec.to_dict(), indent=1))
    start = time.perf_counter()
    try:
        if spec.data is None and sequence_dir is None:
            sequence_dir = prepare_sequence(spec.preset, spec.synth, cache_dir)
        if spec.kind == "refine":
            result = _refine_run(spec, run_dir, sequence_dir)
        elif spec.kind == "scaling":
            result = _scaling_run(spec, run_dir, sequence_dir)
        else:
            result = _track_run(spec, run_dir, sequence_dir)
    except BaseException as exc:
        _write_json_atomic(
            run_dir / "error.json",
            {
                "run_id": spec.run_id,
                "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(),
            },
        )
        raise
    result.update(
        {
            "run_id": spec.run_id,
            "experiment": spec.experiment,
            "label": spec.label,
            "kind": spec.kind,
            "group": spec.group,
            "spec": spec.to_dict(),
            "sequence_dir": str(sequence_dir) if sequence_dir else None,
            "wall_s": round(time.perf_counter() - start, 3),
            "host": os.uname().nodename if hasattr(os, "uname") else "",
            "pid": os.getpid(),
        }
    )
    result = _clean(result)
    _write_json_atomic(run_dir / "result.json", result)
    return result


def _read_jsonl(path: Path) -> list[dict]:
    out = []
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        if line.strip():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return out


def diagnostics_timings(path) -> dict:
    """Medians from ``diagnostics.jsonl``: ms per frame, ms per stage, lost and failed frames."""
    records = [r for r in _read_jsonl(Path(path)) if r.get("status") != "initial"]
    frame_ms = [
        r["ms_per_frame"]
        for r in records
        if isinstance(r.get("ms_per_frame"), (int, float)) and r.get("status") != "bad_frame"
    ]
    stages: dict = {}
    for r in records:
        for k, v in (r.get("timings_ms") or {}).items():
            if isinstance(v, (int, float)):
                stages.setdefault(k, []).append(float(v))
    return {
        "ms_per_frame_median": float(np.median(frame_ms)) if frame_ms else None,
        "stage_ms_median": {k: float(np.median(v)) for k, v in stages.items()},
        "num_lost": sum(1 for r in records if r.get("status") == "lost"),
        "num_failed": sum(1 for r in records if r.get("failed")),
        "num_tracked": len(records),
    }


def _track_run(spec: RunSpec, run_dir: Path, sequence_dir) -> dict:
    from cuetrack.eval.metrics import evaluate, refinement_start_poses
    from cuetrack.io.sequence import read_poses_jsonl
    from cuetrack.tracking.run import track_sequence

    sequence = open_run_sequence(spec, sequence_dir)
    config = spec.tracker_config()
    track_sequence(
        sequence,
        run_dir,
        config,
        reset_on_failure=spec.reset_on_failure,
        overlays=False,
        progress=False,
        known_objects=spec.known_objects,
    )
    gt = sequence.gt_poses
    model, cameras = sequence.model, list(sequence.cameras)
    evaluation = evaluate(
        read_poses_jsonl(run_dir / "poses.jsonl"),
        gt,
        model,
        cameras,
        sequence=sequence.name,
        run=str(run_dir),
        frames=sorted(gt),
        start_poses=refinement_start_poses(run_dir / "diagnostics.jsonl", model.tree.joint_names)
        or None,
    )
    errors = evaluation.errors
    summary = evaluation.summary
    timings = diagnostics_timings(run_dir / "diagnostics.jsonl")
    num_frames = int(sequence.num_frames)
    failure = evaluation.failure_frame
    result = {
        "sequence": sequence.name,
        "num_frames": num_frames,
        "num_cameras": len(cameras),
        "image_size": [int(cameras[0].width), int(cameras[0].height)],
        "failure_frame": failure,
        "failure_reason": evaluation.failure_reason,
        "frames_tracked": (failure if failure is not None else num_frames) - 1,
        "rotation_deg_mean": summary["rotation_deg"]["mean"],
        "rotation_deg_median": summary["rotation_deg"]["median"],
        "translation_mm_mean": summary["translation_mm"]["mean"],
        "translation_mm_median": summary["translation_mm"]["median"],
        "vertex_mm_mean": summary["vertex_mm"]["mean"],
        "iou_mean": (summary.get("iou") or {}).get("mean"),
        "closest_mm_mean": (summary.get("closest_mm") or {}).get("mean"),
        **(summary.get("accuracy") or {}),
        "success_rate": evaluation.success_rate,
        "refinement_start": summary.get("refinement_start"),
        "diameter_mm": errors.diameter_mm,
        "curves": {
            "frames": errors.frames.tolist(),
            "rotation_deg": errors.rotation_deg.tolist(),
            "translation_mm": errors.translation_mm.tolist(),
            "vertex_mm": errors.vertex_mm.tolist(),
            "closest_mm": errors.closest_mm.tolist() if errors.closest_mm is not None else None,
        },
        **timings,
    }
    if errors.joint_deg is not None:
        names = list(errors.joint_names)
        picked = [j for j, n in enumerate(names) if re.search(r"knee|elbow", n)]
        if picked:
            values = errors.joint_deg[:, picked]
            values = values[np.isfinite(values)]
            result["knee_elbow_deg_mean"] = float(values.mean()) if values.size else None
            result["knee_elbow_deg_std"] = float(values.std()) if values.size else None
        result["joint_deg_mean"] = summary.get("all_joints_deg", {}).get("mean")
    return result


def _scaling_run(spec: RunSpec, run_dir: Path, sequence_dir) -> dict:
    """One scaling point: track the first ``frames`` frames with the edited model and cameras."""
    from cuetrack.eval.scaling import (
        freeze_joints,
        joint_set,
        subdivide_model,
        subdivisions_for,
        with_model,
    )
    from cuetrack.tracking.run import track_sequence

    params = spec.params
    sequence = open_run_sequence(spec, sequence_dir)
    cameras = int(params.get("cameras") or len(sequence.cameras))
    if not 1 <= cameras <= len(sequence.cameras):
        raise ConfigError(
            f"expected 1..{len(sequence.cameras)} cameras for `cameras` of run {spec.label!r}, "
            f"got {cameras}"
        )
    if cameras < len(sequence.cameras):
        sequence = sequence.select_cameras([c.name for c in sequence.cameras][:cameras])
    model = sequence.model
    model = freeze_joints(model, joint_set(model, params.get("joints") or "all"))
    subdivisions = subdivisions_for(len(model.faces), params.get("faces"))
    model = subdivide_model(model, subdivisions)
    if model is not sequence.model:
        sequence = with_model(sequence, model)
    frames = min(int(params.get("frames") or sequence.num_frames), sequence.num_frames)
    warmup = int(params.get("warmup", 1))
    config = spec.tracker_config()
    track_sequence(sequence, run_dir, config, frames=(0, frames), overlays=False, progress=False)
    records = _read_jsonl(run_dir / "diagnostics.jsonl")
    initial = next((r for r in records if r.get("status") == "initial"), {})
    records = [r for r in records if r.get("status") != "initial"]
    timed = [r for r in records[warmup:] if r.get("status") != "bad_frame"]
    frame_ms = [float(r["ms_per_frame"]) for r in timed if "ms_per_frame" in r]
    stages: dict = {}
    for r in timed:
        for k, v in (r.get("timings_ms") or {}).items():
            if isinstance(v, (int, float)):
                stages.setdefault(k, []).append(float(v))
    last = records[-1] if records else {}
    camera = sequence.cameras[0]
    return {
        "sequence": sequence.name,
        "num_frames": frames,
        "frames_tracked": len(records),
        "frames_timed": len(frame_ms),
        "warmup": warmup,
        "num_cameras": len(sequence.cameras),
        "image_size": [int(camera.width), int(camera.height)],
        "pixels": int(camera.width) * int(camera.height),
        # faces the tracker rendered (its simplified copy where the model has more than max_faces)
        "num_faces": int(initial.get("model_simplified", {}).get("faces", len(model.faces))),
        "source_faces": len(model.faces),
        "num_vertices": int(initial.get("model_simplified", {}).get("vertices", len(model.vertices))),
        "subdivisions": subdivisions,
        "joints": params.get("joints") or "all",
        "dof": 6 + int(model.tree.num_joints),
        "ms_per_frame_median": float(np.median(frame_ms)) if frame_ms else None,
        "stage_ms_median": {k: float(np.median(v)) for k, v in stages.items()},
        "frame_ms": frame_ms,
        "refinements_mean": float(np.mean([r.get("refinement_iterations", 0) for r in timed]))
        if timed
        else None,
        "num_lost": sum(1 for r in records if r.get("status") == "lost"),
        "rotation_deg_last": last.get("rotation_error_deg"),
        "translation_mm_last": last.get("translation_error_mm"),
    }


# -- Fig. 6: refinement from perturbed poses ------------------------------------------------
def perturbation_twist(theta: float, diameter: float) -> np.ndarray:
    """The paper's perturbing twist 0.016·(10, 10, 10, 0.5, 0.5, 0.5)·θ, translation first.

    The translation part is scaled to the object: the paper's translation unit is taken as
    1/20 of the object's diameter (1 cm for a 20 cm object), so each translation component is
    0.016·10·θ·d/20 = 0.008·θ·d metres; each rotation component is 0.008·θ radians.

    Parameters
    ----------
    theta : float
        The paper's θ (1..40).
    diameter : float
        Object diameter d, metres.

    Returns
    -------
    (6,) float
        ``(v, omega)``.
    """
    unit = float(diameter) / 20.0
    return 0.016 * float(theta) * np.array([10 * unit, 10 * unit, 10 * unit, 0.5, 0.5, 0.5])


def perturbed_pose(pose, theta: float, model):
    """``pose`` moved by :func:`perturbation_twist` in the object frame about the model's centre."""
    from cuetrack.geometry.chain import Pose
    from cuetrack.geometry.twist import exp_twist

    center = np.eye(4)
    center[:3, 3] = np.asarray(model.center, dtype=np.float64)
    motion = center @ exp_twist(perturbation_twist(theta, model.diameter)) @ np.linalg.inv(center)
    return Pose(np.asarray(pose.object2world) @ motion, np.array(pose.joint_angles, copy=True))


def _vertex_error_mm(model, a, b) -> float:
    return 1e3 * float(
        np.linalg.norm(model.posed_vertices(a) - model.posed_vertices(b), axis=1).mean()
    )


def _refine_run(spec: RunSpec, run_dir: Path, sequence_dir) -> dict:
    """Fig. 6: region-only refinement of one frame, starting from the perturbed true pose
    (:func:`cuetrack.tracking.refine.refine_pose` at full size, the tracker's tolerance; with
    ``params["initial_refinement"]`` the tracker's coarse-to-fine initial refinement)."""
    from cuetrack.eval.metrics import rotation_error_deg
    from cuetrack.tracking.refine import refine_initial_pose, refine_pose

    sequence = open_run_sequence(spec, sequence_dir)
    frame = int(spec.params.get("frame", 0))
    theta = float(spec.params["theta"])
    max_num_iter = int(spec.params.get("max_num_iter", 30))
    model, cameras = sequence.model, list(sequence.cameras)
    images = sequence.images(frame)
    truth = sequence.gt_poses[frame]
    config = spec.tracker_config()

    def errors(p):
        return (
            _vertex_error_mm(model, p, truth),
            rotation_error_deg(p.object2world[:3, :3], truth.object2world[:3, :3]),
            1e3 * float(np.linalg.norm(p.object2world[:3, 3] - truth.object2world[:3, 3])),
        )

    start = perturbed_pose(truth, theta, model)
    initial = errors(start)
    if spec.params.get("initial_refinement"):
        refined = refine_initial_pose(model, cameras, images, start, config)
    else:
        refined = refine_pose(model, cameras, images, start, config, max_rounds=max_num_iter)
    pose = refined.pose
    curve = [initial[0]] + [errors(p)[0] for p in refined.poses]
    iteration_ms = refined.round_ms
    stop_reason = "max_num_iter" if refined.stop_reason == "max_rounds" else refined.stop_reason
    final = errors(pose)
    with (run_dir / "poses.jsonl").open("w") as handle:
        for name, p in (("initial", start), ("final", pose)):
            handle.write(
                json.dumps(
                    {
                        "frame": frame,
                        "stage": name,
                        "T_world_object": np.asarray(p.object2world).tolist(),
                    }
                )
                + "\n"
            )
    return {
        "sequence": getattr(sequence, "name", ""),
        "theta": theta,
        "twist": perturbation_twist(theta, model.diameter).tolist(),
        "diameter_mm": 1e3 * float(model.diameter),
        "initial_vertex_mm": initial[0],
        "initial_rotation_deg": initial[1],
        "initial_translation_mm": initial[2],
        "final_vertex_mm": final[0],
        "final_rotation_deg": final[1],
        "final_translation_mm": final[2],
        "num_iter": len(curve) - 1,
        "stop_reason": stop_reason,
        "curves": {"vertex_mm": curve},
        "ms_per_iteration_median": float(np.median(iteration_ms)) if iteration_ms else None,
        "num_cameras": len(cameras),
        "image_size": [int(cameras[0].width), int(cameras[0].height)],
    }
