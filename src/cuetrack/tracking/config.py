"""Tracker configuration: cue switches and one nested config per stage.

A YAML config file maps onto :class:`TrackerConfig` 1:1 (see ``cuetrack track --print-config``
for every key with its default). Defaults follow the paper; where the paper is silent, the
choice and its measurement are documented on the field.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields, replace

import numpy as np

from cuetrack.cues.chain_search import ChainSearchConfig
from cuetrack.cues.colour_occlusion import ColourOcclusionConfig
from cuetrack.cues.flow import FlowConfig
from cuetrack.cues.impulse_noise import ImpulseNoiseConfig
from cuetrack.cues.occlusion import OcclusionConfig
from cuetrack.cues.region import RegionConfig
from cuetrack.cues.sift import SiftConfig
from cuetrack.errors import ConfigError
from cuetrack.fusion import FusionConfig
from cuetrack.solver import SolverConfig

CUES = ("region", "flow", "sift")


#: Lower bounds of TrackerConfig's numeric settings (inclusive, or exclusive for those in
#: ``_EXCLUSIVE_BOUNDS``); settings not listed need only be finite.
_LOWER_BOUNDS = {
    "max_refinement_iter": 1, "refinement_tol": 0.0, "roi_margin_px": 0,
    "flow_boundary_margin_px": 0.0, "flow_max_points": 1, "sift_boundary_margin_px": 0.0,
    "sift_min_matches_per_camera": 0, "min_sift_for_flow_guess": 0, "flow_levels_with_guess": 1,
    "outlier_threshold_px": 0.0, "region_window_relative": 0.0,
    "occlusion_contour_margin_px": 0.0, "num_threads": 0, "lost_agreement_threshold": 0.0,
    "refinement_keep_best_min_rounds": 0, "refinement_keep_best_long_rounds": 0, "max_faces": 0,
    "small_object_size_px": 0.0, "small_object_max_upsample": 1.0, "small_object_max_noise": 0.0,
}
_EXCLUSIVE_BOUNDS = ("refinement_tol", "outlier_threshold_px")
_UPPER_BOUNDS = {"lost_agreement_threshold": 1.0}


@dataclass(frozen=True, kw_only=True)
class TrackerConfig:
    """Everything the tracker needs besides the model and the cameras.

    Parameters
    ----------
    cues : tuple of str
        Any of ``"region"``, ``"flow"``, ``"sift"`` (paper Tables I-II combine them).
    occlusion_detection : bool
        Appearance-model occlusion detection (III-C) for the motion cues.
    max_refinement_iter : int
        Upper bound on render -> level set -> match -> solve rounds per frame (step 5). Most
        frames stop after 2-4 rounds (``refinement_tol``); the bound matters where the
        prediction left the pose far off. Default 16: against 8, the RBOT-style set (4 objects
        x 4 variants, 640x512, 40 frames) went from 95.8 / 92.4 / 88.5 / 78.5 % to
        95.4 / 92.4 / 88.9 / 81.9 % at S = 1 / 2 / 3 / 4 (noisy variant at S = 4: 69 -> 81 %).
        24 against 16 (100 frames, after the colour occlusion test): 65 against 63 failed frames
        over S = 1-4 on the development set, 186 against 186 on the held-out objects.
    refinement_tol : float
        Stop refining when the vertex motion of one round is below this fraction of the
        model's diameter: the mean over the vertices of a rigid model; for an articulated model
        the largest over its segments of the mean over the segment's vertices
        (:func:`cuetrack.tracking.refine.largest_segment_motion`; a forearm still moving by a
        centimetre moves a body's vertices by a millimetre on average). Default 0.002 (0.4 mm
        on a 20 cm object, 3.4 mm on a body): against 0.0005, the mean
        rotation errors of five sequences (teapot and car turntables, teabox-fast, stereo-noise
        sigma 60, rbot-style) moved by -0.2..+0.06 deg, 15-20 % less time per frame; one camera
        rarely settles below 0.0005 (teabox-fast: 6.4 of at most 8 rounds). On the Table II
        analogue (all cues, 640x480, with restarts) the per-segment measure instead of the
        body's mean took the refinement from 1.1 to 2.4 rounds per frame at 24 fps (+0.1 s);
        together with ``chain_search.retarget_flow`` and ``articulated_min_part_width_px``,
        which the extra rounds called for, the knee and elbow error went from 0.85 / 1.08 /
        1.15 / 1.19 to 0.78 / 0.83 / 1.03 / 1.12 deg at 120 / 40 / 30 / 24 fps (the tracker's
        Notes have the steps).
    refinement_extrapolate : bool
        Also stop when the next round is predicted to move less than ``refinement_tol``: with
        the vertex motions d1, d2 of the last two rounds and d2 below twice the tolerance, the
        refinement converges about linearly, so the next round would move about d2 * d2 / d1.
        Saves the round that would only confirm convergence: region only on stereo-noise
        (one camera, 640x480), 2.64 -> 2.21 rounds and 47 -> 39 ms per frame; all cues on
        teabox-fast 2.4 -> 2.3 rounds (no measurable time). Off by
        default: the RBOT-style set (4 objects x 4 variants, 100 frames) went from
        97.2 / 96.0 / 92.8 / 88.8 % to 97.6 / 95.6 / 92.8 / 87.5 % at S = 1 / 2 / 3 / 4
        (without the cap of twice the tolerance: 96.9 / 95.4 / 92.0 / 84.9 %); measured again
        with the noise-adaptive smoothing: 97.3 / 96.2 / 93.6 / 89.1 -> 97.3 / 95.8 / 92.4 / 88.0 %.
    initial_refinement : bool
        Refine the pose given to :meth:`Tracker.start` on the first frame with the region cue
        alone, coarse to fine (:func:`cuetrack.tracking.refine.refine_initial_pose`; not in the
        paper) before tracking starts, for a
        hand-set or detector pose that is only roughly right; the first frame's densities are
        then learnt at the refined pose. Needs the region cue; the diagnostics of the first
        frame say what the refinement did (``initial_refinement``). Default False: the given
        pose is taken as exact, as in the paper (and the RBOT protocol, which starts from the
        truth). ``cuetrack track --refine-initial`` switches it on. The paper's one-scale
        refinement from the same pose runs too and wins when it agrees with the image at least
        as well: from the true pose of frame 0 of the RBOT-style objects the coarse scales alone
        moved the teapot (100 px, thin spout and handle) 18 % and the tea box 6.8 % of the
        diameter away; with it the four end 0.05-0.85 % off. Measured: on RBOT's real demo
        frame (``benchmarks/bench_real_rbot.py``) from RBOT's hand-set squirrel pose, 15 deg and
        45 mm (mean vertex) off, to a silhouette IoU of 0.98 (0.2-0.5 s); from
        starts a further 5 deg and 10 mm off in random directions 20 of 20 end at the same pose
        (one scale, as in the paper: 5 of 20), 10 deg and 20 mm: 19 of 20 (one scale: 0). Fig.
        6 (``benchmarks/bench_fig6.py``, 640x480): within 1 % of the diameter up to θ = 20 on
        the tea box (0.45-0.47 %; one scale: θ = 2) and up to θ = 30 on the homogeneous puncher
        (0.59-0.86 %; one scale: θ = 5, where it reaches 0.4 %). A body is harder: waving-2cam
        (640x480, two cameras, 26 joints), six starts with every joint off by a random 5 or 10
        deg (std) and the root by 2-3 deg and 20-30 mm: five end 3-17 mm (mean vertex) and
        2-3 deg (mean joint) off (one of them after the search below, 13 refinements, 25 s),
        one stays 44 mm and 10 deg off with an IoU of 0.954, just above the search's
        threshold (the right poses: 0.96-0.975).
    initial_refinement_min_size_px : float
        The initial refinement runs coarse to fine on images scaled by 1/2^k, ..., 1/2, 1,
        halving while the object's silhouette at the given pose (square root of its area, the
        smallest over the cameras) stays at least this many pixels
        (:func:`cuetrack.tracking.refine.pyramid_scales`); default 24.
    initial_refinement_rounds : int
        Most rounds per scale of the initial refinement; default 30.
    initial_refinement_tol : float
        A scale s of the initial refinement ends when a round moves the vertices by less than
        this fraction of the diameter divided by s on average; default 5e-4 (``refinement_tol``
        / 4: this runs once, so it can afford to settle). Against the same tolerance at every
        scale (both without the search below): on the squirrel from RBOT's start 65 -> 32 rounds
        to the same pose; from 20 starts
        10 deg / 20 mm off 16 instead of 17 successes in 38 instead of 66 rounds; Fig. 6 at
        θ ≤ 20 0.45-0.47 % of the diameter instead of 0.46-0.53 % (tea box, θ ≤ 15) and
        0.59-0.86 % instead of 0.84-0.94 % (puncher), in about half the rounds.
    initial_refinement_density_margin : float
        ``region.initial_density_margin`` during the initial refinement (each scale's first
        densities come from a silhouette that is off by the pose error; pixels within this
        many density windows of its contour are left out); default 2.
    initial_refinement_search_deg : float
        When the initial refinement ends with its segmentation agreeing with its silhouette by
        less than ``initial_refinement_search_below`` (IoU), it is run again from the given
        pose turned by ± this many degrees about each axis of the first camera (and moved,
        ``initial_refinement_search_shift``), and the result that agrees best is kept; 0
        leaves the turned starts out. Default 10. Measured with the shifts below: on the
        squirrel the wrong results of starts 10 deg / 20 mm off ended at IoU 0.92-0.95, the
        right ones at 0.98 or more; 19 of those 20 starts end at the reference pose (turns only:
        18; no search: 16), at 3.8 refinements per start on average (at most 14, 7.6 s). The
        paper suite's Fig. 6 (θ = 1-40): within 1 % of the diameter up to θ = 29 on the tea
        box (no search: 15) and θ = 31 on the puncher (28; θ = 14: 1.006 %).
    initial_refinement_search_shift : float
        The search also starts from the given pose moved by ± this fraction of the model's
        diameter along each camera axis; 0 leaves these starts out (with
        ``initial_refinement_search_deg`` 0 too, no search). Default 0.15: the tea box of Fig. 6 at
        θ = 20 (28 % of the diameter off) converged from the start moved by 0.15 diameters
        down the image (0.5 %, IoU 0.993) and from no other start.
    initial_refinement_search_below : float
        IoU below which the initial refinement searches; default 0.95.
    initial_refinement_search_gain : float
        A search result replaces the given start's only when its IoU is higher by at least
        this; default 0.03. On the RBOT-style tea box in front of a coffee cup (frame 0 from
        the true pose) a search start ended 15 % of the diameter off at IoU 0.971, 0.032 above
        the given start's result; there the paper's one-scale result (0.85 %, IoU 0.981) is
        kept before any search. On the squirrel the right results beat the wrong ones by
        0.034-0.06.
    roi_margin_px : int
        Margin around the projected model for every region of interest.
    max_faces : int
        A rigid model with more triangles is tracked with a copy simplified to about this many
        (:func:`cuetrack.model.mesh.simplified_model`: quadric edge collapse, same model frame);
        0 tracks the mesh as given. Not in the paper. Every stage that renders the model pays
        for each triangle, however small it projects. Spot (2 cameras, stereo-noise at sigma 0,
        196 frames, all cues) with its mesh split into 374 784 faces (the same surface), two
        runs each: 427 / 329 ms per frame as given, 219 / 187 ms simplified to the default (its
        5 856-face original: 206 / 251 ms); mean rotation error 0.66 -> 0.67 deg (original 0.64),
        0.75 mm each. To 10 000 faces: 223 / 170 ms, 0.69 deg, 0.84 mm. The simplification runs
        once, when the tracker is built (1.5 s for those 374 784 faces). Default 25 000, above
        every mesh shipped or used in the paper and RBOT experiments (the largest, the real
        sequence's bottle, has 20 950 faces; the scaling sweep's 80 000-face point tracks the
        mesh both as given and simplified); articulated models are never simplified.
    region_grey : bool
        Feed grey instead of colour images to the region cue.
    flow_sampling : str
        ``"pixels"``: flow correspondences at a grid of silhouette pixels with the surface point the
        renderer gives each (independent of the mesh's tessellation); ``"vertices"``: at the visible
        vertices, as in the paper; ``"auto"``: pixels for rigid models, vertices for articulated ones
        (running-4cam 320x240, 16 frames, all cues: knee/elbow error 0.60/6.45 deg with vertices,
        1.11/8.62 with pixels; rigid teabox-fast: pixels removed the 3-5 px contour bias of vertex flow).
    articulated_flow_smoothness : float
        The flow's smoothness weight alpha for articulated models; 0 uses ``flow.smoothness_weight``
        as for rigid ones. A body's motion discontinuities lie inside its region (an arm swinging
        in front of the torso), where a large alpha makes the fast part take on the slow part's
        motion; the paper also smooths less for bodies (robust, alpha = 50). See the tracker's
        Notes for measurements.
    articulated_flow_boundary_data_px : float
        ``flow.boundary_data_px`` for articulated models (the tracker's rigid default is 4);
        default 0, the data term kept up to the edge. A limb's flow is solved on its own thin
        part of the silhouette, whose edges carry most of what a weakly textured limb shows:
        with 4, the flow of an arm swinging 14.5 px in one step (running-4cam at 24 fps) was
        11.3 instead of 3.5 px off (``test_seeded_group_flows_reach_a_fast_arm``).
    flow_boundary_margin_px : float
        Pixel samples keep at least this distance from the silhouette contour, where the flow mixes
        object and background motion (measured: errors of 3-5 px within 5 px of the contour, 0.1-0.2 px
        beyond 15 px, on ``teabox-fast``); per segment at most half its deepest interior distance, so
        thin parts keep samples.
    flow_max_points : int
        About this many pixel samples per camera.
    sift_transfer : str
        ``"pixels"``: a match p -> p' takes the surface point at round(p) (Fig. 3 at pixel scale);
        ``"vertices"``: the nearest projected visible vertex, as in the paper.
    sift_boundary_margin_px : float
        With ``sift_transfer="pixels"``, SIFT keypoints of frame t closer than this to the
        silhouette's contour give no correspondence: their descriptors see the background too,
        and where the background stays still they lag behind the object. See the tracker's
        Notes for measurements.
    sift_keyframe : bool
        Rigid models: also match the first frame's SIFT keypoints (with their surface points)
        into every new frame, PnP-RANSAC filtered, as extra SIFT correspondences that do not
        drift. Not in the paper. Mean rotation error off -> on, all cues: rbot-style spot regular
        1.87 -> 1.60 deg, dynamic light 3.07 -> 2.67, stereo-noise sigma 20 0.90 -> 0.55, sigma 60
        0.94 -> 0.67, occluders (40 frames) 1.95 -> 1.66, teabox-fast 320x240 1.58 -> 1.55, teapot
        turntable 3.68 -> 3.62.
    sift_search_motion : tuple
        ``(factor, minimum)``: SIFT searches frame ``t+1`` in the object's box of frame ``t``
        grown by ``minimum + factor * m`` pixels (at most ``sift.roi_margin_px``), where ``m`` is
        how far the corners of the object's box moved in the last frame (the object keeps its
        speed). A camera whose narrowed search gives fewer than half its last frame's matches
        (or fewer than ``min_sift_for_flow_guess``) is searched again with the full margin.
        Not in the paper; ``(0, sift.roi_margin_px)`` always searches the full margin. Most of
        the cost of SIFT is the pyramid and descriptors of the search region.
    sift_min_matches_per_camera : int
        A camera's SIFT matches are used only when there are at least this many (fewer escape the
        cue's RANSAC check; on ``occluders`` two such matches wrecked a prediction).
    min_sift_for_flow_guess : int
        With at least this many SIFT matches, their pose seeds the optical flow (the projected
        model motion is the flow's initial value). Not in the paper; it extends the flow's reach
        to motions beyond its coarse-to-fine capture range.
    articulated_sift_guess : bool
        Whether SIFT's pose seeds the flow for articulated models too. Off by default: a body's
        few dozen matches per view leave most joints undetermined, and the flow, started from
        that pose with a shallow pyramid, does not get back. Measured on running-4cam at 24 fps
        (640x480, 4 cameras, all cues, one step from the true pose, frames 1-8): mean joint /
        knee+elbow error 6.1 / 9.1 deg with the seed, 3.0 / 4.0 without (flow alone: 3.0 / 4.2);
        at 120 fps (frames 2, 6, ..., 58) 0.44 / 0.48 with it, 0.42 / 0.45 without.
    flow_translation_search : float
        Rigid models, when no SIFT pose seeds the flow: the object's image translation, found by
        template matching (:func:`cuetrack.cues.flow.translation_search`) within this many times
        sqrt(silhouette area) pixels, seeds it instead (a constant initial flow, then
        ``flow_levels_with_guess`` levels). 0 switches it off. Not in the paper; it extends the
        flow's reach where SIFT finds nothing (homogeneous objects), see Notes of the tracker.
    flow_translation_search_colour : bool
        That template matching compares colour frames in colour (grey frames as they are),
        where the object and what lies behind it can have the same grey values. Default True;
        False matches the grey values. Measured in the tracker's Notes ("Translation search in
        colour").
    flow_levels_with_guess : int
        Pyramid levels of the flow when it starts from the SIFT pose's projected motion (measured on
        teabox-fast 320x240: the full pyramid left 11.7 px median error from an exact start, 3 levels
        0.10 px).
    outlier_threshold_px : float
        Motion correspondences whose reprojection error after the prediction exceeds
        max(this, median + 3 robust sigmas) are dropped and the pose re-solved (the paper does this
        for SIFT; here it applies to flow too).
    region : RegionConfig
        Colour channels only (``texture=False``) by default: with the structure-tensor channels the
        segmentation's bias at colour-ambiguous stretches of the contour doubled the pose error
        (teabox-fast 1.75 -> 0.61 deg mean, stereo-noise sigma 20 1.84 -> 0.91 deg, teapot turntable
        4.2 -> 3.7 deg / 12.7 -> 2.8 mm, all cues). Colour as CIELAB (``color_space="lab"``), the
        paper's "gray value and color": the channels are modelled as independent (Eq. 12), and RGB's
        three channels all carry the brightness, so RGB counts a brightness difference three times
        and a chroma difference weakly. See ``region_window_relative`` for what it changed.
        Noise-adaptive pre-smoothing of the region features (``denoise_per_grey_level=0.015``:
        a Gaussian of 0.8 px under an estimated noise of 55 grey values, none below 20, so none
        on clean images, where the estimate is about the quantisation level). Under heavy noise
        the per-pixel likelihoods of Eq. 12 scatter the contour by pixels, and the pose drifts
        along the directions a silhouette constrains weakly. Mean rotation error, off -> 0.015
        (0.025): puncher-noise (sigma 60, Fig. 7, all cues) lost from frame 5, 22.7 -> 2.84 deg
        (2.48), tracked to the end; stereo-noise region only at sigma 40 / 60 / 80: 10.4 / 36.1
        / 22.7 -> 1.59 / 1.91 / 9.57 deg; all cues 0.52 / 0.65 / 0.83 -> 0.54 / 0.71 / 0.94 deg
        (0.025: 0.84 / 1.05 at sigma 60 / 80); sigma 20 (estimate below 20) unchanged. RBOT-style
        set, noisy variant (sigma 25 after a 1 px blur: estimate 23, 0.34 px), success at S = 1 /
        2 / 3 / 4: 99.7 / 98.0 / 93.2 / 84.4 -> 99.5 / 98.0 / 93.2 / 84.4 %; the clean variants
        are unchanged. Measured again after the colour occlusion test, noisy variant, failed
        frames over S = 1-4 (development set / held-out objects): 17 / 85 at 0.015, 15 / 87 at
        0.04 (the banana 30 -> 18, the bottle 39 -> 54), 19 / 104 at 0.07.
    region_previous_densities : str
        What the refinement's region steps do with the previous frame's densities, whose
        ``region.num_iter_previous`` level-set iterations begin a new frame (Section IV-A: they
        let the contour "capture the new position of the object boundary", assuming the
        densities smooth enough to hold for the displaced regions). The densities of Eq. (12)
        are local, and ours (window rho = ``region_window_relative``, 6.8 px on a 640x480 tea
        box against the paper's 12) are learnt where the object was: after a large predicted
        motion the object's densities sit beside the predicted silhouette, and the first
        iterations pull the contour off a prediction that was already right.
        ``"always"``: the previous frame's densities as they are (the paper).
        ``"moved"`` (default; not in the paper): the object's densities (p1) are first moved by
        the predicted motion of the silhouette's centroid in each camera, the background's
        (p2) stay (:meth:`RegionDensities.with_inside_moved`); without a predicted motion this
        is ``"always"``. ``"unmoved"``: the iterations are left out wherever the motion cues
        moved the pose, the densities estimated at once at the predicted silhouette.
        Measured against ``"always"`` (all cues, one run per sequence): the first round's
        segmentation on teabox-fast (320x240, frames 1-6) IoU 0.936 -> 0.980 with the true
        silhouette ("unmoved" 0.984); rounds per frame 2.9 -> 1.9 on teabox-fast (640x480, one
        camera, 15 frames), 1.90 -> 1.39 on the Fig. 5 run (60 frames, 2 cameras, 0.31 -> 0.29
        deg). ``cuetrack bench --suite paper`` (234 runs): stereo-noise sigma = 0 / 20 / 40 / 60
        / 80 0.65 / 0.38 / 0.54 / 0.78 / 1.06 -> 0.50 / 0.36 / 0.51 / 0.72 / 1.10 deg (region +
        SIFT at sigma 80: 1.52 -> 2.00); teapot turntable clean / 50 % noise 1.25 / 2.81 -> 1.23
        / 2.59; occluders without occlusion detection 6.25 -> 1.12 deg; Table II (320x240)
        knee and elbow 1.55 / 1.59 / 1.86 / 1.68 -> 1.32 / 1.56 / 1.79 / 1.70 deg at 120 / 40 /
        30 / 24 fps; the car, puncher, occluders with detection and Fig. 6 unchanged (within 0.02 deg).
        running-4cam (640x480) 0.85 / 0.72 / 0.78 / 0.88 -> 0.79 / 0.71 / 0.75 / 0.79 deg.
        RBOT-style set (100 frames), mean success at S = 1 / 2 / 3 / 4: 98.3 / 97.2 / 95.1 /
        89.6 -> 98.2 / 97.1 / 94.9 / 89.3 %, rounds 3.38 -> 3.31 (its objects turn more than
        they move). ``"unmoved"`` there: 98.3 / 96.9 / 94.1 / 85.7 % (noisy variant at S = 4:
        87.5 -> 79.2): where the prediction is off, the densities estimated at its silhouette
        mix object and background, and the iterations that found the boundary are gone.
    region_window_relative : float
        The Gaussian window rho of the local densities (Eq. 12) as a fraction of the silhouette's
        size sqrt(area) in pixels; 0 keeps ``region.window_sigma`` fixed. Default 0.05 (rho = 6.8 px
        for a 640x480 view of the tea box, sqrt(area) = 136 px; the paper's 12 px corresponds to
        0.09). Measured with CIELAB against the earlier RGB and 0.09, all cues, mean rotation error:
        stereo-noise sigma 0 / 40 / 60 / 80 1.27 / 1.66 / 1.67 / 1.69 -> 0.66 / 0.57 / 0.76 / 0.85
        deg, teabox-fast 0.57 -> 0.30, toy car 0.33 -> 0.28, occluders 1.17 -> 0.78, teapot with 50 %
        uniform noise 16.2 -> 8.2; worse: teapot 1.15 -> 1.60, puncher sigma 60 loses track at
        frame 8 instead of 10. RBOT-style set, 40 frames, success at S = 1 / 2 / 3 / 4:
        95.2 / 92.4 / 87.0 / 84.0 -> 96.0 / 92.4 / 90.4 / 83.3 %. CIELAB with 0.09 gave
        95.7 / 92.8 / 90.4 / 85.4 % there but 1.95 deg on the teapot and 16.3 deg with noise; RGB
        with 0.05 gave 81.2 % at S = 4. Smaller windows are more accurate where they hold and
        lose the object more often: 0.035 (with ``region_window_range_px`` (2, 24)) against
        0.05, stereo-noise at 640x480 (one camera, 30 frames) all cues 1.00 -> 0.54 deg mean,
        region only 1.51 -> 0.76 (0.025: 0.50 and 0.73), teabox-fast 0.24 -> 0.22 deg but 0.76
        -> 1.03 mm; RBOT-style set (100 frames, after the colour occlusion test), failed frames
        over S = 1-4, 63 -> 76 (development) and 186 -> 212 (held-out objects).
    region_window_range_px : tuple
        Bounds (low, high) of the scaled rho in pixels.
    occlusion_masks_contour : bool
        Leave out contour correspondences where the occlusion detector (at the predicted pose in
        the new frame) finds the object hidden: there the segmented contour is the occluder's.
        Not in the paper, which applies r(x) to the motion cues only. The detection runs once
        per frame: running it again at each refinement round's pose (adding what it finds) took
        the RBOT-style set (100 frames) at S = 1 / 2 / 3 / 4 from 90.2 / 86.7 / 81.1 / 72.9 to
        87.6 / 84.7 / 81.8 / 75.0 % on the occlusion variant and from 87.5 to 82.3 % on the
        noisy one at S = 4, so it is not done.
    occlusion_contour_margin_px : float
        The occluded area is grown by this before masking contour pixels. Default 4. With 10
        the occluders preset (2 cameras, 120 frames) tracked without a failure frame (4: over
        the limits at frame 24, 38 mm off, the contour under the occluder carrying the model
        along; measured before ``refinement_keep_best_min_rounds``) and a mean vertex error of 0.88 instead of 1.35 mm; but on the RBOT-style set
        (100 frames) the success rates at S = 1 / 2 / 3 / 4 went from 90.2 / 86.7 / 81.1 / 72.9
        to 89.6 / 89.3 / 83.3 / 71.9 % (occlusion variant), 100 -> 94.8 % (regular, S = 4) and
        94.7 / 87.5 -> 90.9 / 78.1 % (noisy, S = 3 / 4), presumably where the detector fires
        without an occluder and the larger mask drops more of the contour (not traced).
    occlusion_by_colour : bool
        Add the colour test of :mod:`cuetrack.cues.colour_occlusion` to the appearance model's
        detection, wherever that runs (r(x) for the motion cues, ``occlusion_masks_contour``,
        ``occlusion_masks_motion``): silhouette pixels whose colour is likelier under the
        surroundings' histogram in the current frame than under the object's, learnt over the
        frames where the pixels were found unoccluded. Rigid models only. Not in the paper.
        Default True; measured in the tracker's Notes ("Occluders found by colour"). Bodies,
        which have no occluder but themselves, keep the appearance model alone: with both
        settings on them, running-4cam-dark (320x240, all cues, restarted after failures) gave
        2.05 ± 2.93 deg (2 failures) / 3.61 ± 9.80 deg (3 failures) at 120 / 24 fps against
        2.45 ± 3.86 (2) / 3.57 ± 6.14 (2) without.
    occlusion_masks_motion : bool
        With the region cue: flow and SIFT correspondences whose pixel in the new frame lies
        where the detection at the prediction (as masked for the contour) finds the object
        hidden are left out of the refinement, and the prediction is solved again from itself
        without them. A flow that followed an occluder moving over the object ends on the
        occluder; r(x) of Eq. (7) only knows what was hidden in the previous frame. Rigid
        models only. Not in the paper. Default True; measured with ``occlusion_by_colour``.
    colour_occlusion : ColourOcclusionConfig
        The colour test's parameters.
    occlusion_masks_segmentation : bool
        Also hand the occluded area (as masked for the contour) to the segmentation: there the
        level set sees no region term, so its contour follows the shape prior, and the densities
        count those pixels as outside (``RegionCue.step``'s ``occluded``). Without it the
        segmentation gives an occluder to the background and the smooth matching of Eq. 15
        spreads that pull to the unmasked contour nearby (a rendered square half under a bar:
        median correspondence length on its open side 0.49 -> 0.10 px, see the region tests).
        Not in the paper. Default False: on the occluders preset it lowered the median vertex
        error (0.58 -> 0.41 mm) but left frames 72 and 118 25 mm off; on the RBOT-style set
        (100 frames) at S = 1 / 2 / 3 / 4 it took the occlusion variant from 90.2 / 86.7 / 81.1
        / 72.9 to 86.9 / 87.2 / 77.3 / 59.4 %, the noisy one from 99.5 / 98.5 / 94.7 / 87.5 to
        99.0 / 97.4 / 90.2 / 82.3 % and the regular one at S = 4 from 100 to 96.9 % (where the
        detector fires without an occluder, the contour there is no longer corrected).
    motion_model : float
        How much of the last frame's motion the next frame starts with: 0 starts at the last pose
        (the paper), 1 extrapolates the last motion at constant velocity (root motion in the
        object's frame, joint angles linearly, clipped to the limits). The extrapolated pose is
        the start of the SIFT and prediction solves, seeds the flow (its projected motion is the
        flow's initial value) where SIFT gives no pose, and starts the refinement where no motion
        cue runs. Every cue underestimates a motion it has to find (the level set stays near its
        start, the smoothed flow and SIFT blobs lag on thin fast parts), so starting near the new
        pose leaves them only the change of velocity. Not in the paper; the velocity is forgotten
        after a (re)start, a skipped frame and a lost frame. Rigid models only (articulated ones
        use ``articulated_motion_model``; rigid ones tracked by the region cue alone
        ``region_only_motion_model``). Default 0: it cost the RBOT-style set at large frame
        steps (see the tracker's Notes).
    region_only_motion_model : float
        ``motion_model`` for a rigid model tracked without a motion cue (no flow, no SIFT),
        whose refinement would otherwise start at the last pose and have to find the whole
        motion with the level set, a pixel or so per iteration. Not in the paper (which starts
        region-only tracking at the last pose). Default 1. Measured, region alone, 0 -> 1:
        Table I (stereo-noise, 2 cameras, 196 frames) at σ = 0 / 20 / 40 / 60 / 80 failed at
        - / 190 / 188 / 146 / 145, now tracked to the end at every σ; mean rotation error 0.92
        / 1.39 / 1.74 / 1.85 / 11.0 -> 0.63 / 0.47 / 0.67 / 0.86 / 1.04 deg; refinement rounds
        per frame 3.8 / 6.3 / 7.0 / 7.1 / 6.7 -> 2.0 / 2.0 / 2.1 / 2.3 / 2.5. RBOT-style
        development set (4 objects x 4 variants, S = 1-4, restarted after failures) 1164 -> 834
        failed frames (no variant and step worse by more than 2), rounds 11.6 -> 8.1 per frame;
        the held-out objects (duck, fuze bottle, banana, squirrel) 1479 -> 1103 (12.1 -> 9.0
        rounds; only the occlusion variant at S = 1 worse, 143 -> 149);
        teabox-fast and puncher-noise (Figs. 5, 7) still fail at frame 1, where no velocity is
        known yet. Time, one camera, runs alternated in one process on a quiet machine:
        stereo-noise's first 30 frames 26.2 / 26.5 -> 22.4 / 21.5 ms per frame median (2.62 ->
        2.00 rounds; the extrapolated pose needs a render the last pose had), its first 60
        frames 35.3 -> 22.5 ms median and 87-92 -> 36-38 ms of CPU per frame on average (6.45
        -> 2.55 rounds: the motion grows). What it costs: the
        noise of a velocity estimate and a drift of the region cue's own are carried on as
        well. On stereo-noise at 320x240 (the first 16 frames, as in ``cuetrack bench --suite
        paper --quick``) σ = 60 / 80 gave 1.84 / 2.42 deg before and 2.22 deg / lost at frame
        13 now. In ``bench_real_m3t.py``'s static scene (two real frames alternated, 12 steps)
        region alone slid the shampoo bottle up to 7.7 mm from its start before and up to 11.8
        mm now (6.1 -> 1.6 mm at the end); a gate that skipped the extrapolation where the last
        motion turned back on the one before did not catch it (the slide keeps its direction)
        and was dropped; ``region_only_motion_smoothing`` has a remedy that costs more.
    region_only_motion_smoothing : float
        The velocity ``region_only_motion_model`` extrapolates: an exponential average of the
        frames' motions (twist coordinates), the newest weighted by this; 1 takes the last
        frame's motion alone. Default 1. Measured with 0.5: stereo-noise at 320x240 (above) σ
        = 60 / 80 2.09 / 2.45 deg, tracked to the end; Table I at 640x480 within 0.02 deg of
        1 (0.63 / 0.49 / 0.68 / 0.85 / 1.04 deg, 2.1-2.6 rounds); the static M3T scene up to
        10.1 mm (3.0 at the end); but the RBOT-style development set, whose motion turns within
        a few frames, 834 -> 944 failed frames (9.2 rounds per frame instead of 8.1).
    articulated_motion_model : float
        ``motion_model`` for articulated models. Default 1: every cue lags a limb's swing by a
        similar fraction from frame to frame (one step from the true pose, the right shoulder's
        swing of 5.6 deg per frame came out 1.3 deg short), and constant-velocity extrapolation
        removes most of that lag before it adds up; see the tracker's Notes for the measurements.
    articulated_flow_groups : {"none", "chains", "segments"}
        Articulated models: ``"none"`` computes one optical flow over the whole silhouette;
        ``"chains"`` (default) one per group of segments (the core, and each chain hanging from it:
        head, arms, legs; :func:`cuetrack.tracking.tracker.flow_groups`), each smoothed only within
        its own pixels of frame t's render, so the smoothness does not carry the torso's motion into
        a swinging arm (the motion discontinuities the paper's robust smoothness is for);
        ``"segments"`` one per segment. Vertices sample their own group's flow (whatever
        ``flow_sampling`` says). Not in the paper. One step from the true pose (running-4cam,
        640x480, 4 cameras, all cues, frames 2, 6, ..., 58): mean joint / knee+elbow error 0.415 /
        0.450 -> 0.390 / 0.345 deg; the right shoulder's lag on its swing (frames 30-41, flow only)
        0.97 -> 0.62 deg per frame. A thin limb's own mask vanishes at the flow pyramid's coarse
        levels, which shortens the flow's reach on large motions: see
        ``articulated_flow_group_seed``; tracking measurements in the tracker's Notes.
    articulated_flow_group_seed : bool
        With ``articulated_flow_groups`` other than ``"none"``: one flow over the whole silhouette
        is computed first and each group's flow starts from it; groups too small for a flow of
        their own sample it. Default True: a thin limb's own mask vanishes at the coarse levels
        of its pyramid, so its own flow misses large motions. Not in the paper. One step of 5
        frames (24 fps) from the true pose (running-4cam, 640x480, 4 cameras, flow only): the
        arms' flow found 19 % of their motion (median 19 px) on its own, 50 % with one flow over
        the whole silhouette (``"none"``), 63 % seeded; over 1 frame, seeded and unseeded agree
        (knee+elbow error 0.202 deg seeded, 0.206 unseeded). It costs one more flow per camera and frame: full
        body, 4 views at 640x480, 0.43 -> 0.56-0.62 s per frame. Tracking measurements in the
        tracker's Notes.
    articulated_chain_search : bool
        Articulated models with the flow cue: after the motion cues' prediction, each limb's
        joint angles are searched photometrically (:mod:`cuetrack.cues.chain_search`, not in
        the paper) from the prediction, the constant-velocity extrapolation and the last
        frame's angles. A limb whose search result agrees better with frame t+1 than the
        prediction and moves it by more than ``chain_search.min_shift_px`` replaces it there,
        and the limb's SIFT matches are left out of the refinement; its flow correspondences
        (the motion the search replaced) are moved to the searched pose
        (``chain_search.retarget_flow``). Default True. Measured on the Table II analogue
        (640x480, 4 cameras, all cues, restarted after every failed frame): 3 / 12 / 14 / 17
        failures at 120 / 40 / 30 / 24 fps -> 0 / 0 / 0 / 0, mean knee+elbow error 1.46 / 3.17
        / 4.99 / 6.20 -> 0.85 / 1.08 / 1.15 / 1.19 deg (0.78 / 0.83 / 1.03 / 1.12 with the later
        body defaults, ``refinement_tol``); 0.64 -> 1.10 s per frame at 24 fps. The tracker's
        Notes have the variants.
    articulated_prior_relative_curvature : bool
        Articulated models use ``RegionConfig.prior_relative_curvature`` (the level set's
        curvature term measured relative to the shape prior's curvature). Default True: with the
        absolute curvature the contour-length term retracts the tips of thin limbs, and the
        refinement bent the elbows by 0.7 deg per frame (one step from the true pose, frames
        38-49, left and right elbow: refinement added +0.71 / +0.76 deg to the prediction's
        error; relative: +0.24 / +0.14). On rigid objects it did not help: RBOT-style set,
        success at S = 1 / 2 / 3 / 4, 97.2 / 96.0 / 92.8 / 88.8 % -> 97.1 / 95.1 / 93.0 / 86.4 %.
    articulated_min_part_width_px : float
        Articulated models leave out the contour pixels of parts of the projected silhouette
        narrower than this (``RegionConfig.min_part_width_px``, the larger of the two applies).
        Default 3: where a limb is only a few pixels wide the level set cannot follow it, its
        contour correspondences shorten it, and with the rounds that the per-segment
        ``refinement_tol`` allows the elbow then bent away by 1-2 deg per round. Measured with
        ``bench_table2.py`` (all cues, 180 frames): at 320x240, 0 -> 3 -> 5 px, mean knee+elbow
        error at 40 / 30 / 24 fps 1.67 / 2.46 / 2.26 -> 1.82 / 1.93 / 2.02 -> 1.78 / 1.84 /
        lost at 40 (120 fps: an elbow lost at frame 90 with each); 8 frames at 200x150 in two
        views (the test suite's sequence), elbows 12.8 -> 3.0 deg.
    articulated_region_method : str
        ``RegionConfig.method`` for articulated models: ``"level_set"`` (default) or
        ``"lines"``; ``""`` takes ``region.method``. Rigid models use ``region.method``. The
        contour lines were measured on bodies only briefly (running-4cam, two cameras,
        320x240, all cues): at 40 fps (12 frames) knee / elbow / joint position error 1.09 deg /
        2.62 deg / 5.1 mm with the level set against 0.53 deg / 3.00 deg / 4.5 mm; at 24 fps (14
        frames) 0.76 / 7.96 / 6.6 against 0.63 / 7.01 / 8.4. The Table II analogue and the
        limb-specific settings (``articulated_*``) were measured with the level set, which
        bodies keep.
    articulated_stop_when_motion_grows : bool
        Articulated models: from the third refinement round of a frame on, a round that moves
        some segment more than the round before (``largest_segment_motion``) is discarded and
        the refinement stops. A converging refinement moves less each round; one that moves
        more is being carried along, as by a level set that follows a thin limb through its
        shape prior onto background of the limb's own darkness (at 320x240 a forearm slid
        away by 1.2-1.8 cm in each of 16 rounds). Default True (tracker Notes, "Rounds that
        move more"). Not for rigid objects: there it took the RBOT-style set (4 objects x 4
        variants, 100 frames) at S = 3 / 4 from 100 / 98.5 / 94.7 / 81.1 % and 100 / 95.8 /
        87.5 / 72.9 % to 99.2 / 97.7 / 90.2 / 81.1 % and 95.8 / 91.7 / 74.0 / 63.5 % (regular,
        dynamic light, noisy, occlusion; S = 1 unchanged, at S = 2 noisy 98.5 -> 97.4 %); the
        same numbers when limited to frames where the occlusion detector found occluded pixels.
    arbitrate_predictions : bool
        Not in the paper. When the motion cues' prediction fails its consistency check (median
        residual above half of ``outlier_threshold_px``), keep it anyway if its silhouettes
        explain the new images better than the last pose's, by object and background colour
        histograms of the previous frame (:mod:`cuetrack.cues.colour_model`). False: always
        fall back to the last pose, which guards against motion cues that followed an
        occluder but gives up the motion cues in noisy frames with large motion.
    flow_second_pass : {"never", "unseeded", "always"}
        Rigid models: once the motion cues' prediction is accepted, compute the flow again,
        started from the prediction's model flow (one pyramid level) and smoothed about it
        (``FlowConfig.smooth_about_initial`` for this pass), and solve the prediction again
        with it and the SIFT matches. The new prediction is kept if it passes the same
        consistency check and its silhouettes explain the new images at least as well as the
        first's (the colour histograms of ``arbitrate_predictions``). ``"unseeded"`` (default)
        does it only where the first flow did not start from a SIFT pose; ``"always"`` also
        where it did (RBOT-style set: 107 against 108 failed frames, for one more flow in every
        frame). Not in the paper: the flow's smoothness shrinks the rotation (tracker Notes,
        "The flow's rotation lag").
    num_threads : int
        Threads over cameras for rendering, region, flow and SIFT (0: one per camera up to the
        number of cores; 1: sequential).
    small_object_size_px : float
        A camera in which the object at the start pose is smaller than this
        (square root of its silhouette's area, pixels) is tracked on its images upsampled
        (bicubic) by ``small_object_size_px / size``, at most ``small_object_max_upsample``,
        its intrinsics scaled to match (:meth:`Tracker.start`; the scale stays for the run, the
        poses and the result's renders are the given cameras'; pixel quantities in the
        diagnostics are the working cameras', whose scales the start frame's diagnostics list
        as ``working_scale``). 0 switches it off. Not in the paper. Default 100: a small
        silhouette loses accuracy faster than its pixels alone explain (the level set's
        one-pixel steps and smoothed step, the matching on a quarter-resolution grid, the
        flow's and SIFT's pixel scales), and tracking the same object on upsampled images
        gets much of it back. Stereo-noise at 320x240 (one camera, 30 frames, the spot about
        68 px across), mean rotation error as given -> 100 px (-> 140): all cues 4.54 -> 1.87
        (1.51) deg, region only 15.4 -> 5.5 deg; at 640x480, as given, 1.00 and 1.51 deg. The
        RBOT-style sets at half size (``cuetrack bench --suite rbot --size 320x256``, objects
        36-95 px across), failed frames over S = 1-4, as given -> 100 px: development objects
        191 -> 135 (occlusion variant 126 -> 82, regular and dynamic light 21 -> 9, the teapot
        112 -> 74; the 95 px tea box, below the smallest factor, as given), held-out objects
        461 -> 361 (the banana 174 -> 132, the bottle 203 -> 161), both with the noisy variants
        kept as given; upsampled too (``small_object_max_noise``), 119 and 295. At full size
        (640x512, only the 72 px banana is upsampled): development set unchanged, 63, held-out
        objects 186 -> 183, 170 with the noisy variant.
        Factors below 1.25 are not applied: they only resample the images, and the 99.8 px
        teapot, upsampled by 1.002, lost 13 more frames (63 -> 76). M3T's real frames
        (``bench_real_m3t.py``, the 46 px prism): all cues 1.9 deg / 5.0 mm -> 0.47 deg / 2.1
        mm from M3T's result, region only 17.2 deg / 117 mm -> 3.9 deg / 36.5 mm. A threshold
        of 140 px did as well at half size (131 failed frames, the noisy variants and the tea
        box upsampled too) but upsampled the 100 px teapot at full size, 63 -> 70 failed
        frames (its occlusion variant 13 -> 18). ``cuetrack bench --suite paper --quick``
        (320x240, 12-20 frames, rigid experiments, the noisy ones kept as given), as given ->
        100 px: Table I sigma = 0, region only lost at frame 15 -> tracked (1.16 deg), all cues
        0.52 / 1.32 -> 0.49 deg / 1.23 mm; occluders with detection 1.45 deg / 1.79 mm -> 0.94
        / 0.46, without 2.07 / 2.26 -> 1.21 / 0.79; Fig. 5 (teabox-fast), all cues 0.36 / 0.74
        -> 0.39 / 1.28, SIFT alone 1.09 / 1.37 -> 0.34 / 0.48; the turntables mixed, teapot
        1.18 / 1.06 -> 1.32 / 1.59 and car 0.66 / 1.76 -> 0.55 / 2.67. Without it, nothing
        that only changes the pixel parameters at the given size helped at half size (failed
        frames of the development set, 191 as given): ``region_window_range_px`` (2, 24), so
        that rho follows the silhouette below 80 px, 192; ``flow_boundary_margin_px`` and
        ``flow.boundary_confidence_px`` 3, 179; ``region.matching_finest_level`` 1, 184;
        ``region.curvature_weight`` 1, 185; ``region.prior_relative_curvature``, 194. The cost
        is about that of an object of the threshold's size: median ms per frame of the
        half-size runs (all cues, one camera, two runs at a time) 75 -> 93-107 (development) and
        74 -> 106 (held-out objects), 129 at 140 px. Bodies too (``bench_table2.py --size
        320x240 --frames 60``, all cues, the body 62-65 px in each of the 4 views, upsampled
        1.6 times; mean knee and elbow error at 120 / 24 fps): running-4cam 1.34 / 1.37 ->
        1.03 / 1.18 deg, joints 5.6 / 6.5 -> 4.9 / 5.4 mm, 0.9 -> 1.8 s per frame at 120 fps;
        running-4cam-dark, a limb lost at frame 7 / 6 -> 54 / 5. At 640x480 the bodies are
        123-135 px and kept as given. Interpolation hides an image's noise from the cues' own
        estimates (bicubic by 2.8: 22.5 -> 0.7 grey values), so on an upsampled camera the
        region and flow cues and the colour occlusion test take the noise level measured on the
        image as given, in the last frame's region of interest scaled back
        (``RegionConfig.noise_level``, ``FlowConfig.noise_level``), and the noise-adaptive
        smoothing radii are scaled by the factor; frames with impulse noise, median-filtered at
        the given size, are never upsampled (teapot turntable at 320x240, half the pixels
        replaced, 60 frames, all cues: 11.3 deg as given, 22.5 deg upsampled).
    small_object_max_upsample : float
        Largest upsampling factor of ``small_object_size_px``; default 3.
    small_object_max_noise : float
        Images whose noise level at the start (in the object's region, grey values;
        :func:`~cuetrack.cues.noise_level.estimate_noise_level`) is above this are not
        upsampled. Default 40: up to it upsampling helped everywhere measured, beyond it the
        results are mixed. RBOT-style noisy variant (the noise reads 22.5) at half size, failed
        frames over S = 1-4, as given -> upsampled: development objects 44 -> 22, held-out
        objects 209 -> 133 (at full size the 72 px banana 30 -> 13); puncher-noise (Fig. 7)
        at 320x240 with noise σ = 30 (reads 29.4), region + flow, 19 frames: 3.40 -> 1.78 deg
        mean. Beyond: the same with σ = 45 (reads 43.0) 2.97 deg / 2.35 mm -> 7.25 deg / 33.7
        mm, with σ = 60 3.99 / 3.54 -> 4.04 / 17.2; ``cuetrack bench --suite paper --quick``,
        Table I (stereo-noise, the noise reads 17.5 / 32.6 / 46.7 / 58.6 at σ = 20 / 40 /
        60 / 80), all cues, mean rotation error 0.50 / 0.66 / 1.03 / 1.14 -> 0.29 / 0.56 /
        0.70 / 1.79 deg, region only 1.70 / 1.74 / 1.84 / 2.42 -> 0.53 / 0.71 / 0.77 / 0.99.
        Tried at σ = 45-60 and not adopted: rho's bounds (``region_window_range_px``) and the
        translation search's template (``flow_translation_search``) in the given pixels
        (puncher σ = 45 -> 1.88 deg / 2.0 mm, σ = 60 -> 2.34 / 3.05, Table I all cues 0.80 /
        1.07 deg at σ = 60 / 80), which cost the RBOT-style noisy variants more (half size,
        held-out objects 295 -> 327 failed frames, the bottle's noisy variant 75 -> 104;
        either alone 323 and 309).
    impulse_noise : ImpulseNoiseConfig
        Not in the paper: frames whose noise is impulse-like (a fraction of the pixels replaced
        by random values, paper Figs. 10-11) are median-filtered before every cue
        (:mod:`cuetrack.cues.impulse_noise`). Teapot turntable with 50 % uniform noise, 120
        frames, all cues: lost (92 deg / 1.3 m mean error) without, 13.9 deg / 16 mm with.
    flow : FlowConfig
        Optical flow, Eq. (6), quadratic smoothness with alpha = 200 (the paper: 800). With
        Neumann boundaries on the object region, a large alpha shrinks the rotational part of
        the flow of weakly textured objects; ``benchmarks/bench_flow.py``: mean EPE 0.19 -> 0.10
        px (textured, 3 deg), 0.39 -> 0.13 px (20 px motion), 2.96 -> 3.43 px (homogeneous,
        noise sigma 20). All cues, 800 -> 200: RBOT-style set (100 frames) success at S = 1 / 2 /
        3 / 4 96.8 / 94.3 / 91.1 / 83.9 -> 97.3 / 95.4 / 93.0 / 87.3 % (alpha = 400: 84.9 % at
        S = 4); teapot turntable 1.58 -> 1.43 deg, toy car 0.27 -> 0.26, stereo-noise sigma 0 /
        20 / 40 / 60 / 80 0.66 / 0.39 / 0.56 / 0.76 / 0.84 -> 0.67 / 0.39 / 0.55 / 0.72 / 0.82
        deg; toy car and stereo-noise with 50 % / 30 % uniform noise 0.93 -> 0.91 and 1.23 ->
        1.18 deg. Worse: the teapot with 50 % uniform noise, lost with either, is lost from frame
        45 instead of 55 (alpha = 400: 46); on running-4cam the flow-carried limbs fail about as
        early as with 800 (all cues at 120 / 40 / 30 / 24 fps: frame 53 / 15 / 11 / 6 against
        51 / 14 / 10 / 6). Noise-adaptive pre-smoothing (``denoise_per_grey_level=0.07``: 2.5
        px for grey noise of 36 grey values, the puncher's at sigma 60 per colour channel; the
        fixed 0.8 px below a noise level of 11, so clean images are unchanged), on top of the
        region's (``region``), ``cuetrack bench --suite paper``: puncher-noise (Fig. 7) 2.82 ->
        1.47 deg / 3.34 -> 2.10 mm mean vertex error, tracked to the end (failure criterion met
        at frame 107 before); stereo-noise sigma 20 / 40 / 60 / 80, all cues, 0.38 / 0.52 / 0.70
        / 0.93 -> 0.39 / 0.52 / 0.70 / 0.92 deg; the body sequences (noise level 2-5) unchanged.
        RBOT-style set, noisy variant, success at S = 1 / 2 / 3 / 4: 99.5 / 98.0 / 93.2 / 84.4
        -> 99.5 / 98.5 / 94.7 / 87.5 %, the clean variants unchanged. The noise level is that
        of the flow's search window: a thin part's region of interest, mostly edges, read up to
        12 where the window read 5. The data term fades out over the mask's outer 4 pixels
        (``boundary_data_px=4``; articulated models: ``articulated_flow_boundary_data_px``),
        where frame t mixes the object with a static background: RBOT-style set (all cues, 100
        frames) success at S = 1 / 2 / 3 / 4 98.3 / 97.3 / 94.9 / 91.4 -> 98.3 / 97.5 / 96.2 /
        91.9 % (failed frames 108 -> 98), held-out objects 95.4 / 93.5 / 87.7 / 80.7 -> 96.2 /
        93.8 / 88.8 / 82.0 % (262 -> 237; the banana 97 -> 81, the bottle 100 -> 95); b = 6:
        105 and 238 failed frames.
        On clean frames alpha falls to 100 (``clean_smoothness_weight=100``: rigid models,
        rising linearly to 200 at a noise level of 11 grey values, where the noise-adaptive
        pre-smoothing takes over; M3T's real frames read 1.0, alpha 109), which keeps more of
        the rotation where the image has little structure along the motion (see the entry in
        :class:`~cuetrack.cues.flow.FlowConfig`). Measured with
        ``refinement_keep_best_long_rounds``, which it needs (see there), before -> after:
        RBOT-style set written at every 4th frame with the shutter open half the frame interval
        (``--degrade every=4 --degrade motion_blur=0.5``), tracked at S = 1: 75.0 -> 77.1 %
        (424 -> 406 failed frames; alpha = 100 at every noise level: 77.1 %, 413), with the
        whole interval open 51.8 -> 50.8 % (556 -> 559: no gain there); the
        development set 98.3 / 97.5 / 96.0 / 91.9 -> 98.3 / 97.6 / 95.4 / 92.2 % (98 -> 99
        failed frames), held-out objects 96.2 / 93.8 / 89.0 / 82.0 -> 95.9 / 93.8 / 89.2 /
        81.5 % (235 -> 241); alpha = 100 at every noise level: 93 and 238 failed frames, but
        the held-out objects' noisy variant fell from 69.8 to 64.6 % at S = 4 (alpha = 50 on
        the development set: 106). Paper suite: occluders without occlusion detection no longer
        over the limits at frame 25 (lost from 54 either way), with it 0.62 / 0.60 -> 0.66 /
        0.51 deg / mm; teapot turntable 1.23 -> 1.29 deg, with 50 % uniform noise 2.71 -> 2.66;
        stereo-noise sigma 0, all cues 0.50 -> 0.52 deg; teabox-fast, flow alone 2.55 -> 2.77
        deg (region + flow 0.28 -> 0.29); the other experiments within 0.02 deg. M3T's
        real frames: the bottle moves 0.3 deg / 2.4 mm from its start instead of 1.0 / 5.4, the
        static scene's prism ends 64 instead of 93 mm off. Measured again after the colour
        occlusion test (failed frames over S = 1-4, development set / held-out objects, 63 /
        186 with the defaults): alpha = 400 on noisy frames (``smoothness_weight=400``), 72 /
        202. It helps the thin, weakly textured banana and hurts the textured bottle, whose
        rotation about its axis only the flow sees: their noisy variants 30 -> 20 and 39 -> 52
        failed frames (alpha = 800: 12 and 61; 800 for the first flow and 200 for the second
        pass: 14 and 52). Stronger pre-smoothing (``denoise_per_grey_level=0.1``): 24 and 48.
    sift : SiftConfig
        SIFT matching and filtering, Section III-D (ratio 0.6).
    occlusion : OcclusionConfig
        Appearance-model occlusion detection, Eqs. (9)-(10).
    fusion : FusionConfig
        Cue weights, Section V (the paper's). Twice the flow's weight in the refinement
        (``flow_weight_factor=2``): development set 63 -> 69 failed frames.
    solver : SolverConfig
        Weighted Gauss-Newton, Eqs. (4)-(5).
    chain_search : ChainSearchConfig
        The photometric limb search of ``articulated_chain_search``.
    lost_agreement_threshold : float
        The lost-track detector fires when the agreement between the segmented region and the
        projected silhouette (IoU, the lowest over the cameras) falls below this. Default 0.9
        (see ``lost_if_unconverged`` for the measurement; 0.5 flagged none of the lost frames).
    lost_if_unconverged : bool
        The lost-track detector also fires when the refinement used all
        ``max_refinement_iter`` rounds (at least 2) without the pose settling below
        ``refinement_tol``: the cues keep pulling the pose in different directions. Measured
        with ``benchmarks/bench_lost.py`` on 73 runs (the RBOT-style set with restarts;
        teabox-fast, all cues and region only; stereo-noise σ = 80, all cues and region only;
        occluders with and without occlusion detection; puncher-noise; the tea box leaving the
        frame and at a fifth of its size): of 228 lost frames (rotation error over 10° or
        translation over 10 % of the diameter) and 3 393 tracked ones (under 5° and 5 %), IoU
        under 0.5 (the former rule) flagged none of either; IoU under 0.9 flags 18 % of the lost
        frames and no tracked one; with this rule too, 48 % of the lost frames and 0.5 % of the
        tracked ones (16; 13 of them in the RBOT-style noisy and occluded variants). The 3 runs
        lost for good (the tea box region only, leaving the frame, at a fifth of its size) were
        flagged at their first lost frame. (Before the noise-adaptive smoothing of the region and
        flow cues, puncher-noise and stereo-noise σ = 80 region only were lost too: 281 lost
        frames, 39 % flagged, 0.6 % false alarms.)
    refinement_keep_best_min_rounds : int
        When the refinement ran at least this many rounds and the occlusion detector found part
        of the object hidden (``occlusion_masks_contour``), keep the pose, of the rounds'
        starting poses and the last one, whose silhouettes explain the new images best by the
        object and background colours of the previous frame (the measure of
        ``arbitrate_predictions``), instead of the last. 0 switches it off. Not in the paper.
        Default 3; measured in the tracker's Notes ("Rounds that drift under an occluder").
    refinement_keep_best_unsettled : bool
        Make the same choice wherever every one of the ``max_refinement_iter`` rounds ran
        without the pose settling from a prediction of the motion cues (flow or SIFT), occluder
        or not. Such rounds slide along a direction the image hardly constrains, e.g. where the
        given start pose's silhouette takes in an occluder the detector, which has seen no
        earlier frame, cannot know of. Without a prediction (the region cue alone) the rounds
        start at the last pose, which the colours then favour wrongly where the object moved.
        Not in the paper. Default True: on M3T's real frames it keeps a partly hidden prism
        5 mm from M3T's own result instead of 67 mm; on the RBOT-style set it acted in 8 of
        3344 held-out frames (237 -> 236 failed) and in none of the development set, in the
        paper suite only on the occluders run without occlusion detection (lost from frame 54
        either way); the tracker's Notes, "Rounds that slide without an occluder".
    refinement_keep_best_long_rounds : int
        With ``refinement_keep_best_unsettled``, make the choice also where the rounds settled,
        but only after at least this many of them (rigid models; 0 switches it off). A slide
        that slows down can settle before ``max_refinement_iter``: on M3T's real frames the
        prism above, with the flow at its clean smoothness weight (``flow``), settles 65 mm
        off after 11 rounds. Not in the paper. Default 8 (half the default
        ``max_refinement_iter``). With the clean smoothness weight, against 0: the RBOT-style
        development set identical (99 failed frames; 153 settled refinements ran that long),
        the held-out objects 238 -> 241 failed frames (the bottle's noisy variant 39 -> 42);
        the tracker's Notes, "Smoothness on clean frames". After the colour occlusion test, 4
        against 8: 63 against 63 (development set) and 185 against 186 (held-out objects).
    """

    cues: tuple = CUES
    occlusion_detection: bool = True
    max_refinement_iter: int = 16
    refinement_tol: float = 2e-3
    refinement_extrapolate: bool = False
    initial_refinement: bool = False
    initial_refinement_min_size_px: float = 24.0
    initial_refinement_rounds: int = 30
    initial_refinement_tol: float = 5e-4
    initial_refinement_density_margin: float = 2.0
    initial_refinement_search_deg: float = 10.0
    initial_refinement_search_shift: float = 0.15
    initial_refinement_search_below: float = 0.95
    initial_refinement_search_gain: float = 0.03
    roi_margin_px: int = 24
    max_faces: int = 25000
    region_grey: bool = False
    flow_sampling: str = "auto"
    articulated_flow_smoothness: float = 50.0
    articulated_flow_boundary_data_px: float = 0.0
    flow_boundary_margin_px: float = 6.0
    flow_max_points: int = 400
    sift_transfer: str = "pixels"
    sift_keyframe: bool = True
    sift_boundary_margin_px: float = 3.0
    sift_search_motion: tuple = (2.0, 12.0)
    sift_min_matches_per_camera: int = 5
    min_sift_for_flow_guess: int = 8
    articulated_sift_guess: bool = False
    flow_translation_search: float = 1.5
    flow_translation_search_colour: bool = True
    flow_levels_with_guess: int = 3
    outlier_threshold_px: float = 3.0
    region_previous_densities: str = "moved"
    region_window_relative: float = 0.05
    region_window_range_px: tuple = (4.0, 24.0)
    occlusion_masks_contour: bool = True
    occlusion_contour_margin_px: float = 4.0
    occlusion_masks_segmentation: bool = False
    occlusion_by_colour: bool = True
    occlusion_masks_motion: bool = True
    motion_model: float = 0.0
    region_only_motion_model: float = 1.0
    region_only_motion_smoothing: float = 1.0
    articulated_motion_model: float = 1.0
    articulated_flow_groups: str = "chains"
    articulated_flow_group_seed: bool = True
    articulated_chain_search: bool = True
    articulated_prior_relative_curvature: bool = True
    articulated_min_part_width_px: float = 3.0
    articulated_region_method: str = "level_set"
    articulated_stop_when_motion_grows: bool = True
    arbitrate_predictions: bool = True
    flow_second_pass: str = "unseeded"
    num_threads: int = 0
    small_object_size_px: float = 100.0
    small_object_max_upsample: float = 3.0
    small_object_max_noise: float = 40.0
    lost_agreement_threshold: float = 0.9
    lost_if_unconverged: bool = True
    refinement_keep_best_min_rounds: int = 3
    refinement_keep_best_unsettled: bool = True
    refinement_keep_best_long_rounds: int = 8
    region: RegionConfig = field(
        default_factory=lambda: RegionConfig(
            texture=False, color_space="lab", denoise_per_grey_level=0.015
        )
    )
    impulse_noise: ImpulseNoiseConfig = field(default_factory=ImpulseNoiseConfig)
    flow: FlowConfig = field(
        default_factory=lambda: FlowConfig(
            smoothness_weight=200.0, clean_smoothness_weight=100.0, denoise_per_grey_level=0.07,
            boundary_data_px=4.0,
        )
    )
    sift: SiftConfig = field(default_factory=SiftConfig)
    occlusion: OcclusionConfig = field(default_factory=OcclusionConfig)
    colour_occlusion: ColourOcclusionConfig = field(default_factory=ColourOcclusionConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    chain_search: ChainSearchConfig = field(default_factory=ChainSearchConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)

    def __post_init__(self):
        self._check_types_and_ranges()
        cues = tuple(self.cues)
        unknown = [c for c in cues if c not in CUES]
        if unknown or not cues:
            raise ConfigError(f"expected a non-empty subset of {list(CUES)} for `cues`, got {list(cues)}")
        object.__setattr__(self, "cues", cues)
        if self.flow_sampling not in ("auto", "pixels", "vertices"):
            raise ConfigError(f"expected 'auto', 'pixels' or 'vertices' for `flow_sampling`, got {self.flow_sampling!r}")
        try:
            search = tuple(float(v) for v in self.sift_search_motion)
        except (TypeError, ValueError):
            search = ()
        if len(search) != 2 or not all(math.isfinite(v) for v in search) or search[0] < 0 or search[1] < 0:
            raise ConfigError(
                f"expected two non-negative numbers (factor, minimum) for `sift_search_motion`, got {self.sift_search_motion!r}"
            )
        object.__setattr__(self, "sift_search_motion", search)
        if self.flow_second_pass not in ("never", "unseeded", "always"):
            raise ConfigError(
                "expected 'never', 'unseeded' or 'always' for `flow_second_pass`, got "
                f"{self.flow_second_pass!r}"
            )
        if self.region_previous_densities not in ("always", "unmoved", "moved"):
            raise ConfigError(
                "expected 'always', 'unmoved' or 'moved' for `region_previous_densities`, got "
                f"{self.region_previous_densities!r}"
            )
        if self.articulated_region_method not in ("", "level_set", "lines"):
            raise ConfigError(
                "expected '', 'level_set' or 'lines' for `articulated_region_method`, got "
                f"{self.articulated_region_method!r}"
            )
        if self.sift_transfer not in ("pixels", "vertices"):
            raise ConfigError(f"expected 'pixels' or 'vertices' for `sift_transfer`, got {self.sift_transfer!r}")
        if self.initial_refinement and "region" not in cues:
            raise ConfigError(f"expected the region cue for `initial_refinement`, got cues {list(cues)}")
        rounds = self.initial_refinement_rounds
        if not (isinstance(rounds, int) and not isinstance(rounds, bool) and rounds >= 1):
            raise ConfigError(f"expected an integer >= 1 for `initial_refinement_rounds`, got {self.initial_refinement_rounds!r}")
        for name in (
            "initial_refinement_tol", "initial_refinement_min_size_px", "initial_refinement_density_margin",
            "initial_refinement_search_deg", "initial_refinement_search_shift",
            "initial_refinement_search_below", "initial_refinement_search_gain",
        ):
            value = getattr(self, name)
            positive = name in ("initial_refinement_tol", "initial_refinement_min_size_px")
            if not (isinstance(value, (int, float)) and math.isfinite(value) and (value > 0 if positive else value >= 0)):
                bound = "> 0" if positive else ">= 0"
                raise ConfigError(f"expected a finite number {bound} for `{name}`, got {value!r}")
        width = self.articulated_min_part_width_px
        if not (isinstance(width, (int, float)) and math.isfinite(width) and width >= 0):
            raise ConfigError(f"expected a finite number >= 0 for `articulated_min_part_width_px`, got {width!r}")
        if not (isinstance(self.articulated_flow_smoothness, (int, float)) and self.articulated_flow_smoothness >= 0):
            raise ConfigError(
                f"expected a number >= 0 for `articulated_flow_smoothness`, got {self.articulated_flow_smoothness!r}"
            )
        value = self.articulated_flow_boundary_data_px
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ConfigError(
                f"expected a finite number >= 0 for `articulated_flow_boundary_data_px`, got {value!r}"
            )
        if self.articulated_flow_groups not in ("none", "chains", "segments"):
            raise ConfigError(
                "expected 'none', 'chains' or 'segments' for `articulated_flow_groups`, got "
                f"{self.articulated_flow_groups!r}"
            )
        if not (isinstance(self.region_only_motion_smoothing, (int, float))
                and 0.0 < self.region_only_motion_smoothing <= 1.0):
            raise ConfigError(
                "expected a number in (0, 1] for `region_only_motion_smoothing`, got "
                f"{self.region_only_motion_smoothing!r}"
            )
        for name in ("motion_model", "region_only_motion_model", "articulated_motion_model"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ConfigError(f"expected a number in [0, 1] for `{name}`, got {value!r}")
        if not (isinstance(self.flow_translation_search, (int, float)) and self.flow_translation_search >= 0):
            raise ConfigError(f"expected a number >= 0 for `flow_translation_search`, got {self.flow_translation_search!r}")

    def _check_types_and_ranges(self) -> None:
        """Every ``bool``, ``int`` and ``float`` setting has its type and is finite; the bounds
        of ``_LOWER_BOUNDS`` and ``_UPPER_BOUNDS``; ``region_window_range_px`` is (low, high)."""
        for item in fields(self):
            value = getattr(self, item.name)
            if item.type == "bool":
                if not isinstance(value, (bool, np.bool_)):
                    raise ConfigError(f"expected true or false for `{item.name}`, got {value!r}")
                object.__setattr__(self, item.name, bool(value))
            if item.type not in ("int", "float"):
                continue
            integral = isinstance(value, numbers.Integral) and not isinstance(value, bool)
            real = isinstance(value, numbers.Real) and not isinstance(value, bool)
            if item.type == "int" and not integral:
                raise ConfigError(f"expected an integer for `{item.name}`, got {value!r}")
            if not real or not math.isfinite(value):
                raise ConfigError(f"expected a finite number for `{item.name}`, got {value!r}")
            low, high = _LOWER_BOUNDS.get(item.name), _UPPER_BOUNDS.get(item.name)
            exclusive = item.name in _EXCLUSIVE_BOUNDS
            if low is not None and (value <= low if exclusive else value < low):
                raise ConfigError(f"expected `{item.name}` {'>' if exclusive else '>='} {low}, got {value!r}")
            if high is not None and value > high:
                raise ConfigError(f"expected `{item.name}` <= {high}, got {value!r}")
            # numpy scalars become Python numbers (config.yaml is written from them)
            object.__setattr__(self, item.name, int(value) if item.type == "int" else float(value))
        window = self.region_window_range_px
        try:
            low, high = (float(v) for v in window)
        except (TypeError, ValueError):
            low = high = math.nan
        if not (0 < low <= high < math.inf):
            raise ConfigError(
                f"expected two numbers 0 < low <= high (pixels) for `region_window_range_px`, got {window!r}"
            )
        object.__setattr__(self, "region_window_range_px", (low, high))

    def with_cues(self, cues) -> TrackerConfig:
        if isinstance(cues, str):
            cues = [c.strip() for c in cues.split(",") if c.strip()]
        return replace(self, cues=tuple(cues))

    def region_for_silhouette(self, silhouette_pixels: int, articulated: bool = False) -> RegionConfig:
        """``region`` with the density window rho scaled to a silhouette of this many pixels
        (``region_window_relative``, clipped to ``region_window_range_px``), so the region cue
        behaves the same at any resolution; for an articulated model also
        ``articulated_region_method``, ``articulated_prior_relative_curvature`` and
        ``articulated_min_part_width_px``."""
        region = self.region
        if articulated and self.articulated_region_method and self.articulated_region_method != region.method:
            region = replace(region, method=self.articulated_region_method)
        if articulated and self.articulated_prior_relative_curvature:
            region = replace(region, prior_relative_curvature=True)
        if articulated and self.articulated_min_part_width_px > region.min_part_width_px:
            region = replace(region, min_part_width_px=self.articulated_min_part_width_px)
        if self.region_window_relative <= 0:
            return region
        low, high = self.region_window_range_px
        rho = min(max(self.region_window_relative * math.sqrt(max(silhouette_pixels, 0)), low), high)
        return replace(region, window_sigma=round(float(rho), 1))
