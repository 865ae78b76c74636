"""The per-frame tracking loop, paper Fig. 2 and Sections III-V (DESIGN §1).

The first frame's pose is given (:meth:`Tracker.start`); with ``initial_refinement`` it is first
refined there with the region cue alone, coarse to fine (:mod:`cuetrack.tracking.refine`).
For each new frame t+1, given the pose at t (and tracking renders of it in every camera):

0. Frames whose noise is impulse-like are cleaned of the impulses (:mod:`cuetrack.cues.impulse_noise`).

1. SIFT matches t -> t+1 in the unoccluded object region (III-D); each keypoint p -> p' gives
   the correspondence (round(p) + p' - p, X) with X the rendered surface point at round(p)
   (Fig. 3 at pixel scale); for rigid models the first frame's keypoints are matched too
   (drift-free anchors). Their pose, if enough matches agree with it, seeds step 2 (rigid
   models by default: ``articulated_sift_guess``). Frame
   t+1 is searched in the object's box grown by a margin that follows the object's last motion
   (``sift_search_motion``), widened again when that finds too few matches.
2. Optical flow I_t -> I_{t+1} inside the object region (III-A), data term off where the
   occlusion map r(x) of frame t says occluded (Eq. 7), started from the model motion of the
   SIFT pose when there is one, otherwise (rigid models) from the object's image translation
   found by template matching; flow correspondences (x + w(x), X) at interior pixels (rigid)
   or visible vertices (articulated), weighted by the confidence c(x) (Eq. 8 of the energy
   averaged over a small window, times a texture factor that discounts the smoothness fill-in
   of flat regions and a factor that falls towards the region's edge).
3. Prediction: pose from flow + SIFT (Section V with n_C := n_OF), then correspondences whose
   reprojection error is an outlier are dropped and the pose re-solved; a prediction the
   remaining matches do not agree with is kept only when the new image agrees with it better
   than with the last pose (object and background colours of frame t,
   :mod:`cuetrack.cues.colour_model`), otherwise the last pose is kept. Rigid models, where SIFT
   did not seed the flow: the flow again, started from the prediction's model flow and smoothed
   about it, and the pose solved again; kept where its silhouettes explain the new images at
   least as well (``flow_second_pass``, Notes).
4. Refinement: render at the current pose, level-set segmentation with the shape prior
   (Eq. 13) that starts with the densities of frame t (learnt at the given pose for the first
   frame and after a reset), contour matching (IV-B), solve with contour + flow + SIFT
   (Section V); repeat until the pose stops changing. Contour pixels the occlusion detector
   finds hidden at the predicted pose are left out. With ``region.method="lines"`` (not in the
   paper) the contour correspondences come from lines normal to the silhouette instead
   (:mod:`cuetrack.cues.contour_lines`, see Notes).
5. Occlusion detection and appearance update at the final pose (Eqs. 9-10); r(x) for the
   next frame.

Deviations from the paper (the impulse-noise filter, SIFT seeding the flow, first-frame SIFT anchors, a motion-sized SIFT search region, outlier rejection
for flow too, the second flow pass, arbitration of rejected predictions, pixel sampling, occlusion-aware contour, a
size-scaled density window, the optional initial refinement, region alone started at constant velocity) are measured and documented
on the fields of :class:`~cuetrack.tracking.config.TrackerConfig`; the flow confidence's energy
window, texture factor and boundary factor on :class:`~cuetrack.cues.flow.FlowConfig`.

Notes
-----
Translation search (``flow_translation_search``): the variational flow's coarse-to-fine scheme
captures motions up to roughly its search margin and a few pixels at its coarsest level, which
on a small object means ~15-20 px. Without SIFT (homogeneous objects, or cues region + flow) a
template match of the object region, searched within 1.5 sqrt(silhouette area) pixels, seeds
the flow instead. Measured: teabox-fast 320x240 (14-26 px per frame), region + flow, mean
rotation error 81.6 deg (lost at frame 1) -> 1.6 deg; puncher-noise 640x480, 40 frames (motions
up to 130 px, noise sigma 60), all cues: lost at frame 5 -> tracked, 7.3 deg / 6.1 mm mean; ~10 ms
per camera where it runs. Sequences where SIFT seeds the flow are unchanged.

Translation search in colour (``flow_translation_search_colour``). On objects never used while
developing (``cuetrack bench --suite rbot --objects``: a rubber duck, a drink bottle, a banana and
RBOT's squirrel) the grey-value match of the banana at S = 4, a thin yellow object whose grey
values its brown surroundings share, went wrong by 25-75 px in 3 of 24 frames, and the flow started
there ended 28-63 px (median) off the true motion; the prediction followed. Matching the colour
frames instead, RBOT-style success at S = 1 / 2 / 3 / 4 on those four objects went from 95.6 / 92.2
/ 85.4 / 74.2 to 95.8 / 93.1 / 86.6 / 79.2 % (the banana 63.5 -> 78.1 % at S = 4, regular variant
83 -> 96 %), and on the four objects it was developed on from 98.2 / 97.1 / 94.9 / 89.3 to 98.2 /
96.8 / 94.7 / 89.8 % (single runs; a failure is 1-4 points there).

Motion blur (``cuetrack synth --motion-blur``, ``cuetrack bench --degrade``; not handled). On the
RBOT-style development set at the motion of S = 4 (``--degrade every=4``, tracked at S = 1, 24
frames per run), success in the regular / dynamic light / noisy / occlusion variants is 100 / 99.0
/ 84.4 / 76.0 % on sharp frames, 80.2 / 82.3 / 63.5 / 49.0 % with the shutter open half the frame
interval and 50.0 / 54.2 / 32.3 / 32.3 % with it open the whole interval (at the set's own motion,
about 8 px per frame, shutter 0.5: 97.7 / 95.8 / 92.8 / 87.5 % at S = 1 / 2 / 3 / 4 against 98.2 /
96.8 / 94.7 / 89.8 %). Measured again with the second flow pass and the flow's faded edge (below):
100 / 97.9 / 89.6 / 80.2 % sharp, 85.4 / 82.3 / 76.0 / 55.2 % with the shutter open half the
interval, 65.6 / 60.4 / 43.8 / 38.5 % with it open the whole interval (averages 91.9 / 74.7 / 52.1
% against 89.8 / 68.8 / 42.2 %). One step from the true pose of the frame before (the tea box,
regular variant, shutter 0.5): SIFT yields a pose in 7 of 24 frames (24 sharp), the flow ends 2.6
px (median endpoint error) off the true motion against 0.15 px, short of it by 1.2 px along the
motion (a synthetic stretched and blurred texture gives no such lag; it comes with the turning
object), and the prediction is 5.0 deg off on average. The refinement does not repair that: started
4 deg from the truth about a fixed axis it ends 1.5 deg off (0.5 deg on the sharp frames), its
segmentation's IoU with the true silhouette 0.97-0.98 against 0.995, and none of these changed it:
flow and SIFT weights 0, ``region.shape_weight`` 0.01, ``region.num_iter`` 30, closest-point
matching, a wider density window, a lower ``refinement_tol``; started at the truth it stays there.
The level set settles anywhere within the smear, where object and background colours mix. Seeding
the flow a second time from the prediction's motion where the translation search had seeded it (a
second flow per such frame) took the shutter-0.5 regular variant from 83.3 to 86.5 % (an earlier
rendering of the blur) and the development set at S = 1 / 2 / 3 / 4 from 98.2 / 96.8 / 94.7 / 89.8
to 98.2 / 97.2 / 94.9 / 90.6 %, but the held-out objects from 95.8 / 93.1 / 86.6 / 79.2 to 95.6 /
92.7 / 87.3 / 78.4 %: not kept then; smoothed about its start and checked against the silhouettes
it now is (``flow_second_pass``, "The flow's rotation lag" below). Compression costs less: with
``--degrade jpeg_quality=30`` the development set at S = 1 / 2 / 3 / 4 goes from 98.2 / 96.8 / 94.7
/ 89.8 to 97.7 / 96.0 / 92.4 / 87.0 % (regular variant 100 -> 99.7 / 99.5 / 99.2 / 96.9 %, the
teapot's drift at frames 62-66 over the limits).

The flow's rotation lag (``flow_second_pass``, ``FlowConfig.smooth_about_initial``). Frame pairs
of the RBOT-style toy car at S = 4 (every third pair, the tracker started at the true pose of the
first frame): the flow's displacements are right on average (estimated along true over true
squared, median 1.00), but the motion left after removing its mean over the object, which holds
the rotation, is only 0.71 of the true one (noisy variant 0.72, occlusion 0.59), and the pose
solved from the flow alone captures a median 0.83 of the true rotation (0.62, 0.55). From the
true correspondences at the same points the solver recovers it exactly (1.000), so the loss is
the flow's first-order smoothness, which penalises the flow's gradient: the rotation. Started from
the model flow of the SIFT pose, as the tracker does, it is still 0.84 of the motion and 0.87 of
the rotation; smoothed about that start (the smoothness on the flow minus its start), 0.96 and
0.96. The second flow pass does this from the prediction. The tracker keeps it only where its
silhouettes explain the new images at least as well (the histograms of
``arbitrate_predictions``): smoothed about a wrong start, the flow keeps the start's error where
the image says little. On the held-out banana (thin, weakly textured, noisy variant, S = 3) the
first flow's rotation points the wrong way in 8 of its first 20 pairs (median capture 0.29, a
perpendicular error of 0.40 of the motion), and a second pass without the check extends it (0.13
and 0.55). Likewise, smoothing the first flow about the SIFT pose held the tea box with half its
pixels replaced by noise (median filtered) 11.9 deg off at frame 1, where SIFT's pose was wrong:
so only the second pass, whose start already combines the flow and SIFT, is smoothed about it.

Flow alone on teabox-fast (320x240, 7 frames): 0.97 deg mean / 1.22 deg largest rotation error
without the second pass, 0.54 / 0.68 deg with it (0.21 deg largest when kept in every frame,
without the check; that second pass with the plain smoothness: 1.18 deg). Cost where it runs
(one more flow at one level, two renders, the silhouette score): region + flow on stereo-noise
(one camera, 640x480, 30 frames, run in every frame, kept in 19 of 29) 63 -> 90 ms per frame,
the flow stage 26 -> 50 ms, accuracy unchanged (1.25 -> 1.26 deg mean); with all cues, SIFT
seeds every frame of stereo-noise and teabox-fast, and nothing changes there. With two warps
instead of three (the finest pyramid level's) it costs 79 ms per frame, and the RBOT-style set
below went 108 -> 102 failed frames (held-out 262 -> 247), but in the paper suite the occluders
run without occlusion detection was lost from frame 89 on (6.45 deg mean against 1.10) and flow
alone on teabox-fast failed at frame 21: not kept.

RBOT-style set, all cues, success at S = 1 / 2 / 3 / 4 (failed frames in all; median rotation
error of the refinement's start at S = 4 in the regular / dynamic light / noisy / occlusion
variants):

=======================================================  =============================  ======  ==========================
variant                                                  development set                failed  start at S = 4 (deg)
=======================================================  =============================  ======  ==========================
before                                                   98.2 / 96.8 / 94.7 / 89.8      120     1.14 / 1.81 / 3.49 / 5.77
first flow smoothed about the SIFT pose                  98.2 / 97.0 / 95.1 / 89.3      120     0.97 / 1.44 / 3.43 / 5.90
that, and a second pass in every frame, not checked      98.3 / 97.5 / 94.9 / 92.2      104     0.71 / 0.74 / 1.58 / 3.20
that, second pass where SIFT did not seed, not checked   98.3 / 97.0 / 95.6 / 93.2      100     0.77 / 0.92 / 1.56 / 2.91
default: first flow plain, pass where SIFT did not seed  98.3 / 97.3 / 94.9 / 91.4      108     0.93 / 1.00 / 2.23 / 3.07
the same, second pass in every frame (``"always"``)      98.2 / 97.3 / 94.5 / 92.7      107     0.84 / 0.74 / 1.96 / 2.35
=======================================================  =============================  ======  ==========================

On the four held-out objects: 95.8 / 93.1 / 86.5 / 79.2 % before (272 failed frames); rows 4
and 5 (the default) of the table: 95.4 / 92.9 / 86.4 / 79.9 % (278; the banana 87 -> 112) and
95.4 / 93.5 / 87.7 / 80.7 % (262; the fuze bottle 117 -> 100 failed frames, the banana 87 -> 97,
the duck 54 -> 54, the squirrel 14 -> 11); row 4 with the check: 95.4 / 93.8 / 88.1 / 81.2 %
(257). Single runs; one frame is 1-4 points.

The flow's edge and a static background (``FlowConfig.boundary_data_px``, 4 for rigid models).
On the held-out banana the prediction was 5-24 deg off at frame step 1 where the true motion
was 2 deg per frame (frames 27-33 of the regular variant, the refinement pulling it back over
4-16 rounds each); the error was a rotation about the axis normal to the banana's flat side.
From the true pose, the flow there captured 0.42-0.60 of the motion with median endpoint errors
of 1.2-5.8 px, against 0.99 and 0.18 px at frame 40 over the plain coffee: frame t's pixels
along the mask's edge also show the cup's rim behind the thin, weakly textured banana, the rim
does not move, and the smoothness carries that zero motion inward. Fading the data term out
over the outer 4 pixels (the smoothness fills them in): the pose from the flow alone 5.05 ->
1.92 deg mean over 16 pairs of the banana, a little worse on textured objects whose edges carry
information (toy car 0.45 -> 0.53, spot 0.16 -> 0.22, duck 0.83 -> 0.90 deg, tea box 0.04 ->
0.04). Tracking, all cues, RBOT-style set at S = 1 / 2 / 3 / 4: 98.3 / 97.3 / 94.9 / 91.4 ->
98.3 / 97.5 / 96.2 / 91.9 % (108 -> 98 failed frames; 3 px: 108, 6 px: 105), held-out objects
95.4 / 93.5 / 87.7 / 80.7 -> 96.2 / 93.8 / 88.8 / 82.0 % (262 -> 237; 3 px: 241, 6 px: 238;
banana 97 -> 81, bottle 100 -> 95, duck 54 -> 52, squirrel 11 -> 9). Paper suite: flow alone on
teabox-fast 2.75 -> 2.55 deg, the others within 0.1 deg except stereo-noise sigma 60 (all cues
0.72 -> 0.94 deg, a transient of 5.2 deg at frame 72; sigma 80: 1.10 -> 1.03), the teapot with
50 % uniform noise (2.59 -> 2.71 deg) and the occluders without occlusion detection, which were
disturbed at frames 19-26 and are now lost from frame 55 (with detection: 0.62 deg either way).
Bodies keep the data term up to the edge (``articulated_flow_boundary_data_px``): a limb's
flow is solved on its own thin region, whose edges carry most of what it shows.

Contour lines (``region.method="lines"``, :mod:`cuetrack.cues.contour_lines`; not in the paper,
off by default). The paper's densities (Eq. 12) read along short lines normal to the projected
silhouette instead of a level set, each line giving a normal-only correspondence; outlier lines
are dropped and the pose solved again. Region only on stereo-noise (one camera, 640x480, 30
frames): mean rotation error 1.51 deg with the level set, 0.29 deg with the lines; mean vertex
error 1.73 against 0.70 mm. Four steps made the lines that accurate, each measured on that
sequence or the one named: (1) holding each match only along its normal (the solver's
``info["normals"]``) instead of as a point: the lines know nothing about the tangent, and point
targets there hold the pose back (lost at frame 14 with 5.3 rounds per frame; normal-only alone:
lost at frame 15; with all steps 3.1 rounds per frame); (2) dropping the lines the solved pose
leaves far off, up to three times per round (a white strap beside the white cow drew 40 lines 10
px out at frame 20: with one pass the track went 11 deg off at frames 19-23 and came back, with
three it stayed under 0.7 deg); (3) the sub-pixel edge from the object's share of the pixels
instead of the likelihood ratio alone, which put mixed pixels on the side with the larger
variance: the silhouette came out 0.13 px too small on average and the cow 2.2 mm too far (0.6
mm now); (4) ``region.lines_density_margin_px`` (the teapot turntable with 50 % uniform noise
drifted away and was lost at frame 5 without it, see there).

Measured with the final code: RBOT-style set, all cues (100 frames, success at S = 1 / 2 / 3 / 4,
single runs; a failure is 1-4 points): 98.2 / 96.8 / 94.7 / 89.8 % -> 98.7 / 97.5 / 96.4 / 90.6
% (noisy variant 99.7 / 98.0 / 93.9 / 84.4 -> 99.7 / 99.5 / 95.5 / 91.7 %, occlusion 93.2 / 89.3
/ 85.6 / 76.0 -> 94.9 / 90.3 / 90.2 / 72.9 %), the refinement stage 71.0 -> 49.7 ms per frame
(195.9 -> 150.1 ms per frame in all; runs 80 minutes apart); the demo sequence (teabox-fast, 60
frames, stereo): 0.29 -> 0.19 deg but 0.62 -> 0.78 mm mean vertex error (0.74 mm too far on
average: a depth bias of the kind of step 3, smaller); occluders with occlusion detection: 0.65
deg / 0.5 mm -> 0.81 deg / 1.6 mm (mean translation error), tracked to the end, but the
lost-track flag fires on 44 of its
119 frames (lines beside the bars the occlusion map misses find the bars' edges); region only on
stereo-noise it was not faster: 41-46 -> 50-56 ms per frame (3.1 rounds instead of 2.6, and the
outlier passes were whole solves; three alternated runs). The passes now solve the once-stacked
lines with the outliers' weights at 0 (:meth:`cuetrack.solver.GaussNewtonSolver.solve_stacked`,
the same poses) and stop once a pass moves the model by less than ``refinement_tol``: 11.8 -> 10.0
solves per frame, 47-55 -> 44 ms per frame against the level set's 41-42 (three alternated runs),
the same 0.29 deg / 0.70 mm; on the RBOT-style set 98.7 / 97.5 / 96.4 / 90.6 -> 98.6 / 97.0 /
96.0 / 92.5 % and the refinement stage 35.6 ms per frame against the level set's 57.5 (runs 30
minutes apart). Measured before steps (4) and the occlusion
map's lines left out: held-out objects (duck, fuze bottle, YCB banana, RBOT squirrel) 95.8 / 93.1 /
86.6 / 79.2 -> 96.4 / 92.9 / 86.2 / 78.4 %; at the motion of S = 4 with the shutter open half the
frame interval 68.8 -> 75.0 % (the unmixing finds the middle of the blur ramp); the paper suite's
Table I (stereo-noise, 196 frames, all cues) at sigma = 0 / 20 / 40 / 60 / 80: 0.50 / 0.36 / 0.51 /
0.72 / 1.10 -> 0.47 / 0.57 / 0.98 / 1.95 / 1.92 deg, all tracked to the end (region alone fails at
- / 190 / 188 / 145 / 145 -> 173 / - / - / - / 175): under noise nothing ties a line to its
neighbours; the car turntable 0.26 -> 0.14 deg, the teapot 1.24 -> 1.38 deg, with 50 % uniform
noise 2.72 deg -> lost at frame 5 (with step 4: 2.58 deg, over the limits from frame 83);
puncher-noise (Fig. 7) 1.51 -> 1.00 deg. Fig. 6 (``bench_fig6.py --quick``, after the refinement
of one frame learnt the lines' densities anew from every round's silhouette; before, it kept those
of the perturbed start and the coarse-to-fine tea box reached only theta = 2): within 1 % of the
diameter at one scale for theta = 1 on the tea box and 1, 5 on the puncher (level set: the same),
coarse to fine theta = 1, 5 on the tea box (theta = 20: 31 %; level set: 1, 5, 20) and 1, 5, 20 on
the puncher at 0.07-0.32 % (level set 0.77-0.84 %); 2.3-2.7 ms per region step against 7.5-9.8
ms. Bodies keep the level set (``articulated_region_method``).
So the lines are no default: better on the RBOT-style protocol and under motion blur, worse under
heavy noise and on the occluders preset, and not the region-only speed-up that issue 4 asks for.

Articulated bodies (``sift_boundary_margin_px``, ``articulated_flow_smoothness``,
``articulated_sift_guess``, ``region.min_part_width_px``, ``motion_model``). Measured on
running-4cam at 640x480, four cameras, all cues; "one step" tracks frame k once from the true pose
of k-1 (frames 2, 6, ..., 58) and gives the mean root rotation / joint angle / knee+elbow error in
degrees:

- before these options: 0.72 / 0.52 / 0.45; flow alone 0.36 / 0.33 / 0.32, and with the true
  flow the solver recovers the step exactly, so the other cues added error to the flow;
- SIFT correspondences lagged the true motion by 0.17 px on average (1.5 px median motion),
  most within 2 px of the silhouette's contour, where the descriptor sees the still background;
  dropping keypoints closer than 3 px to it: 0.60 / 0.47 / 0.47. With the flow smoothed less it
  also stopped an ankle from turning to its limit within 10 frames (the foot's keypoints on the
  gravel held it back);
- flow smoothness alpha = 50 for bodies instead of 200 (the arm's swing was underestimated by
  1-4 deg per frame at 6 deg of motion with 200): 0.71 / 0.46 / 0.41;
- SIFT's pose no longer seeds the flow of a body (``articulated_sift_guess``): at 24 fps
  (frames 1-8, with the two changes above) 3.40 / 6.15 / 9.12 -> 1.72 / 3.04 / 4.00;
- the three together (the defaults): 0.56 / 0.42 / 0.45 at 120 fps; 320x240: 0.86 / 0.74 / 0.78
  -> 0.65 / 0.61 / 0.71. Every frame rate of the Table II analogue still loses a limb: at 120 fps
  the right arm's swing (6 deg per frame, on the far side of the torso in the side views) from
  frame 36-46, where once the model's arm lies over the torso its flow samples take the torso's
  motion. On the RBOT-style set (rigid; only the SIFT margin applies) success at S = 1-4 went from
  97.1 / 95.3 / 94.1 / 86.5 to 97.4 / 95.9 / 93.0 / 86.7 % (together with ``min_part_width_px`` 5).
- ``region.min_part_width_px`` (off): leaving out contour pixels of parts narrower than 5 px
  (fingers) gave 0.72 / 0.50 / 0.40 one step at 640x480, but at 320x240, where an arm is about
  5 px wide, it removes the arms' contour: waving-2cam (2 views) mean joint error 8.9 -> 10.9 deg.
- ``motion_model`` (constant velocity, off for rigid models): it cost the RBOT-style set at
  large frame steps (S = 4: 86.7 -> 79.2 % with 0.5; 1, measured before the options above:
  86.5 -> 84.7 %), whose motion changes direction within a few frames.

The lag of a swinging limb (``articulated_motion_model``, ``articulated_flow_groups``,
``articulated_prior_relative_curvature``, all on for bodies). One step from the true pose at
frames 30-41, where the right shoulder swings 5.6 deg per frame, every cue came out short by a
similar amount every frame: the prediction (flow and SIFT) by 1.07 deg, and the refinement added
0.25 deg (more refinement rounds made it worse, 1.79 deg). Such a lag adds up: the arm ended 10
deg behind by frame 35, and from there its flow samples fell on the torso. Three causes, three
changes: the flow's smoothness carried the torso's motion into the arm (one flow per chain of
segments: flow-only lag 0.97 -> 0.62 deg); the level set's curvature term retracted the tips of
the thin limbs, which bent the elbows in every refinement (the curvature relative to the
prior's); and what is left is removed by constant-velocity extrapolation. Table II analogue
(running-4cam, 640x480 PNG sequences, 4 cameras, all cues, 180 frames at 120 fps subsampled for
the lower rates): first frame (120 fps numbering) with a knee or elbow error above 30 deg or a
root error above 10 deg, and the mean knee+elbow error over the sequence, at 120 / 40 / 30 / 24
fps:

| articulated options | first failure | mean knee+elbow (deg) |
|---|---|---|
| none (before) | 46 / 39 / 40 / 20 | 13.0 / 21.1 / 28.0 / 46.8 |
| relative curvature | 46 / 42 / 16 / 15 | 9.8 / 23.8 / 28.4 / 32.0 |
| flow per chain | 47 / 39 / 16 / 10 | 10.2 / 21.4 / 32.0 / 32.4 |
| motion model 1 | 47 / 39 / 40 / 20 | 9.4 / 25.3 / 28.4 / 31.8 |
| flow per chain + motion model 1 | 47 / 39 / 32 / 10 | 6.4 / 16.0 / 28.2 / 40.9 |
| relative curvature + flow per chain | 51 / 39 / 20 / 10 | 10.1 / 26.6 / 28.4 / 35.1 |
| all three (the defaults) | 47 / 39 / 40 / 10 | 4.6 / 12.9 / 30.1 / 38.7 |

waving-2cam (320x240, 2 cameras, 30 fps, 100 frames), mean joint / knee+elbow error: 8.85 /
15.4 deg before, 5.48 / 16.8 with the three. At 120 fps the right arm is now held (within 5 deg
at frame 40, where it was 35 deg behind); the failure at frame 47 is the left elbow: its true
shoulder twist turns by 27 deg while the elbow is straight, where the twist cannot be seen, and
when the elbow bends again the model bends it in the wrong plane. At 320x240 (``cuetrack bench
--suite paper``, all cues), where an arm is 4-5 px wide, a limb is lost at 51 / 17 / 14 / 11
instead of 53 / 16 / 11 / 10, mean 27.1 / 21.2 / 19.8 / 23.5 instead of 19.3 / 27.7 / 44.1 /
32.0 deg: better except at 120 fps.

The reach of the per-chain flows (``articulated_flow_group_seed``, on for bodies). A chain's own
pyramid stops where its ROI gets small, and a thin limb's mask vanishes at the coarse levels:
one step of 5 frames (24 fps) from the true pose, flow only, the arms' flow found 19 % of their
motion (median 19 px) on its own, 50 % with one flow over the whole silhouette, 63 % when each
chain's flow starts from that whole-silhouette flow. The same measurement showed a flow kernel
fault: a mask pixel without a 4-neighbour in the mask (a thin part of a chain's render touching
the rest only diagonally) was solved from its data term alone, which is nearly singular along an
image edge, and sent one core flow to 1e8 px; such pixels now take the harmonic extension of
their neighbours. Rigid objects rarely have such pixels: the demo's poses are identical, the
RBOT-style set went from 97.2 / 96.0 / 92.8 / 88.8 to 97.3 / 96.1 / 93.2 / 88.3 % success at S =
1 / 2 / 3 / 4, and the teapot among moving occluders, without occlusion detection, is now lost
at frame 89, where an occluder had disturbed it to 3 deg before. The first failure
of the Table II analogue moves by tens of frames with any small change, so ``bench_table2.py
--reset`` counts failures instead: every frame with a knee or elbow error above 30 deg or a
limb's mean vertex error above 10 cm is one, and tracking restarts from the true pose there.
640x480, 4 cameras, all cues, 180 frames at 120 fps, at 120 / 40 / 30 / 24 fps:

| chain flows | failures | mean knee+elbow (deg), failed frames included |
|---|---|---|
| on their own | 5 / 18 / 22 / 24 (of 179 / 59 / 44 / 35 frames) | 1.47 / 3.83 / 5.77 / 8.65 |
| started from the whole silhouette's flow | 3 / 12 / 14 / 17 | 1.46 / 3.17 / 4.99 / 6.20 |

Almost every failure is an arm (a limb's vertex error, not a knee), at each rate in the same
phases of the gait. Two causes seen: the dark, weakly shaded forearm in front of the dark torso
or behind it, where the flow finds a fraction of a 16-20 px motion at a confidence no lower than
where it is right (40 fps, one step, per camera: 1 % and 25 % of the motion found in two views,
84 % and 71 % in the others); and the shoulder twist while an elbow is straight (above). Without
restarts (3 consecutive frames over the limits): first failure 44 / 6 / 8 / 5 -> 45 / 30 / 28 /
20, mean 8.1 / 22.9 / 27.9 / 39.7 -> 6.3 / 13.4 / 28.9 / 30.1 deg.

Limbs beyond the flow's reach (``articulated_chain_search``, on for bodies; not in the paper).
At 24 fps an arm swings 20-60 px between frames. The per-chain flow found 0-50 % of that (median
endpoint error about 24 px, with the chain's mask, a dilated mask, the whole ROI or robust
smoothness alike), and the region cue does not bring back a limb that is 5-22 cm off after the
prediction. In every failing frame examined, the photometric cost of the limb's frame-t pixels
in frame t+1 was lowest near the true angles; with the true angles of the arms put in after the
prediction (an oracle) the arms ended 0.85 cm off on average instead of 6.6. Hence a search of
each limb's angles on that cost after the prediction (:mod:`cuetrack.cues.chain_search`). Two
ways to use its result, one step from the true pose at 12 frames of 24 fps (mean error of the
worse arm, 10.0 cm without the search; initial step 8 deg, shift 2 px): computing the flow
again from the searched pose and solving the prediction again, 2.07 cm (even a flow started
from the exact pose drifts 5-12 px on a limb that frame t+1 hides, and its smoothness lags
across the elbow); taking the searched angles and leaving the limb's flow and SIFT
correspondences out of the refinement, 0.54 cm (with one refinement round, see below for
more rounds). Table II analogue (640x480, 4
cameras, all cues, 180 frames), at 120 / 40 / 30 / 24 fps:

| search | restarted after failures: failures, mean knee+elbow (deg) | without restarts |
|---|---|---|
| off | 3 / 12 / 14 / 17; 1.46 / 3.17 / 4.99 / 6.20 | lost at 45 / 30 / 28 / 20 |
| second flow, step 8, shift 2 px | 3 / 1 / 1 / 2; 1.38 / 2.16 / 2.47 / 1.39 | lost at (not run) / 141 / 48 / (not run) |
| step 8 deg, shift 2 px | 1 / 0 / 0 / 1; 1.19 / 1.31 / 1.38 / 1.07 | lost at 93 / - / - / 140 |
| step 8 deg, shift 0.5 px | 0 / 0 / 0 / 2; 0.85 / 1.11 / 1.08 / 1.49 | lost at - / - / - / 90 |
| step 16 deg, shift 0.5 px (defaults) | 0 / 0 / 0 / 0; 0.85 / 1.08 / 1.15 / 1.19 | tracked at every rate |

(lost at: first frame, 120 fps numbering, of 3 over the limits; "-": tracked to the end.) With the
defaults, knees / elbows 0.6 / 1.1, 0.9 / 1.2, 0.9 / 1.4 and 0.8 / 1.6 deg, joint positions 3.4 /
3.7 / 3.5 / 3.8 mm (paper: 4.46 / 4.29 / 4.73 / 5.83 deg). With seed 1 (another stretch of the
mocap, heading and surroundings), restarted after failures, at 24 / 30 fps: 19 / 19 failures without
the search, 3 / 1 with an initial step of 8 deg, 2 / 2 with 16 (mean 1.58 / 1.07 deg). There, with
step 8, the first 24 fps step put the right arm 11 cm off at a cost equal to the truth's (shoulder
twist and elbow trade places on a dark forearm): the photometric cost alone cannot tell them apart.
In dark, low-contrast clothing (``--preset running-4cam-dark``, restarted after failures) limbs are
still lost: 1 / 2 / 6 / 11 failures at 120 / 40 / 30 / 24 fps (mean 1.89 / 1.93 / 3.02 / 4.20 deg);
without the search 19 / 19 / 22 at 40 / 30 / 24 fps (3.35 / 4.96 / 6.51 deg; 120 fps not run). Time,
one 24 fps step in 4 views: 0.64 -> 1.10 s per frame (the search 0.47 s, about 1600 cost evaluations
for the five limbs). At 320x240, where an arm is 4-5 px wide (``bench_table2.py --size 320x240
--frames 180``, all cues): lost at 27 / 27 / 8 / 5, mean 14.3 / 21.1 / 25.1 / 32.7 deg without the
search; with it tracked at 40 / 30 / 24 fps (1.98 / 2.15 / 2.30 deg) and lost at 158 at 120 fps
(2.39 deg). In ``cuetrack bench --suite paper`` (320x240) the right elbow drifts from frame 85 at
120 fps (9.1 deg mean) without meeting the suite's failure criterion: the shoulder twist turns while
the search's samples, taken at the drifting frame-t pose, keep the cost below the truth's (the
photometric cost follows the estimate's own error). waving-2cam (2 views, 320x240, paper suite):
mean joint error 5.1 -> 2.3 deg. (These measurements predate the two changes below.)

Refinement rounds on bodies. The refinement stops when a round moves the model by less than
``refinement_tol`` of its diameter (3.4 mm on a body). Measured as the mean over all vertices, a
body stopped after 1.1 rounds per frame (24 fps, all cues) while a limb still moved by
centimetres: a forearm moving 1 cm moves a body's vertices by about 1 mm on average. The
tolerance now applies to the largest per-segment mean (:func:`cuetrack.tracking.refine.
largest_segment_motion`): 2.4 rounds per frame, 84 -> 191 ms of refinement, 1.31 -> 1.53 s per
frame (4 views, 640x480, 20 frames at 24 fps, interleaved). With the rounds that allows, the
contour alone pulled a searched limb away where it is thin: at 320x240 (an arm 4-5 px wide), in
16 rounds of one frame, a right arm went from 2.8 to 12 cm off, each round a little further (from
the true pose the same refinement settles within 1 cm). So a searched limb keeps its flow
correspondences, moved to where the searched angles project their points
(``chain_search.retarget_flow``), instead of dropping them. Where a limb is only 2-3 px wide
(200x150) the contour still bent an elbow away by 1-2 deg per round (12.8 deg mean elbow error
over 8 frames in two views, against 2.0 with the mean criterion): contour pixels of parts
narrower than 3 px are now left out (``articulated_min_part_width_px``; 3.0 deg). All cues,
``bench_table2.py``, mean knee+elbow error (deg) and failures, restarted after failures except
at 320x240:

| convergence, searched limb's flow, part width | 640x480, 120 / 40 / 30 / 24 fps | seed 1, 30 / 24 fps | dark, 120 / 40 / 30 / 24 fps | 320x240: first failure (120 fps frames) or mean, 120 / 40 / 30 / 24 fps |
|---|---|---|---|---|
| mean, dropped, 0 (before) | 0.85 / 1.08 / 1.15 / 1.19; 0 | 1.07 / 1.58; 2 / 2 | 1.89 / 1.93 / 3.02 / 4.20; 1 / 2 / 6 / 11 | 158; 1.98 / 2.15 / 2.30 |
| per segment, dropped, 0 | 0.78 / 0.78 / 0.95 / 1.00; 0 | 0.84 / 1.02; 2 / 1 | - / - / 2.70 / 3.17; 4 / 9 at 30 / 24 | 46 / 48 / 48 / 90 |
| per segment, moved, 0 | 0.83 / 0.95 / 0.90 / 1.13; 0 | 0.80 / 1.00; 2 / 1 | - / - / 3.70 / 3.79; 5 / 11 at 30 / 24 | 90; 1.67 / 2.46 / 2.26 |
| per segment, moved, 3 px (the defaults until the first-segment stage below) | 0.78 / 0.83 / 1.03 / 1.12; 0 | 0.77 / 0.90; 2 / 1 | 1.42 / 2.01 / 3.46 / 3.83; 4 / 5 / 5 / 11 | 90; 1.82 / 1.93 / 2.02 |
| per segment, moved, 5 px | | | | 90; 1.78 / 1.84 / lost at 40 |

(-: not run. The dark preset's failure counts vary by a few between near-identical settings,
one lost limb drags the next frames along; its arms, lost at 120 and 40 fps 4 and 5 times
against 1 and 2 before, are the one clear loss. The 120 fps elbow at 320x240, lost at 90 now,
drifted before as well, see above.) ``cuetrack bench --suite paper`` (320x240), before -> now:
all cues 9.06 (drifting, not failed) / 1.74 / 2.00 / 2.21 -> failed at 170 (9.23) / 1.97 / 1.66
/ 2.54 deg at 120 / 40 / 30 / 24 fps; region+flow 2.12 / 1.65 / 2.00 / 1.93 -> failed at 168 /
1.56 / 1.66 / 8.03 (worse at 24 fps, not examined yet); waving-2cam 2.28 -> 2.25 deg (elbows and
knees 3.53 -> 3.18).

The first segment first (``chain_search.proximal_first``). The suite's 24 fps region+flow
failure, traced (``bench_table2.py --size 320x240 --rates 24``, frame 8): the search put the
right arm 19 cm off, its elbow bent 49 deg the wrong way with the upper arm 18 deg off in
flexion, while the compass search started at the true angles settled in a basin of lower cost
(9.1 against 12.0). Over the whole chain the search can lower the cost by bending the distal
joints while the first segment is still off; on the first segment's samples alone it cannot. So
from each start the search also runs over the first segment's joints on its samples alone, then
over the whole chain, and the cheaper end wins (that frame: 1.5 cm off). All cues, before ->
with it (restarted after failures unless said): 640x480, 0 -> 0 failures, 0.78 / 0.83 / 1.03 /
1.12 -> 0.88 / 0.82 / 0.91 / 1.01 deg at 120 / 40 / 30 / 24 fps; seed 1 at 30 / 24 fps, 2 / 1
-> 1 / 1 failures; dark clothing, 4 / 5 / 5 / 11 -> 3 / 2 / 5 / 7 failures (1.42 / 2.01 / 3.46
/ 3.83 -> 1.31 / 1.70 / 1.93 / 2.43 deg); 320x240 without restarts, lost at 90 / 1.82 / 1.93 /
2.02 deg -> lost at 91 / 1.59 deg / lost at 144 / 2.22 deg. The new 30 fps failure at 320x240 is
the refinement's: the search left the right arm 3.5 cm off, then 16 rounds moved it 1.2-1.8 cm
each, steadily away, to 24.7 cm: the dark forearm slid out along a dark strip of background
above the ground, which the segmentation, following the model through the shape prior, took
as foreground (capping the rounds at 8 did not help). The right elbow's drift at 320x240 from
source frame 40 on is not the search's either: at 120 fps the arm drifts from 1 to 7 cm off
over frames 40-58 (shoulder twist 12 deg off) while the search is rarely taken (shifts under
0.5 px). ``cuetrack bench --suite paper`` (320x240), before -> with it: all cues failed at 170
/ 1.97 / 1.66 / 2.54 -> 3.04 / 1.93 / 1.61 / 1.79 deg (tracked at every rate), region+flow
failed at 168 / 1.56 / 1.66 / 8.03 -> 1.65 / 1.42 / 1.57 / 1.68, flow only failed at 58 / 4.01
/ 3.38 / 3.05 -> failed at 123 / 2.79 / 2.59 / 2.47; waving-2cam 2.25 -> 2.41 deg (elbows and
knees 3.18 -> 3.72). Time, 24 fps, 4 views, 640x480 (12 frames, interleaved): 1.15 -> 1.45 s
per frame, the search 0.46 -> 0.80 s.

Rounds that move more (``articulated_stop_when_motion_grows``). In that 320x240 failure the
rounds' largest per-segment motions were 8.8, 12.5, 12.2, 15.3, ... 23.0 mm: a refinement that
converges moves less each round. From the third round on, a round that moves some segment more
than the round before is now discarded and the refinement stops (bodies only). That frame: 2.3
cm off instead of 24.7. ``bench_table2.py``, all cues, before -> with it: 320x240 without
restarts, lost at 91 / 1.59 / lost at 144 / 2.22 -> lost at 91 / 1.84 / 2.01 / 1.80 deg;
restarted after failures, dark clothing 3 / 2 / 5 / 7 -> 2 / 0 / 2 / 9 failures (1.31 / 1.70 /
1.93 / 2.43 -> 1.25 / 1.03 / 1.47 / 3.43 deg), seed 1 at 30 / 24 fps 1 / 1 -> 1 / 1 (0.85 /
0.91 -> 0.86 / 0.94), 640x480 0 -> 0 failures (0.88 / 0.82 / 0.91 / 1.01 -> 0.88 / 0.82 /
0.91 / 0.98 deg). The paper-suite numbers above predate this stop.

Rounds that drift under an occluder (``refinement_keep_best_min_rounds``). On the occluders
preset (2 cameras) frame 24 was 0.9 mm off after its first round, and each further round moved
it 2-3 mm the same way, to 38 mm after 16; frames 118-119 passed within 0.3 mm of the true pose
on their way to 12-15 mm. The contour next to the occluder pulls along a direction the rest of
the contour hardly constrains (the segmentation's agreement with the silhouette stayed within
0.002 over those rounds, so it cannot pick the round). On the RBOT-style occlusion variant the
same happens after restarts from the truth: 5.6 -> 25.7 mm over 10 rounds, with 60 % of the
contour masked. Among the rounds' starting poses and the last, the previous frame's object and
background colours pick a good one. RBOT-style set (100 frames), success at S = 1 / 2 / 3 / 4,
before -> at least 3 rounds (the default) / 5 rounds / only unsettled refinements (all 16
rounds): occlusion 90.2 / 86.7 / 81.1 / 72.9 -> 93.2 / 89.3 / 84.1 / 69.8 | 92.4 / 89.3 /
84.1 / 72.9 | 90.2 / 85.7 / 81.8 / 72.9 %; noisy 99.5 / 98.5 / 94.7 / 87.5 -> 99.5 / 99.0 /
95.5 / 87.5 | 99.5 / 98.5 / 94.7 / 84.4 | 99.5 / 98.5 / 94.7 / 86.5 %; dynamic light 99.7 /
99.5 / 98.5 / 95.8 -> 100 / 99.5 / 99.2 / 96.9 (3 rounds); regular 99.7 / 100 / 100 / 100 ->
100 / 100 / 100 / 99.0 (3 rounds). The detector also fires without an occluder (with 3 rounds
the rule acted in 59 of the 396 regular frames at S = 1 and changed the pose in 33), and there
it helps too: mean error of the tracked frames at S = 1, regular 0.70 deg / 1.1 mm -> 0.62 /
0.9, dynamic light 0.79 / 1.2 -> 0.59 / 0.9, occlusion 1.63 / 5.5 -> 1.46 / 3.0 (at S = 4
1.67 / 4.8 -> 1.26 / 3.0), noisy 0.88 -> 0.96 deg. Without the occlusion condition the colours
also chose where nothing hides the object, and badly under heavy noise: stereo-noise sigma =
80, region only (no occlusion detection), frame 86 kept a round 17.5 mm off where the last was
0.9 mm (failure at 145 -> 87). Choosing unsettled rounds by that agreement instead of the
colours: occlusion 89.9 / 85.2 / 79.5 / 71.9 %, noisy 84.4 % at S = 4. Handing the occluded
area to the segmentation as well (``occlusion_masks_segmentation``) is worse, see its entry in
the config. The paper suite, before -> with 3 rounds (same machine): occluders with occlusion detection tracked to the end (before: over the limits at
frame 24, 38 mm off), mean vertex error 1.35 -> 0.75 mm; waving-2cam 3.59 -> 2.48 deg (elbows
and knees 6.39 -> 3.85); teapot turntable with 50 % uniform noise 2.88 -> 2.73 deg; teabox-fast
all cues 0.31 -> 0.30 deg; under heavy noise a little worse: stereo-noise sigma = 60 / 80, all
cues 0.70 / 0.92 -> 0.87 / 1.04 deg, region+SIFT 0.72 / 0.95 -> 0.89 / 1.75 (still tracked to
the end). Table II at 320x240, all cues 1.45 / 1.60 / 1.92 / 1.67 -> 1.39 / 1.58 / 2.07 / 1.64
deg at 120 / 40 / 30 / 24 fps, region+flow 1.62 / 1.74 / 1.58 / 1.54 -> 1.74 / 1.95 / 2.08 /
2.25 (on bodies the detector fires at self-occlusions).

Rounds that slide without an occluder (``refinement_keep_best_unsettled``). M3T's real frames
200 -> 201 (``benchmarks/bench_real_m3t.py``): a small green prism whose far corner the shampoo
bottle in front hides. The start pose's silhouette takes in the bottle's orange, the
segmentation gives the ambiguous corner up, the contour there pulls inward, and while the rest
of the outline holds, the prism slides away from the camera. The prediction (flow and SIFT) was
1.9 deg / 5 mm from the pose M3T's own tracker (region and depth) converges to; the 16 rounds
moved it 18, 17, 15, 7, 7, 3, ... mm, to 7.6 deg / 67 mm, never settling (the last rounds
jittered by 0.2-0.6 mm, above the 0.13 mm tolerance of a 67 mm object). The occlusion detector,
with no earlier frame, found nothing, so the rule above did not act. Choosing among the rounds'
starts and the last wherever all rounds ran unsettled keeps the prediction: 1.9 deg / 5.0 mm.
With the region cue alone the same choice kept 0.5 deg / 5.6 mm instead of 17 deg / 117 mm,
but there the rounds start at the last pose, and under heavy noise the colours prefer an early
round of a slow but right refinement: stereo-noise sigma = 80, region only, frame 86 kept a
round 17.5 mm off where the last was 0.9 mm (failure at frame 145 -> 87), as found for the
occlusion rule above. The choice is therefore made only where the motion cues' prediction
started the rounds. On the RBOT-style set every unsettled refinement had already been chosen
under the occlusion condition on the development set (identical results); on the held-out
objects it chose in 8 more of the 3344 frames, 237 -> 236 failed frames (the bottle's noisy
variant at S = 1: 96.0 -> 96.2 %). Paper suite: identical except the occluders without
occlusion detection, lost from frame 54 either way (67 instead of 70 frames over the limits);
waving-2cam had no unsettled refinement, and running-4cam-dark (320x240, 120 and 24 fps,
restarted after failures) gave identical results. What the rule does not fix: a static scene
made of the same two frames (``bench_real_m3t.py``'s second table) slides from the second step
on, because from there the rounds settle where the segmentation has given the hidden corner up
(93 mm off after 12 steps). Putting back the region densities of the kept round, so that the
next frame starts from those, did not help there and cost the RBOT-style development set 98 ->
111 failed frames. Going back to the rounds' start where the refined pose contradicts the
occlusion detector's learnt vertex appearance at 10 % more of the vertices than the start did
held the static prism (5-12 mm over the 12 steps), but on the development set (98 -> 100 failed
frames) it acted in 4 frames and undid a good refinement in all 4: under an occluder the right
pose can contradict more vertices than a wrong one.

Smoothness on clean frames (``FlowConfig.clean_smoothness_weight``,
``refinement_keep_best_long_rounds``). Under motion blur the prediction is where tracking fails:
on the RBOT-style set written at every 4th frame (about 10 deg per step) with the shutter open
half the frame interval, SIFT's median match count was 0 on three of the four objects (sharp:
5-48) and the flow's prediction started the refinement a median 3.3-6.1 deg off (sharp:
0.3-1.4), capturing 0.62-0.88 of the rotation; nearly every failed frame started outside the
RBOT limits. Flow-only steps from the true pose over a sweep of the flow's settings (warps, SOR
sweeps, pre-smoothing, edge fade, texture factor, gradient constancy) moved that error less than
alpha: 200 -> 100 took its median from 4.09 / 2.24 / 2.91 / 1.98 to 3.52 / 1.86 / 1.67 / 1.38
deg (teapot / tea box / spot / toy car; ``benchmarks/bench_one_frame.py --every 4 --motion-blur
0.5 --cues flow``, see ``FlowConfig``) and helped the sharp frames too. A smaller alpha lets
noise into the flow, so it falls only on clean frames. On M3T's prism (above) the smaller alpha
made the sliding rounds settle 65 mm off after 11 rounds instead of running unsettled to the
end, where the choice among the rounds had caught them; a rigid refinement that needs at least 8
rounds is now chosen among the same way (on the RBOT-style sets: development identical, held-out
objects 238 -> 241 failed frames). ``TrackerConfig.flow`` has the whole measurement.

Searched twice (``chain_search.after_refinement``). Dark clothing at 24 fps, restarted after
failures, lost a limb in 9 of 35 frames. For each failure the search's cost was also evaluated
at the true angles, once with the rest of the body at the predicted pose (as the search sees it)
and once with the whole body at the truth. In 5 of the 9 the true configuration was cheaper than
where the search ended (e.g. 2.2 against 3.6), but with the predicted torso the true arm angles
cost 6.5: the torso was off, the search made up for it in a wrong basin, and the refinement,
while it corrected the torso, kept the limb there. In the other 4 the search's end was cheaper
than the truth (the photometric cost of uniformly dark sleeves is ambiguous). The limbs are now
searched again from the refined pose, and where one moves the refinement runs again from there,
with the same cues. Moving that limb's flow correspondences to the second search's result as
well (as ``retarget_flow`` does after the first search) doubled the search's pull: at 320x240
the second search takes some limb in almost every frame for a sub-pixel to 4 px correction
toward its photometric optimum, and an arm drifted (at 24 fps the right arm 3 -> 11 cm off over
frames 8-11, against 1.4 -> 3.3 cm with one search). ``bench_table2.py``, all cues, one search
-> two [with the flow moved again]: 640x480 restarted after failures, 0 -> 0 [0] failures, 0.88
/ 0.82 / 0.91 / 0.98 -> 0.75 / 0.90 / 0.72 / 0.85 [0.81 / 0.73 / 0.78 / 0.88] deg at 120 / 40 /
30 / 24 fps; dark clothing at 30 / 24 fps 2 / 9 -> 2 / 7 [0 / 5] failures (1.47 / 3.43 -> 1.43 /
2.62 [0.95 / 2.59] deg), at 120 / 40 fps 2 / 0 -> [2 / 0]; seed 1 at 30 / 24 fps 1 / 1 -> 1 / 1
[1 / 1] failures (0.86 / 0.94 -> 0.84 / 0.89 [1.05 / 0.86] deg); 320x240 without restarts, lost
at 91 / 1.84 / 2.01 / 1.80 deg -> 1.80 / 1.93 / 2.03 deg / lost at 55 [lost at 94 / lost at 150
/ 1.92 deg / lost at 55] (120 fps numbering): tracked at 120 fps, and the same right-arm failure
at 24 fps. ``cuetrack bench --suite paper`` (320x240, 60 frames), one search -> two [with the
flow moved again]: all cues 2.77 / 1.62 / 1.83 / 1.61 -> 1.45 / 1.60 / 1.92 / 1.67 [2.43 / 1.48
/ 1.93 / 1.73] deg, region+flow 2.13 / 6.14 / 1.63 / 1.64 -> 1.62 / 1.74 / 1.58 / 1.54 [1.40 /
1.73 / 1.46 / 1.64] (in the 40 fps run with one search the body's mean vertex error had risen
from 8 to 37 mm from frame 30 on, under the suite's failure limits); but waving-2cam (upper
body, 2 views) 2.25 -> 3.59 [2.42] deg mean joint error, elbows and knees 3.48 -> 6.39 deg,
still tracked: over frames 55-87 the body's mean vertex error climbs to 51 mm and recovers (at
most 23 mm with one search). Taking the second search's result only where it moves the limb by
more than 2 px (instead of ``min_shift_px``) brought waving-2cam back to 2.30 deg, and dark
clothing at 24 fps back to 9 failures (2 at 30 fps), so it is not done. At 640x480 the same
motion tracks with either (waving-2cam, 100 frames, mean joint error 0.86 deg with one search,
0.89 with two): at 320x240 the forearm is 3-4 px wide and, bent toward the two frontal cameras,
lags the true elbow by up to 25 deg with one search as well, which the second search can turn
into a wrong shoulder twist. Keeping the second pass only where the searched limbs' contour
correspondences are no longer than after the first pass (weighted mean length) gave 2.55 deg
on waving-2cam at 320x240, but 5 instead of 2 failures for dark clothing at 30 fps (7 at 24)
and 0.79 / 0.75 / 0.76 / 0.93 deg at 640x480: the lengths differ by a few hundredths of a pixel
(0.3-0.5 px each), too little to choose by, so it is not done either. Time per frame
(interleaved, 640x480, all cues): full body in 4 views 1.30 -> 1.75 s at 120 fps and 1.45 ->
2.50 s at 24 fps, upper body in 2 views 0.64 -> 1.24 s.

Tried against drift under occlusion and noise, and not adopted (RBOT-style set, 100 frames,
success at S = 1 / 2 / 3 / 4; the defaults gave 98.2 / 97.0 / 94.7 / 88.3 %). Where the
RBOT-style teapot is partly hidden, its rotation drifts by about 0.4 deg per frame while the
translation stays within 1 mm; the true occlusion masks in place of the detector's did not
help (5 failures in 99 frames either way), so the cause is the silhouette, not the detector.
(1) A Tikhonov prior of every refinement round toward the prediction
(``SolverConfig.pose_prior_weight``): see its entry. (2) More keyframes for the SIFT anchors
(a new one wherever the view has turned by 20 deg from each stored one, up to 24 per camera,
the 2 nearest matched): 98.0 / 97.0 / 93.9 / 87.3 %, teapot turntable 1.41 -> 1.49 deg (the
keyframes inherit the error of the pose they were taken at). (3) Steps after a frame's first
reusing its densities instead of re-estimating them: region only 43 -> 38 ms per frame
(stereo-noise), but 97.8 / 96.3 / 94.1 / 84.6 % (noisy at S = 4: 87.5 -> 77.1 %).
Tracked without resets, the drift is a rotation about an axis in the image plane, which the
silhouette left visible barely constrains. The teapot, its spout hidden, turns about the
camera's vertical axis at +2.5 deg per frame and is tracked at about +2.0. The toy car, its
rear hidden, tips about the horizontal axis and drifts by 1 deg per frame from frame 10. So
only the texture cues can hold those rotations, and on the teapot they cannot. Its interior is
untextured and shaded, and there the optical flow overestimates the image motion by 10-20 %
(OpenCV's DIS flow does the same, 0.8 px at 3-8 px of motion: brightness constancy leaves it
ambiguous). SIFT keeps 7-12 matches. With true occlusion masks the teapot drifts the same way
(7 deg by frame 12). A better detector (colour, see ``OcclusionConfig``), constant-velocity
extrapolation (``motion_model`` 0.5 or 1) or the settings of the README's row changed the
frames where the objects are first lost by at most 3 (teapot 16-19, car 15-23, spot 32-33, tea
box 33-40). The faster appearance update (``occlusion.update_rate`` 0.2 -> 0.5) does not move
them either, but finds the teapot again (from frame 70 on within 4.2 deg).

Occluders found by colour (``occlusion_by_colour``, ``occlusion_masks_motion``; not in the
paper). On the RBOT-style occlusion variant most failures began in the prediction: of 820
frames at S = 1-4 on the development set, 18 % started the refinement outside the RBOT limits
(0.5 % on the regular variant, same motion), and the share rose with the hidden fraction of the
silhouette (9 % under a tenth hidden, 55 % at half to 70 %). Three measurements with the true
occlusion masks (failed frames at S = 1-4 together, development set, 81 with the detector):
true masks for the contour instead of the detector's, 73; the flow and SIFT correspondences
whose pixel in the new frame lies under the occluder left out, 52 (held-out objects: 136 ->
98); both, 40. So the flow that followed the occluder mattered most, and the appearance model
could not find the occluder: at the tracked poses it flagged 0.36-0.47 of the hidden pixels,
at a precision of 0.34-0.71. A colour histogram of the object against the surroundings does
better (:mod:`cuetrack.cues.colour_occlusion`, its Notes). ``bench_occlusion.py`` (along the
true poses, 59 frames, the four objects pooled), appearance model alone -> with the colour
test: precision 0.60 -> 0.71, recall 0.40 -> 0.70, F1 0.48 -> 0.70, false alarms without an
occluder 1.5 -> 1.9 % of the silhouette. Both now act together:
the colour test adds its finds to r(x) and to the contour mask, and the motion cues'
correspondences that land in the mask at the prediction leave the refinement, the prediction
solved again from itself without them. RBOT-style set (100 frames), success at S = 1 / 2 / 3 /
4, before -> after: development set 98.3 / 97.6 / 95.4 / 92.2 -> 99.2 / 98.6 / 96.8 / 94.0 %
(99 -> 63 failed frames; occlusion 93.4 / 90.8 / 86.4 / 80.2 -> 97.0 / 94.9 / 92.4 / 86.5 %,
noisy 16 -> 17 failed frames), held-out objects 95.9 / 93.8 / 89.2 / 81.5 -> 97.5 / 95.8 / 90.7
/ 83.3 % (241 -> 186; occlusion 88.9 / 83.7 / 77.3 / 68.8 -> 94.7 / 92.9 / 81.8 / 76.0 %, the
duck 40 -> 17 and the banana 52 -> 27 failed frames there; regular and dynamic light 17 -> 19,
noisy 88 -> 85). Apart, on the occlusion variant (failed frames at S = 1-4, development /
held-out): neither 81 / 136, the colour test alone 56 / 101, the motion cues masked with the
appearance model alone 75 / 124, both 45 / 82. With the appearance model alone, leaving the
motion cues out without solving the prediction again gave 84 on the development set, and
solving it again a second time, from a new detection at the new prediction, 85. Bodies keep
the appearance model alone (the config entry has their numbers). Cost, frames alternated in
one process (one camera, 640x480): all cues on teabox-fast 92.7 -> 94.9 ms per frame (median
ratio 1.08; the occlusion stages 6.7 -> 14.0 ms: the test twice, the prediction solved and
rendered again); region only on stereo-noise 46.2 -> 46.7 ms (ratio 0.99). Tracked without
resets (the occlusion scenes written as BOP, ``--suite bop``), the four objects' ADD AUC is
36.8-96.5 %, 70.8 % on average; the code before this and before the flow's smaller clean-frame
smoothness weight had 33.5-79.6 %, 46.9 %.

What the remaining RBOT-style failures are (development set 63, held-out objects 186 failed
frames over S = 1-4, after the colour test). Occlusion: the spot's 21 of the development set's
45 lie in frames 28-45 and 92-96, where the tea box hides 15-82 % of its silhouette (more than
half in 8 of those 14 frames); the bottle's frames 32-40 (held-out) have 60-91 % of it hidden,
and the part left visible, its dark red base, has the background's colours. Noise (sigma 25
after a 1 px blur): SIFT finds no match on the bottle (25 per frame on the clean variant) and
the flow's confidence falls to a seventh, so the rotation about the bottle's axis, which only
texture shows, drifts by about 0.3 deg per frame (most failures are 4-6 deg about that axis); a
1-3 px blur before SIFT gave fewer consistent matches, not more. One step from the true pose at
S = 4 that rotation grows 1.3-1.6 deg per step (about 0 on clean frames): the flow falls short
of the motion over the dark bottle (its x component 0.6 of 1.2 px short inside the true
silhouette; 0.28 px on clean frames; unbiased on a textured synthetic disc), and so do KLT
features (0.45 / 0.83 px short, clean / noisy). Not changed by the flow's alpha (100, 800), its
denoising, boundary fade, gradient weight or epsilon, more warps, NLM denoising or a high-pass
input; eroding the flow's domain cut the lag of a flow-only pair to a third (2.02 -> 0.72 deg per
frame) but tracked worse (23 -> 42 deg drift). On clean frames the bottle, whose grey values
spread 15 levels (the other seven objects 37-60), lost every SIFT match in steps 24-36 at S =
4: the detector's contrast threshold now scales with a dull object's spread
(``SiftConfig.contrast_reference_std``; held-out objects 170 -> 154 failed frames, the bottle
alone changing). On the thin banana the
prediction is off in depth: one step from the true pose (frames 20-35 of the noisy variant, S =
1) it starts the refinement 6.5 mm nearer the camera on average (1.2 mm on the clean variant)
while the object moves 2.8 mm away per frame (tracked, the refinement runs 8.9 rounds per frame
on that variant at S = 1, 4.6 on the clean one, all 16 in 16 of 99 frames); the flow's
smoothness shrinks the flow's divergence, the image of a depth motion, as it shrinks the
rotation (alpha = 800: 2.8 mm; the data term kept up to the mask's edge: 9.9 mm; samples kept 3
px from the contour instead of 6: 4.3 mm). Motion blur (every 4th frame, shutter half open, S =
1): of 79 failed frames in 384, 6 are regular, 13 dynamic light, 21 noisy and 39 occlusion
frames, so blur alone costs little; the failed frames start a median 5.6 px off (1.8 px for the
others), 32 of them more than 10 px. Tried and not adopted (failed frames, development set /
held-out objects): arbitrating every prediction against the last pose, not only one the motion
cues disagree with, 63 / 180; a second refinement from the last pose with the region cue alone,
keeping the pose whose silhouettes explain the image better, 74 on the development set; other
weights and smoothness in the config entries of ``flow``, ``fusion`` and ``region``.

Known occluders (``occluders`` of :meth:`Tracker.step`, :meth:`start` and :meth:`reset`;
:class:`cuetrack.tracking.multi.MultiObjectTracker`; not in the paper). RBOT's occlusion variant
is also evaluated with its occluding squirrel tracked alongside (the "modeled" occlusion runs of
SRT3D's RBOT evaluation). Where another known object's render lies nearer the camera than the
object's surface (outside the silhouette: than the surface's median depth), its pixels, grown by
``occlusion_contour_margin_px``, join the occlusion detector's finds: no contour correspondences
or region term there, flow and SIFT matches landing there dropped, counted as background by the
region densities and learnt by neither the colour test nor the appearance model (in the first frame too, where
the RBOT-style occluder already hides 4-16 % of the objects). The RBOT-style set's occluder is
now written with its mesh and poses, and ``cuetrack bench --suite rbot`` adds the row
``d_occlusion_modelled``: the same images, the occluder tracked too from its true first pose and
restarted where it fails (it never did). Failed frames over S = 1-4, occlusion variant:
development set 46 -> 21 (success 96.7 / 94.9 / 92.4 / 86.5 -> 99.2 / 97.4 / 97.0 / 90.6 %),
held-out objects 79 -> 48 (95.5 / 91.8 / 81.8 / 78.1 -> 98.0 / 95.9 / 90.2 / 80.2 %); on the
held-out objects the occluder at its true pose instead of tracked also gave 48, tracked and
used in the frames' steps only (not in what the first frame and the restarts learn) 52. The
frames still failing have most of the object hidden. Two objects tracked take 1.6-1.8 times
the single object's time per frame. Without restarts (the development objects' occlusion
scenes written as BOP scenes, ``cuetrack bench --suite bop``, experiment ``bop_known``), ADD AUC
54.7 / 36.8 / 96.5 / 95.3 % (toy car, spot, tea box, teapot; the first two lost at frames 22
and 37) -> 97.4 / 98.3 / 97.5 / 96.7 %, the box in front 99.6-99.7 % either way. A known
object outside every view waits until its given pose shows it wholly (the module docstring of
:mod:`cuetrack.tracking.multi` says why).

Where a region-only frame's time goes (issue 4's 15 ms per frame). Stereo-noise, one camera,
640x480, on a busy machine: a frame runs 2.6 rounds; a round renders the model (about 1.7 ms,
2.3 before its back faces were culled), runs the region step (8 ms: the level set's 5 + 10
iterations with three re-initialisations 4.3 ms, the densities 1.0, the regularised matching
2.0, Phi0 1.1) and solves (0.9 ms, 2.3 before). Two of those costs were overhead, not work. (1)
The solver's general loop spent about a millisecond per solve in small array calls around its
compiled pass over the points; a rigid solve without priors is now one compiled call
(:func:`cuetrack.solver._rigid_gauss_newton`; ``bench_solver.py``, 600 correspondences: 0.99 ->
0.23 ms per solve, the same iterations, poses equal within 1e-15). (2) The rasteriser drew every
triangle and let the z-buffer throw the far half away; a closed rigid mesh now skips its back
faces (``Model.back_face_sign``; the 5 856-face spot covering 14 000 pixels: 1.70 -> 0.55 ms per
raster pass, the same pixels). The two versions side by side in one process, frames alternated:
region only 0.90 of the time per frame on stereo-noise (54 -> 43 ms median) and 0.92 on
teabox-fast, all cues 0.95 and 0.98, the contour lines (``region.method="lines"``, 10 solves per
frame) 0.75 on stereo-noise; the same poses (within 7e-16; the lines within 1e-7), and on the
RBOT-style set the same failed frames per object. The rest is the paper's own work per round; 15
ms would need about 1.3 rounds per frame. Tried again and not adopted: later rounds of a frame
reusing the first round's densities, as in (3) above (RBOT-style set: 98 -> 123 failed frames;
stereo-noise 1.51 -> 1.32 deg mean); leaving out only their iterations at the previous densities
(98 -> 103 failed frames); more level-set iterations per round so that fewer rounds are needed
(15 or 20 instead of 10: still 2.6 rounds, 1.51 -> 1.66 / 1.84 deg mean on stereo-noise).
Measured again after the colour occlusion test (development set 63 failed frames with the
defaults; stereo-noise region only 27.6 ms per frame on a quiet machine): later rounds keeping
the last round's densities for their 10 iterations, 79 failed frames, 0.86 of the time per frame
(frames alternated in one process), teabox-fast with all cues 0.24 -> 0.32 deg mean (one camera,
30 frames); later rounds without the iterations at the previous densities, 72 failed frames,
24.5 ms; ``refinement_tol`` 0.004, 2.62 -> 2.10 rounds and 0.91 of the time, stereo-noise 1.51
-> 1.66 deg and teabox-fast 0.24 -> 0.27 deg; ``refinement_extrapolate``, 73 failed frames.

Region alone at constant velocity (``region_only_motion_model``, ``region_only_motion_smoothing``;
not in the paper). With motion cues the motion model cost the RBOT-style set (``motion_model``
above), but region alone has no prediction: every frame began at the last pose, and the level set,
moving the contour about a pixel per iteration, had to find the whole motion in up to 16 rounds.
Starting at the last pose moved on by the last frame's motion leaves it the change of velocity: on
Table I's stereo-noise region alone now tracks to the end at every σ (it failed at frames 190 / 188
/ 146 / 145 at σ = 20-80), the RBOT-style development set fails in 834 instead of 1164 frames (the
held-out objects in 1103 instead of 1479), and a frame takes fewer rounds (the config entry has the
numbers). The 15 ms of issue 4 are still not reached.

Small objects (``small_object_size_px``). The same RBOT-style objects rendered at half size
(``cuetrack bench --suite rbot --size 320x256``, 36-95 px across) fail three times as often as
at full size: 191 failed frames over S = 1-4 against 63 on the development objects, 461 against
186 on the held-out ones, most of them from a prediction already outside the limits; the errors
of the frames kept grow more than twofold (the tea box's median translation error 0.77 -> 4.07
mm, a 3 mm bias away from the camera that builds up over the run, though one step from the
true pose the refinement ends 0.0 mm off in depth). Tracking the half-size images upsampled
back to full size recovers much of it, so the loss is in the pixel scale of the cues rather than
in the images' information; cameras that see the object smaller than 100 px at the start are
therefore upsampled (bicubic), except under heavy or impulse noise. Interpolation hides the
noise from the cues' own estimates, so they take the level measured on the images as given and
smooth by radii scaled to the working pixels (:meth:`_in_working_pixels`); with that the noisy
variants gain too (half size: 44 -> 22 and 209 -> 133 failed frames). The config entries have
the numbers; nothing tried at the given size came near (they list what). Why the solver's
objective was not the cause of the banana's depth lag under noise either: solving the prediction
for the pixel reprojection error instead of Eq. (4)'s point-to-line distance, whose residuals
shrink as a point nears the camera, left it as it was (6.5 -> 6.6 mm nearer the camera one step
from the true pose); so did solving it without SIFT (6.4 mm): the lag is in the flow.

Lost-track detector: a frame is flagged ``"lost"`` when the segmentation agrees with the
projected silhouette by less than ``lost_agreement_threshold`` (IoU, the lowest over the
cameras), when the refinement used every allowed round without settling
(``lost_if_unconverged``; the config doc has the measured detection and false-alarm rates),
when no pose could be estimated and no contour was found, or when the model leaves every view;
in the last case the frame keeps the last pose (``pose_reverted`` in the diagnostics), since an
object seen in the last frame does not leave every view in one frame.

Only this module wires the stages together: cues never call the solver.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from cuetrack.camera import Camera
from cuetrack.correspondences import Correspondences
from cuetrack.cues.colour_occlusion import ColourOcclusion
from cuetrack.cues.contour_lines import line_agreement, solve_without_outlier_lines
from cuetrack.cues.noise_level import estimate_noise_level
from cuetrack.errors import ConfigError, CuetrackError, InputError
from cuetrack.fusion import fuse
from cuetrack.geometry.chain import Pose
from cuetrack.geometry.twist import exp_twist, log_transform, rotation_angle_between
from cuetrack.io.sequence import pose_record
from cuetrack.model.mesh import Model, simplified_model
from cuetrack.render.tracking import TrackingRender, hidden_by, render_tracking
from cuetrack.solver import GaussNewtonSolver
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.refine import largest_segment_motion, mean_vertex_motion, refine_initial_pose


@dataclass
class FrameResult:
    """What the tracker returns for one frame.

    Attributes
    ----------
    frame : int
    pose : Pose
    status : str
        ``"initial"``, ``"ok"``, ``"lost"`` (the lost-track detector fired) or ``"bad_frame"``
        (an unusable image: the predicted pose is returned).
    diagnostics : dict
        Per-cue correspondence counts and total weights, solver iterations and residuals,
        the lost-track measure, ``refinement_start`` (with the region cue: the pose the
        refinement started from, the motion cues' prediction or the last pose, as a line of
        ``poses.jsonl`` without the frame; :func:`cuetrack.eval.metrics.evaluate_run` tells
        from it whether a failure came from the prediction or from the refinement),
        ``flow_second_pass`` (``"kept"`` or ``"rejected"`` where the second flow pass ran), and
        ``timings_ms``: wall-clock ms per stage, in order
        ``input`` (checks, noise filter, grey), ``sift``, ``sift_pose`` (SIFT's pose, the
        flow's start), ``flow`` (both passes), ``prediction``, ``chain_search`` (articulated models: the
        photometric limb search), ``contour_occlusion`` (render at the prediction,
        occluders masking the contour), ``refinement``, ``occlusion`` (final render, appearance
        update).
    renders : list of TrackingRender
        Tracking renders at the final pose in the given cameras (for overlays; the cues may
        work in upsampled ones, ``small_object_size_px``).
    """

    frame: int
    pose: Pose
    status: str
    diagnostics: dict = field(default_factory=dict)
    renders: list = field(default_factory=list)


_MIN_FLOW_GROUP_PIXELS = 20  # smaller groups (a hand at the image border) give no flow
# ``small_object_size_px``: smaller factors only resample the images (the 99.8 px teapot of the
# RBOT-style set, upsampled by 1.002: 63 -> 76 failed frames over S = 1-4)
_MIN_UPSAMPLE = 1.25


@dataclass
class _Rounds:
    """What :meth:`Tracker._refinement_rounds` ends with."""

    pose: Pose
    num_rounds: int = 0
    exhausted: bool = False  # every allowed round ran without the pose settling
    solve: object = None  # the last kept round's SolverResult
    contour_corrs: list = field(default_factory=list)
    renders: list | None = None  # renders of ``pose`` where the rounds made them, else None


def segment_parents(tree) -> np.ndarray:
    """Per segment, the index of the segment it hangs from (-1 for the root)."""
    segment_of_joint = {seg.joint: i for i, seg in enumerate(tree.segments)}
    parents = np.full(len(tree.segments), -1, int)
    for i, seg in enumerate(tree.segments):
        joint = seg.joint
        while joint >= 0:  # up the joint chain to the next joint that moves a segment
            joint = tree.joints[joint].parent
            if joint in segment_of_joint:
                parents[i] = segment_of_joint[joint]
                break
    return parents


def flow_groups(tree, mode: str) -> np.ndarray:
    """Per segment, the group whose pixels share one optical flow (``articulated_flow_groups``).

    ``"chains"``: the core (the root and every segment hanging from the core that branches
    into two or more segments: pelvis and torso of a body) is one group, and each chain hanging
    from the core (head, an arm, a leg) is another. ``"segments"``: one group per segment.
    ``"none"``: a single group.
    """
    n = len(tree.segments)
    if mode == "none":
        return np.zeros(n, int)
    if mode == "segments":
        return np.arange(n)
    parents = segment_parents(tree)
    children = np.bincount(parents[parents >= 0], minlength=n)
    group = np.full(n, -1, int)
    core = np.zeros(n, bool)
    count = 1
    for i in np.argsort([_depth(parents, k) for k in range(n)], kind="stable"):
        p = parents[i]
        if p < 0 or (core[p] and children[i] >= 2):
            core[i], group[i] = True, 0
        elif core[p]:
            group[i], count = count, count + 1
        else:
            group[i] = group[p]
    return group


def _depth(parents: np.ndarray, index: int) -> int:
    depth = 0
    while parents[index] >= 0:
        index, depth = parents[index], depth + 1
    return depth


def to_grey(image: np.ndarray) -> np.ndarray:
    """float32 grey values on the 0-255 scale."""
    image = np.asarray(image)
    if image.ndim == 3:
        if image.shape[2] == 4:
            image = image[..., :3]
        image = cv2.cvtColor(image.astype(np.float32), cv2.COLOR_RGB2GRAY)
    return image.astype(np.float32)


class Tracker:
    """Combined region- and motion-based tracker for one model seen by a camera rig.

    Parameters
    ----------
    model : Model
        Rigid or articulated model.
    cameras : sequence of Camera
    config : TrackerConfig
        Cue switches and every stage's parameters.

    Feed frames one at a time: :meth:`start` with the first images and the initial pose, then
    :meth:`step` for every new set of images (one image per camera, colour RGB or grey).

    Attributes
    ----------
    model : Model
        The model tracked: the given one, or for a rigid mesh of more than
        ``config.max_faces`` triangles a simplified copy in the same model frame
        (:func:`~cuetrack.model.mesh.simplified_model`).
    source_model : Model
        The model as given.
    """

    def __init__(self, model: Model, cameras: list[Camera], config: TrackerConfig | None = None):
        self.cameras = list(cameras)
        if not self.cameras:
            raise InputError("expected at least one camera, got none")
        # the cameras as given (the images' sizes); ``cameras`` are those the cues work in,
        # scaled up where the object is small (``small_object_size_px``, set in start())
        self.input_cameras = list(self.cameras)
        # per camera: working pixels per given pixel, and the noise level of the frame as given
        # where the working image is enlarged (None where it is not: the cues measure it)
        self._scales = [1.0] * len(self.cameras)
        self._input_noise: list[float | None] = [None] * len(self.cameras)
        self.config = config or TrackerConfig()
        self.source_model = model
        self.model = simplified_model(model, self.config.max_faces) if isinstance(model, Model) else model
        self.solver = GaussNewtonSolver(self.config.solver)
        self._cues = self._build_cues()
        self.frame = -1
        self.pose: Pose | None = None
        self._previous_images = None
        self._previous_grey = None
        self._renders: list[TrackingRender] | None = None
        self._segment_flow_groups: np.ndarray | None = None
        self._occluded_vertices: list[np.ndarray] | None = None
        self._colour_occlusion: ColourOcclusion | None = None
        self._colour_fractions: list[float] = []
        self._keep_maps: list[np.ndarray | None] = [None] * len(self.cameras)
        self._sift_caches = None
        if "sift" in self.config.cues:
            from cuetrack.cues.sift import SiftFeatureCache

            self._sift_caches = [SiftFeatureCache(max_entries=2) for _ in self.cameras]
        self._use_keyframes = (
            "sift" in self.config.cues and self.config.sift_keyframe and not self.model.is_articulated
        )
        self._keyframes = None
        # per camera: the object's box in the last frame, how far its corners moved, SIFT matches
        self._object_boxes: list = [None] * len(self.cameras)
        self._box_motion: list = [None] * len(self.cameras)
        self._sift_counts: list = [None] * len(self.cameras)
        self._sift_margins: list = [None] * len(self.cameras)
        # the last frame's motion (root in the object's frame, joint-angle change) for
        # ``motion_model`` (kept only when it is on; averaged over the frames with
        # ``region_only_motion_smoothing``); None after a (re)start, a skipped or a lost frame
        self._last_motion: tuple[np.ndarray, np.ndarray] | None = None
        threads = self.config.num_threads or min(len(self.cameras), os.cpu_count() or 1)
        self._pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 and len(self.cameras) > 1 else None

    def _map(self, function, *iterables) -> list:
        """``function`` over the cameras' items, on a thread per camera where enabled (the numba
        kernels and OpenCV release the GIL)."""
        if self._pool is None:
            return list(map(function, *iterables))
        return list(self._pool.map(function, *iterables))

    def close(self) -> None:
        """Release the worker threads."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    # -- set-up ---------------------------------------------------------------------------
    def _build_cues(self) -> dict:
        cfg = self.config
        cues = {}
        if "region" in cfg.cues:
            from cuetrack.cues.region import RegionCue

            cues["region"] = [RegionCue(cfg.region) for _ in self.cameras]
        if cfg.occlusion_detection and ("flow" in cfg.cues or "sift" in cfg.cues):
            from cuetrack.cues.occlusion import AppearanceModel, spread_vertices

            cues["occlusion"] = AppearanceModel(
                self.model.vertices.shape[0], len(self.cameras), config=cfg.occlusion
            )
            # the vertices whose appearance is modelled (all, or an even subset of a large mesh)
            self._appearance_vertices = spread_vertices(self.model.vertices, cfg.occlusion.max_vertices)
        return cues

    def _check_images(self, images) -> list[np.ndarray]:
        """The images as arrays, checked against the given cameras."""
        if len(images) != len(self.cameras):
            raise InputError(f"expected {len(self.cameras)} images (one per camera), got {len(images)}")
        out = []
        for camera, image in zip(self.input_cameras, images):
            image = np.asarray(image)
            if image.ndim not in (2, 3) or image.shape[:2] != (camera.height, camera.width):
                raise InputError(
                    f"expected a {camera.width}x{camera.height} image for camera `{camera.name}`, "
                    f"got shape {image.shape}"
                )
            out.append(image)
        return out

    def _working_images(self, images, renders, diagnostics: dict | None) -> list[np.ndarray]:
        """Checked images as the cues take them: cleaned of impulse noise (:meth:`_condition`)
        and resized to the working cameras, each enlarged one's noise level first measured as
        given, in ``renders``' region of interest (working pixels) scaled back."""
        images = self._condition(self._check_images(images), diagnostics)
        out = []
        for c, (working, image) in enumerate(zip(self.cameras, images)):
            scale = self._scales[c]
            self._input_noise[c] = None
            if scale != 1:
                roi = None
                if renders[c].mask.any():
                    x0, y0, x1, y1 = renders[c].roi
                    roi = (math.floor(x0 / scale), math.floor(y0 / scale),
                           math.ceil(x1 / scale), math.ceil(y1 / scale))
                self._input_noise[c] = estimate_noise_level(image, roi)
                image = cv2.resize(image, (working.width, working.height), interpolation=cv2.INTER_CUBIC)
            out.append(image)
        return out

    def _in_working_pixels(self, c: int, config):
        """A region or flow config for camera ``c``'s working images: where they are enlarged,
        with the noise level measured as given and the noise-adaptive smoothing's radii scaled
        by the enlargement (the noise is spread over that many more pixels)."""
        scale = self._scales[c]
        if scale == 1:
            return config
        noise = self._input_noise[c] if config.noise_level is None else config.noise_level
        return replace(
            config, noise_level=noise, denoise_per_grey_level=config.denoise_per_grey_level * scale,
            max_denoise_sigma=config.max_denoise_sigma * scale,
        )

    def _choose_working_cameras(self, images, pose: Pose) -> list[float]:
        """``small_object_size_px``: each camera scaled up where the object at ``pose`` is
        smaller than that and its image has neither impulse noise nor more noise than
        ``small_object_max_noise``; returns the scales (1 where a camera is kept as given), also
        kept in ``_scales``."""
        from cuetrack.cues.impulse_noise import median_kernel

        cfg = self.config
        self.cameras = list(self.input_cameras)
        scales = self._scales = [1.0] * len(self.cameras)
        if cfg.small_object_size_px <= 0 or cfg.small_object_max_upsample <= 1:
            return scales
        for c, camera in enumerate(self.input_cameras):
            render = render_tracking(self.model, pose, camera, compute_sdf=False)
            size = math.sqrt(np.count_nonzero(render.mask))
            scale = min(cfg.small_object_size_px / size, cfg.small_object_max_upsample) if size else 1.0
            if (
                scale >= _MIN_UPSAMPLE
                and not median_kernel(images[c], cfg.impulse_noise)
                and estimate_noise_level(images[c], render.roi) <= cfg.small_object_max_noise
            ):
                width, height = round(camera.width * scale), round(camera.height * scale)
                self.cameras[c] = camera.with_size(width, height)
                scales[c] = round(width / camera.width, 4)
        return scales

    def _renders_for_result(self, pose: Pose, renders: list[TrackingRender]) -> list[TrackingRender]:
        """A result's renders in the given cameras' pixels (overlays draw them on the images):
        the working renders where a camera is kept as given, rendered again where it is not."""
        if all(a is b for a, b in zip(self.cameras, self.input_cameras)):
            return renders
        margin = self.config.roi_margin_px

        def given(camera, working, render):
            return render if working is camera else render_tracking(self.model, pose, camera, margin=margin)

        return self._map(given, self.input_cameras, self.cameras, renders)

    def _condition(self, images: list[np.ndarray], diagnostics: dict | None) -> list[np.ndarray]:
        """Clean frames whose noise is impulse-like (:mod:`cuetrack.cues.impulse_noise`); the
        diagnostics' ``median_filter`` lists the window size per camera."""
        from cuetrack.cues.impulse_noise import median_kernel, restore

        kernels = [median_kernel(image, self.config.impulse_noise) for image in images]
        if diagnostics is not None and any(kernels):
            diagnostics["median_filter"] = kernels
        return [restore(image, k, self.config.impulse_noise) if k else image for image, k in zip(images, kernels)]

    def _render_all(self, pose: Pose) -> list[TrackingRender]:
        margin = self.config.roi_margin_px
        return self._map(lambda camera: render_tracking(self.model, pose, camera, margin=margin), self.cameras)

    def _check_pose_value(self, pose) -> None:
        if not isinstance(pose, Pose):
            raise InputError(f"expected a Pose, got {type(pose).__name__}")
        self.model.tree.check_angles(pose.joint_angles)

    def _check_pose(self, pose: Pose) -> list[TrackingRender]:
        """Validate an initial pose; returns its renders."""
        self._check_pose_value(pose)
        world2object = np.linalg.inv(pose.object2world)
        low, high = self.model.vertices.min(axis=0), self.model.vertices.max(axis=0)
        for camera in self.cameras:
            centre = world2object[:3, :3] @ camera.center_world + world2object[:3, 3]
            if np.all((centre > low) & (centre < high)):
                raise InputError(
                    f"expected every camera outside the model, got camera `{camera.name}` inside "
                    "its bounding box at the initial pose (a mesh in millimetres needs a model "
                    "scale of 0.001)"
                )
        renders = self._render_all(pose)
        if not any(r.mask.any() for r in renders):
            raise InputError("expected the initial pose to show the object in at least one camera, got it outside every view")
        return renders

    # -- public API -----------------------------------------------------------------------
    def start(
        self, images, pose: Pose, frame: int = 0, refine: bool | None = None, occluders=None
    ) -> FrameResult:
        """Initialise on the first frame with a known pose.

        With ``refine`` (default ``config.initial_refinement``) the pose is first refined on
        these images with the region cue alone, coarse to fine
        (:func:`cuetrack.tracking.refine.refine_initial_pose`);
        the result's pose is the refined one and its diagnostics' ``initial_refinement`` say
        what the refinement did. A refinement that loses the object from every view keeps the
        given pose. ``occluders``: known objects in front, as for :meth:`step`; what they hide
        is not learnt as the object's colours or appearance, nor used by the initial refinement.
        """
        self._check_pose_value(pose)
        occluders = _check_occluders(occluders)
        self.cameras = list(self.input_cameras)
        images = self._check_images(images)  # as given
        scales = self._choose_working_cameras(images, pose)
        self._renders = self._check_pose(pose)
        images = self._working_images(images, self._renders, None)
        diagnostics: dict = {"frame": frame}
        if any(scale != 1 for scale in scales):
            diagnostics["working_scale"] = scales
        if self.model is not self.source_model:
            diagnostics["model_simplified"] = {
                "faces": len(self.model.faces), "vertices": len(self.model.vertices),
                "source_faces": len(self.source_model.faces),
            }
        if self.config.initial_refinement if refine is None else refine:
            pose, diagnostics["initial_refinement"] = self._refine_initial_pose(images, pose, occluders)
        self.frame = frame
        self.pose = pose
        self._previous_images = images
        self._previous_grey = [to_grey(im) for im in images]
        self._previous_u8 = [np.clip(g, 0, 255).astype(np.uint8) for g in self._previous_grey]
        known = self._known_occlusion(self._renders, occluders) if occluders else [None] * len(self.cameras)
        self._learn_region_densities(self._renders, images, self._previous_grey, known)
        self._occluded_vertices = [np.zeros(self.model.vertices.shape[0], bool) for _ in self.cameras]
        self._keep_maps = [None] * len(self.cameras)
        self._keyframes = self._keyframe_features(self._renders) if self._use_keyframes else None
        self._track_boxes(self._renders, restart=True)
        self._last_motion = None
        self._colour_occlusion = None
        if "occlusion" in self._cues and self.config.occlusion_by_colour and not self.model.is_articulated:
            # the object's colours as the given pose shows them (the first frame is unoccluded)
            self._colour_occlusion = ColourOcclusion(self.config.colour_occlusion)
            for c, render in enumerate(self._renders):
                if render.mask.any():
                    self._colour_occlusion.learn(c, images[c], render.mask, render.roi, known[c])
        if "occlusion" in self._cues:
            appearance = self._cues["occlusion"]
            compared = self._appearance_inputs(images, self._previous_grey)
            for c, render in enumerate(self._renders):
                tested = self._modelled_visible(render)
                if known[c] is not None:
                    tested = tested & ~_vertices_in(render, known[c])
                appearance.initialise(c, compared[c], render.vertices_pixels, tested, mask=render.mask, roi=render.roi)
        if occluders:
            self._hide_known(self._renders, known)
        return FrameResult(frame, pose, "initial", diagnostics, self._renders_for_result(pose, self._renders))

    def _refine_initial_pose(self, images, pose: Pose, occluders=()) -> tuple[Pose, dict]:
        """:func:`refine_initial_pose` of ``pose``: the pose to start from (the given one if the
        refined one leaves every view) and the diagnostics."""
        if "region" not in self.config.cues:
            raise ConfigError(f"expected the region cue for the initial refinement, got cues {list(self.config.cues)}")
        result = refine_initial_pose(self.model, self.cameras, images, pose, self.config, occluders)
        rotation, _ = pose_error(result.pose, pose)
        summary = result.summary() | {
            "change_deg": round(rotation, 3),
            "vertex_change_mm": round(1e3 * mean_vertex_motion(self.model, pose, result.pose), 2),
        }
        renders = self._render_all(result.pose)
        if not any(r.mask.any() for r in renders):
            summary["kept_given_pose"] = True
            return pose, summary
        self._renders = renders
        return result.pose, summary

    def reset(self, images, pose: Pose, frame: int, occluders=None) -> FrameResult:
        """Restart from a known pose (e.g. after a failure in the RBOT protocol).

        What the tracker has learnt of the object is kept: the appearance model of the occlusion
        detector (updated at the new pose where it finds the object unoccluded) and the
        first frame's SIFT anchors. A failure often happens under an occluder; taking the
        reset frame as the new appearance would make the occluder part of the object.
        """
        if self.pose is None or self._occluded_vertices is None:
            return self.start(images, pose, frame, occluders=occluders)
        occluders = _check_occluders(occluders)
        renders = self._check_pose(pose)
        images = self._working_images(images, renders, None)
        grey = [to_grey(im) for im in images]
        known = self._known_occlusion(renders, occluders) if occluders else None
        self._learn_region_densities(renders, images, grey, known)
        if "occlusion" in self._cues:
            self._update_appearance(renders, self._appearance_inputs(images, grey), images, known)
        if known is not None or "occlusion" not in self._cues:
            self._hide_known(renders, known or [None] * len(renders))
        self.frame = frame
        self.pose = pose
        self._renders = renders
        self._track_boxes(renders, restart=True)
        self._last_motion = None
        self._previous_images = images
        self._previous_grey = grey
        self._previous_u8 = [np.clip(g, 0, 255).astype(np.uint8) for g in grey]
        return FrameResult(
            frame, pose, "initial", {"frame": frame, "status": "reset"}, self._renders_for_result(pose, renders)
        )

    def _learn_region_densities(self, renders: list[TrackingRender], images, grey, known=None) -> None:
        """Forget the region cues' densities and learn them anew at a known pose's silhouettes,
        so the next frame starts at the previous frame's densities like every later one.
        ``known``: per camera, ROI pixels a known occluder hides (counted as outside)."""
        region_images = grey if self.config.region_grey else images
        for c, region in enumerate(self._cues.get("region", [])):
            region.reset()
            if renders[c].mask.any():
                region.config = self._region_config(c, renders[c])
                region.learn(c, region_images[c], renders[c], None if known is None else known[c])

    def _appearance_inputs(self, images, grey) -> list[np.ndarray]:
        """The images the occlusion detector compares: the colour ones with
        ``occlusion.colour``, else the grey values."""
        return images if self.config.occlusion.colour else grey

    def _update_appearance(self, renders: list[TrackingRender], images, colour_images, known=None) -> list[float]:
        """Occlusion test at ``renders``' pose, appearance update where unoccluded (Eqs. 9-10)
        and r(x) for the next frame; returns the occluded fraction of the visible vertices per
        camera. ``images``: per camera, what :meth:`_appearance_inputs` gives;
        ``colour_images``: the frame's images, for the colour test (``occlusion_by_colour``),
        which adds its finds to r(x) and learns the object's colours where r(x) = 1;
        ``known``: :meth:`_known_occlusion` of ``renders`` (vertices and pixels hidden by a
        known occluder are neither tested nor learnt)."""
        appearance = self._cues["occlusion"]
        fractions = []
        self._colour_fractions = []
        for c, render in enumerate(renders):
            tested = self._modelled_visible(render)
            hidden_known = None if known is None else known[c]
            if hidden_known is not None:
                tested = tested & ~_vertices_in(render, hidden_known)
            occluded, _ = appearance.detect_and_update(c, images[c], render.vertices_pixels, tested,
                                                       mask=render.mask, roi=render.roi)
            fractions.append(float((occluded & tested).sum()) / max(int(tested.sum()), 1))
            # r(x) of Eq. (7) for the next frame's flow and SIFT, computed once.
            keep_map = self._occlusion_weights(render, occluded) if occluded.any() else None
            colour, found = self._colour_occlusion, 0
            if colour is not None and render.mask.any():
                hidden = _union(None if keep_map is None else keep_map == 0, hidden_known)
                by_colour = colour.detect_and_learn(c, colour_images[c], render.mask, render.roi, hidden,
                                                    self._input_noise[c])
                if by_colour is not None and by_colour.any():
                    keep_map = (~by_colour).astype(np.float32) if keep_map is None else keep_map * ~by_colour
                    found = int(by_colour.sum())
            self._colour_fractions.append(round(found / max(int(render.mask.sum()), 1), 4))
            self._keep_maps[c] = keep_map
            self._occluded_vertices[c] = self._vertex_decisions(render, occluded, keep_map)
        return fractions

    def _known_occlusion(self, renders: list[TrackingRender], occluders) -> list[np.ndarray | None]:
        """Per camera, the ROI-sized bool map of the render's pixels that a known occluder
        (``(model, pose)`` pairs, see :meth:`step`) hides, grown like the occlusion detector's
        finds (``occlusion_contour_margin_px``); None where none does. Inside the silhouette an
        occluder hides a pixel where it is nearer the camera than the object's surface there;
        outside it, where it is nearer than the median depth of the object's surface (there the
        object may move in behind it)."""
        grow = int(self.config.occlusion_contour_margin_px)
        return self._map(lambda render: hidden_by(render, occluders, grow), renders)

    def _hide_known(self, renders: list[TrackingRender], known) -> None:
        """r(x) and the occluded vertices for the next frame's flow and SIFT (at ``renders``,
        the frame's final pose) with the pixels ``known`` (:meth:`_known_occlusion`) hidden."""
        modelled = "occlusion" in self._cues  # else nothing else sets them: start from none
        for c, (render, hidden) in enumerate(zip(renders, known)):
            keep_map = self._keep_maps[c] if modelled else None
            occluded = self._occluded_vertices[c] if modelled else np.zeros(self.model.vertices.shape[0], bool)
            if hidden is not None:
                keep_map = (~hidden).astype(np.float32) if keep_map is None else keep_map * ~hidden
                occluded = occluded | (render.visible_vertices & _vertices_in(render, hidden))
            self._keep_maps[c] = keep_map
            self._occluded_vertices[c] = occluded

    def _modelled_visible(self, render: TrackingRender) -> np.ndarray:
        """(V,) bool: the visible vertices whose appearance the occlusion detector models."""
        return render.visible_vertices & self._appearance_vertices

    def _vertex_decisions(self, render: TrackingRender, occluded: np.ndarray, keep_map) -> np.ndarray:
        """Occlusion decisions at every vertex from those at the modelled ones: a visible
        vertex is occluded where r(x) = 0 at its pixel."""
        if keep_map is None or self._appearance_vertices.all():
            return occluded
        out = occluded.copy()
        index = np.flatnonzero(render.visible_vertices & ~self._appearance_vertices)
        pixels = np.rint(render.vertices_pixels[index] - render.offset).astype(np.int64)
        height, width = keep_map.shape
        inside = (pixels[:, 0] >= 0) & (pixels[:, 1] >= 0) & (pixels[:, 0] < width) & (pixels[:, 1] < height)
        index, pixels = index[inside], pixels[inside]
        out[index] = keep_map[pixels[:, 1], pixels[:, 0]] == 0
        return out

    def step(self, images, occluders=None) -> FrameResult:
        """Track one new frame; returns its pose and diagnostics.

        ``occluders``: other objects whose poses in this frame are known, as ``(model, pose)``
        pairs (e.g. objects tracked alongside, :class:`cuetrack.tracking.multi.MultiObjectTracker`;
        not in the paper). Where one of them lies in front of this object, the pixels count as
        hidden, as where the occlusion detector finds an occluder: contour correspondences and
        the region term are left out there, flow and SIFT matches landing there are dropped, and
        the appearance models learn nothing there (:meth:`_known_occlusion`).
        """
        if self.pose is None:
            raise InputError("expected start() before step()")
        occluders = _check_occluders(occluders)
        cfg = self.config
        timings: dict[str, float] = {}
        diagnostics: dict = {"frame": self.frame + 1}
        t0 = time.perf_counter()
        images = self._working_images(images, self._renders, diagnostics)
        grey = [to_grey(im) for im in images]
        grey_u8 = [np.clip(g, 0, 255).astype(np.uint8) for g in grey]  # SIFT now, frame t next time
        timings["input"] = 1e3 * (time.perf_counter() - t0)
        previous_pose = self.pose
        extrapolated = self._extrapolated(previous_pose)

        # Steps 2-4: motion cues between t and t+1, then the prediction.
        # SIFT runs first: where it yields a pose (rigid models; ``articulated_sift_guess``),
        # that pose seeds the flow (initial flow = the model's projected motion), which lets
        # the variational flow handle motions beyond its coarse-to-fine reach.
        flow_corrs: list[Correspondences] = []
        sift_corrs: list[Correspondences] = []
        pose = extrapolated
        t0 = time.perf_counter()
        if "sift" in cfg.cues:
            sift_corrs = self._sift_correspondences(grey_u8)
            diagnostics["sift_search_margin_px"] = list(self._sift_margins)
        timings["sift"] = 1e3 * (time.perf_counter() - t0)
        t0 = time.perf_counter()
        guess = None
        seeds = cfg.articulated_sift_guess or not self.model.is_articulated
        if seeds and sum(len(c) for c in sift_corrs) >= cfg.min_sift_for_flow_guess:
            guess, sift_corrs = self._robust_solve([], [], sift_corrs, pose)
            if guess is not None and not self._consistent(guess, sift_corrs):
                diagnostics["sift_guess_rejected"] = True
                guess = None
        timings["sift_pose"] = 1e3 * (time.perf_counter() - t0)
        t0 = time.perf_counter()
        if "flow" in cfg.cues:
            seed = guess.pose if guess is not None else (None if extrapolated is previous_pose else extrapolated)
            flow_corrs = self._flow_correspondences(grey, seed, images)
        timings["flow"] = 1e3 * (time.perf_counter() - t0)

        t0 = time.perf_counter()
        prediction = None
        second_flow_ms = 0.0  # the second flow pass, timed with the flow
        predicted_renders = None  # (pose, its renders) where the second pass rendered them
        if flow_corrs or sift_corrs:
            start = guess.pose if guess is not None else pose
            prediction, kept = self._robust_solve([], flow_corrs, sift_corrs, start)
            consistent = self._consistent(prediction, kept)
            if not consistent and prediction is not None and prediction.pose_estimated and cfg.arbitrate_predictions:
                # the motion cues disagree: keep their pose only if the new image agrees with it
                consistent = self._explains_image_better(prediction.pose, images, grey)
                diagnostics["prediction_arbitrated"] = "prediction" if consistent else "last pose"
            second_pass = cfg.flow_second_pass == "always" or (cfg.flow_second_pass == "unseeded" and guess is None)
            second_pass = second_pass and not self.model.is_articulated
            if consistent and second_pass and flow_corrs and prediction.pose_estimated:
                # the flow again, started from (and smoothed about) the prediction's model flow
                t1 = time.perf_counter()
                again_flow = self._flow_correspondences(grey, prediction.pose, images, about_start=True)
                second_flow_ms = 1e3 * (time.perf_counter() - t1)
                timings["flow"] += second_flow_ms
                diagnostics["flow_second_pass"] = "rejected"
                if again_flow:
                    again, again_kept = self._robust_solve([], again_flow, sift_corrs, prediction.pose)
                    if self._consistent(again, again_kept):
                        # where the image says little, the flow follows its start (and its
                        # errors): keep the new pose only if its silhouettes explain the new
                        # images at least as well
                        candidates = [self._render_all(prediction.pose), self._render_all(again.pose)]
                        scores = self._silhouette_scores(candidates, images, grey)
                        better = scores is None or scores[1] >= scores[0]
                        if better:
                            prediction, kept = again, again_kept
                            diagnostics["flow_second_pass"] = "kept"
                        predicted_renders = (prediction.pose, candidates[1 if better else 0])
            if consistent:
                pose = prediction.pose
                flow_corrs = [c for c in kept if c.cue == "flow"]
                sift_corrs = [c for c in kept if c.cue == "sift"]
            else:
                # The motion cues disagree among themselves (e.g. an occluder moved in): keep the
                # last pose and refine with the region cue alone.
                diagnostics["prediction_rejected"] = True
                flow_corrs, sift_corrs = [], []
        timings["prediction"] = 1e3 * (time.perf_counter() - t0) - second_flow_ms
        diagnostics["prediction"] = _solver_summary(prediction)

        # Not in the paper: limbs beyond the flow's reach, searched photometrically.
        t0 = time.perf_counter()
        if self.model.is_articulated and cfg.articulated_chain_search and "flow" in cfg.cues:
            pose, flow_corrs, sift_corrs = self._search_chains(
                pose, previous_pose, extrapolated, grey, flow_corrs, sift_corrs, diagnostics
            )
        timings["chain_search"] = 1e3 * (time.perf_counter() - t0)

        # Occlusion at the predicted pose in the new frame: contour correspondences under an
        # occluder describe the occluder's outline, not the object's, and are left out.
        t0 = time.perf_counter()
        occluded_full = None
        renders = None
        if "region" in cfg.cues or occluders:
            # the last frame's final renders are those of its pose: reuse them when the
            # refinement starts there (no prediction, or the prediction was rejected)
            same = pose is previous_pose and self._renders is not None and len(self._renders) == len(self.cameras)
            if same:
                renders = list(self._renders)
            elif predicted_renders is not None and predicted_renders[0] is pose:
                renders = predicted_renders[1]
            else:
                renders = self._render_all(pose)
        if "region" in cfg.cues and "occlusion" in self._cues and cfg.occlusion_masks_contour:
            occluded_full = self._occluded_pixels(renders, self._appearance_inputs(images, grey), images)
        if occluders:
            known = self._known_occlusion(renders, occluders)
            diagnostics["known_occluded_fraction"] = [
                round(float(np.count_nonzero(k & r.mask)) / max(int(r.mask.sum()), 1), 4) if k is not None else 0.0
                for k, r in zip(known, renders)
            ]
            occluded_full = [
                _union(None if occluded_full is None else occluded_full[c], None if k is None else r.paste(k, fill=False))
                for c, (k, r) in enumerate(zip(known, renders))
            ]
        if occluded_full is not None:
            masks_motion = cfg.occlusion_masks_motion and not self.model.is_articulated
            if masks_motion and (flow_corrs or sift_corrs):
                # flow and SIFT matches that land on the occluder in the new frame follow it:
                # left out, and the prediction solved again from itself without them
                count = sum(len(c) for c in flow_corrs + sift_corrs)
                flow_corrs = _outside_masks(flow_corrs, occluded_full)
                sift_corrs = _outside_masks(sift_corrs, occluded_full)
                dropped = count - sum(len(c) for c in flow_corrs + sift_corrs)
                diagnostics["motion_masked"] = dropped
                if dropped and pose is not previous_pose and (flow_corrs or sift_corrs):
                    again, _ = self._robust_solve([], flow_corrs, sift_corrs, pose)
                    if again is not None and again.pose_estimated:
                        pose = again.pose
                        renders = self._render_all(pose)
        timings["contour_occlusion"] = 1e3 * (time.perf_counter() - t0)

        # Step 5: refinement with region cues.
        t0 = time.perf_counter()
        num_refinements = 0
        exhausted = False  # every allowed round ran without the pose settling
        final_renders = None  # renders of the refined pose, where the refinement made them
        region_diag = {}
        last_solve = prediction
        contour_corrs: list[Correspondences] = []
        refinement_search_ms = 0.0  # the limb search after the refinement, timed apart
        if "region" in cfg.cues:
            regions = self._cues["region"]
            # the motion cues moved the pose: the previous frame's local densities, learnt
            # around the old silhouette, no longer fit the new one (``region_previous_densities``)
            moved = pose is not previous_pose
            motion = None
            if moved and cfg.region_previous_densities == "moved":
                motion = {c: self._silhouette_shift(old, new) for c, (old, new) in enumerate(zip(self._renders, renders))}
            for c, region in enumerate(regions):
                region.new_frame(None if motion is None else {c: motion[c]})
            region_images = grey if cfg.region_grey else images

            def region_step(c, render):
                if not render.mask.any():
                    return None
                regions[c].config = self._region_config(c, render, moved)
                hidden = None
                if cfg.occlusion_masks_segmentation and occluded_full is not None and occluded_full[c] is not None:
                    x0, y0, x1, y1 = render.roi
                    hidden = occluded_full[c][y0:y1, x0:x1]
                return regions[c].step(c, region_images[c], render, hidden)

            start_line = pose_record(self.frame + 1, pose, self.model.tree.joint_names).to_json()
            diagnostics["refinement_start"] = {k: v for k, v in start_line.items() if k != "frame"}
            rounds = self._refinement_rounds(
                pose, renders, flow_corrs, sift_corrs, region_step, occluded_full, region_diag, diagnostics,
                (images, grey),
            )
            if (
                self.model.is_articulated
                and cfg.articulated_chain_search
                and cfg.chain_search.after_refinement
                and "flow" in cfg.cues
                and rounds.solve is not None
            ):
                # the limbs searched again from the refined pose, whose torso the contour has
                # corrected; where a limb moves, the refinement runs again from there with the
                # same cues (Notes: "Searched twice")
                t1 = time.perf_counter()
                report = {}
                searched, _, _ = self._search_chains(
                    rounds.pose, previous_pose, extrapolated, grey, flow_corrs, sift_corrs, report
                )
                diagnostics["chain_search_after_refinement"] = report["chain_search"]
                search_ms = 1e3 * (time.perf_counter() - t1)
                timings["chain_search"] += search_ms
                refinement_search_ms += search_ms
                if searched is not rounds.pose:
                    again = self._refinement_rounds(
                        searched, self._render_all(searched), flow_corrs, sift_corrs, region_step,
                        occluded_full, region_diag, diagnostics, (images, grey),
                    )
                    again.num_rounds += rounds.num_rounds
                    again.solve = again.solve or rounds.solve
                    rounds = again
            pose, contour_corrs, final_renders = rounds.pose, rounds.contour_corrs, rounds.renders
            num_refinements, exhausted = rounds.num_rounds, rounds.exhausted
            if rounds.solve is not None:
                last_solve = rounds.solve
        timings["refinement"] = 1e3 * (time.perf_counter() - t0) - refinement_search_ms
        diagnostics["refinement_iterations"] = num_refinements
        diagnostics["refinement_converged"] = not exhausted
        diagnostics["solver"] = _solver_summary(last_solve)

        # Step 6: renders at the final pose, occlusion detection and appearance update.
        t0 = time.perf_counter()
        renders = final_renders if final_renders is not None else self._render_all(pose)
        left_every_view = not any(r.mask.any() for r in renders) and any(r.mask.any() for r in self._renders)
        if left_every_view:
            # an object seen in the last frame cannot have left every view in one frame: the
            # estimate has run away (behind a camera, far off); keep the last pose, flag the frame
            pose, renders = previous_pose, self._renders
            diagnostics["pose_reverted"] = True
        occluded_fraction = []
        known = self._known_occlusion(renders, occluders) if occluders else None
        if "occlusion" in self._cues:
            occluded_fraction = self._update_appearance(
                renders, self._appearance_inputs(images, grey), images, known
            )
        if known is not None or "occlusion" not in self._cues:
            # without the occlusion cue nothing else resets r(x): a frame without occluders clears it
            self._hide_known(renders, known or [None] * len(renders))
        timings["occlusion"] = 1e3 * (time.perf_counter() - t0)

        # Lost-track detector: agreement of the segmentation with the projected model.
        lost_measure = _lost_measure(region_diag)
        status = "ok"
        if lost_measure is not None and lost_measure < cfg.lost_agreement_threshold:
            status = "lost"
        if exhausted and cfg.lost_if_unconverged:
            status = "lost"
        if last_solve is not None and not last_solve.pose_estimated and not contour_corrs:
            status = "lost"
        if left_every_view or not any(r.mask.any() for r in renders):
            status = "lost"

        diagnostics.update(
            {
                "status": status,
                "cues": {
                    "contour": _counts(contour_corrs),
                    "flow": _counts(flow_corrs),
                    "sift": _counts(sift_corrs),
                },
                "region": {str(k): v for k, v in region_diag.items()},
                "occluded_fraction": occluded_fraction,
                **({"occluded_by_colour": self._colour_fractions} if self._colour_occlusion is not None else {}),
                "lost_measure": lost_measure,
                "timings_ms": {k: round(v, 3) for k, v in timings.items()},
            }
        )
        self.frame += 1
        keep_motion = self._motion_factor() > 0 and status != "lost"
        motion = _motion_between(previous_pose, pose) if keep_motion else None
        weight = cfg.region_only_motion_smoothing
        if motion is not None and self._last_motion is not None and weight < 1 and self._region_only_rigid():
            # the velocity as an exponential average of the frames' motions (twist coordinates)
            twist = weight * log_transform(motion[0]) + (1.0 - weight) * log_transform(self._last_motion[0])
            motion = (exp_twist(twist), motion[1])
        self._last_motion = motion
        self.pose = pose
        self._previous_images = images
        self._previous_grey = grey
        self._previous_u8 = grey_u8
        self._renders = renders
        self._track_boxes(renders)
        return FrameResult(self.frame, pose, status, diagnostics, self._renders_for_result(pose, renders))

    def _refinement_rounds(
        self, pose, renders, flow_corrs, sift_corrs, region_step, occluded_full, region_diag, diagnostics,
        frame_images=None,
    ) -> _Rounds:
        """Step 5: render -> region step per camera -> fusion -> solve, until the pose settles
        (``refinement_tol``), ``max_refinement_iter`` rounds ran, or (bodies,
        ``articulated_stop_when_motion_grows``) a round moves some segment more than the one
        before. ``renders`` are those of ``pose``; ``region_diag`` collects each camera's last
        region diagnostics; ``frame_images`` (images, grey) are the frame's, for
        ``refinement_keep_best_min_rounds``."""
        cfg = self.config
        tol = cfg.refinement_tol * self.model.diameter
        rounds = _Rounds(pose)
        last_change = math.inf
        occluded = occluded_full is not None and any(o is not None for o in occluded_full)
        min_rounds = cfg.refinement_keep_best_min_rounds
        keep_best = bool(min_rounds) and occluded and frame_images is not None
        # without an occluder the choice is made only where every round ran unsettled from a
        # prediction of the motion cues, whose correspondences take part in the rounds
        keep_unsettled = (
            cfg.refinement_keep_best_unsettled
            and frame_images is not None
            and bool(flow_corrs or sift_corrs)
        )
        visited = []  # with keep_best or keep_unsettled: (pose, renders) each round started from
        start_pose = pose  # anchor of the solver's priors (SolverConfig.*_prior_weight)
        for round_index in range(cfg.max_refinement_iter):
            if round_index > 0:
                renders = self._render_all(pose)
            if keep_best or keep_unsettled:
                visited.append((pose, renders))
            rounds.contour_corrs = []
            for c, out in enumerate(self._map(region_step, range(len(renders)), renders)):
                if out is not None:
                    corr = out[0]
                    if occluded_full is not None and occluded_full[c] is not None and len(corr):
                        source = np.round(corr.info["source_pixels"]).astype(int)
                        hidden = occluded_full[c][source[:, 1], source[:, 0]]
                        out[1]["num_occluded_contour"] = int(hidden.sum())
                        corr = corr.subset(~hidden)
                        agreement = line_agreement(corr) if hidden.any() else None
                        if agreement is not None:
                            # contour lines: the agreement of the lines the occluder leaves
                            out[1]["agreement"] = agreement
                    rounds.contour_corrs.append(corr)
                    # the frame's first round is the one that starts at frame t's densities
                    first = region_diag.get(c, out[1])["previous_frame_densities"]
                    region_diag[c] = out[1] | {"previous_frame_densities": first}
            fused = fuse(rounds.contour_corrs, flow_corrs, sift_corrs, cfg.fusion)
            if not fused:
                break
            result = self.solver.solve(
                self.model, self.cameras, fused, pose, prior_pose=start_pose
            )
            if result.pose_estimated:
                # contour lines (region.method="lines"): re-solved without the outlier lines
                result = solve_without_outlier_lines(
                    self.solver, self.model, self.cameras, fused, result, start_pose,
                    settled=lambda a, b: largest_segment_motion(self.model, a, b) < tol,
                )
            rounds.num_rounds += 1
            if not result.pose_estimated:
                rounds.solve = result
                break
            change = largest_segment_motion(self.model, pose, result.pose)
            if (
                cfg.articulated_stop_when_motion_grows
                and self.model.is_articulated
                and round_index >= 2
                and change > last_change
            ):
                # the rounds move the model more and more: keep the last round's pose (and
                # report its solve); the discarded round still counts as run
                diagnostics["refinement_stopped_growing"] = round_index
                break
            rounds.solve = result
            pose = result.pose
            if change < tol:
                break
            if (
                cfg.refinement_extrapolate
                and round_index > 0
                and change < 2 * tol
                and change * change < tol * last_change
            ):
                # linear convergence: the next round would move about change^2 / last_change
                break
            last_change = change
        else:
            rounds.exhausted = cfg.max_refinement_iter > 1
        long_rounds = 0 if self.model.is_articulated else cfg.refinement_keep_best_long_rounds
        slid = rounds.exhausted or (bool(long_rounds) and rounds.num_rounds >= long_rounds)
        if (keep_best and rounds.num_rounds >= min_rounds) or (keep_unsettled and slid):
            # the rounds went on while something hides part of the object (the contour next to
            # an occluder can drag the pose along a direction the rest hardly constrains), or
            # never settled (or, rigid, only after many rounds): keep the pose, of the rounds'
            # starts and the last, whose silhouettes explain the new images best by the colours
            # of the previous frame (the prediction arbitration's measure)
            visited.append((pose, self._render_all(pose)))
            scores = self._silhouette_scores([r for _, r in visited], *frame_images)
            if scores is not None:
                best_round = int(np.argmax(scores))
                pose, rounds.renders = visited[best_round]
                diagnostics["refinement_kept_round"] = best_round
        rounds.pose = pose
        return rounds

    def _search_chains(
        self, pose, previous_pose, extrapolated, grey, flow_corrs, sift_corrs, diagnostics
    ):
        """``articulated_chain_search``: each limb's joint angles searched photometrically
        between frame t and t+1 (:mod:`cuetrack.cues.chain_search`). A limb whose result is
        cheaper than the prediction and moves it by more than ``chain_search.min_shift_px``
        takes it; its SIFT matches are dropped and its flow correspondences moved to the
        searched pose (or dropped, ``chain_search.retarget_flow``). Returns the pose and the
        flow and SIFT correspondences to refine with."""
        from cuetrack.cues.chain_search import (
            ChainCost,
            chain_joints,
            chain_samples,
            search_chain,
            smooth_for_search,
        )

        config = self.config.chain_search
        tree = self.model.tree
        groups = flow_groups(tree, "chains")
        frame_t = [smooth_for_search(g, config) for g in self._previous_grey]
        frame_next = [smooth_for_search(g, config) for g in grey]
        if config.coarse_sigma > 0:
            sigma = config.coarse_sigma
            coarse_t = [smooth_for_search(g, config, sigma) for g in self._previous_grey]
            coarse_next = [smooth_for_search(g, config, sigma) for g in grey]
        angles = pose.joint_angles.copy()
        report, taken_segments = {}, []
        for group in range(1, int(groups.max()) + 1):
            joints = chain_joints(tree, groups, group)
            segments = np.flatnonzero(groups == group)
            samples = chain_samples(self._renders, frame_t, segments, config)
            if not joints or samples.count < _MIN_FLOW_GROUP_PIXELS:
                continue
            cost = ChainCost(tree, pose, joints, self.cameras, samples, frame_next, config)
            coarse = None
            if config.coarse_sigma > 0:
                coarse_samples = chain_samples(self._renders, coarse_t, segments, config)
                coarse = ChainCost(
                    tree, pose, joints, self.cameras, coarse_samples, coarse_next, config
                )
            candidates = {
                "prediction": pose.joint_angles[joints],
                "previous": previous_pose.joint_angles[joints],
            }
            if extrapolated is not previous_pose:
                candidates["extrapolated"] = extrapolated.joint_angles[joints]
            result = search_chain(cost, candidates, config, coarse)
            before, after = cost.project(pose.joint_angles[joints]), cost.project(result.angles)
            shift = max(
                float(np.percentile(np.linalg.norm(after[c] - before[c], axis=1), 90)) for c in before
            )
            name = tree.segments[int(segments[0])].name
            taken = result.cost < result.candidate_costs["prediction"] and shift > config.min_shift_px
            report[name] = {
                "start": result.start, "cost": round(result.cost, 3),
                "prediction_cost": round(result.candidate_costs["prediction"], 3),
                "shift_px": round(shift, 2), "evaluations": result.evaluations, "taken": bool(taken),
            }
            if taken:
                angles[joints] = result.angles
                taken_segments += list(segments)
        diagnostics["chain_search"] = report
        if not taken_segments:
            return pose, flow_corrs, sift_corrs
        # The flow and SIFT correspondences of a limb that the search moved describe the motion
        # that the search replaced (a fraction of it, or the motion of whatever the flow
        # followed instead). The flow's are moved to where the searched pose projects their
        # model points (``retarget_flow``): the limb keeps the flow's weight in the refinement,
        # now pulling toward the searched angles; otherwise they, like the SIFT matches, are
        # left out and the contour alone refines the limb.
        searched = Pose(pose.object2world, angles)
        if config.retarget_flow:
            flow_corrs = [self._retargeted(c, searched, taken_segments) for c in flow_corrs]
        else:
            flow_corrs = [c.subset(~np.isin(c.segment_ids, taken_segments)) for c in flow_corrs]
        sift_corrs = [c.subset(~np.isin(c.segment_ids, taken_segments)) for c in sift_corrs]
        return searched, [c for c in flow_corrs if len(c)], [c for c in sift_corrs if len(c)]

    def _retargeted(self, corr: Correspondences, pose: Pose, segments) -> Correspondences:
        """``corr`` with the pixels of its points on ``segments`` replaced by their projections
        at ``pose`` (points behind the camera are left out)."""
        on = np.isin(corr.segment_ids, segments)
        if not on.any():
            return corr
        world = self.model.tree.posed_points(pose, corr.points_model[on], corr.segment_ids[on])
        camera = self.cameras[corr.camera_index]
        local = camera.world_to_camera(world)
        ahead = local[:, 2] > 1e-6
        pixels = corr.pixels.copy()
        rows = np.flatnonzero(on)
        pixels[rows[ahead]] = camera.project_camera_points(local[ahead])
        keep = np.ones(len(corr), bool)
        keep[rows[~ahead]] = False
        return replace(corr, pixels=pixels).subset(keep)

    def _motion_factor(self) -> float:
        """``motion_model``; ``articulated_motion_model`` for an articulated model,
        ``region_only_motion_model`` for a rigid one tracked without a motion cue."""
        cfg = self.config
        if self.model.is_articulated:
            return float(cfg.articulated_motion_model)
        if self._region_only_rigid():
            return float(cfg.region_only_motion_model)
        return float(cfg.motion_model)

    def _region_only_rigid(self) -> bool:
        """A rigid model tracked without a motion cue (no flow, no SIFT)."""
        return not self.model.is_articulated and not {"flow", "sift"} & set(self.config.cues)

    def _extrapolated(self, pose: Pose) -> Pose:
        """``pose`` moved on by :meth:`_motion_factor` times the kept motion (``_last_motion``;
        itself where there is none)."""
        factor = self._motion_factor()
        if factor <= 0 or self._last_motion is None:
            return pose
        relative, joints = self._last_motion
        if factor < 1:
            relative = exp_twist(factor * log_transform(relative))
        angles = self.model.tree.clip_to_limits(pose.joint_angles + factor * joints)
        return Pose(pose.object2world @ relative, angles)

    def _track_boxes(self, renders: list[TrackingRender], restart: bool = False) -> None:
        """Remember each camera's object box and how far its corners moved since the last frame
        (unknown after a (re)start)."""
        from cuetrack.cues.sift import mask_bounding_box

        for c, render in enumerate(renders):
            box = mask_bounding_box(render.mask)
            if box is not None:
                box = np.add(box, (render.roi[0], render.roi[1], render.roi[0], render.roi[1]))
            last = self._object_boxes[c]
            self._box_motion[c] = (
                None if restart or box is None or last is None else float(np.abs(box - last).max())
            )
            self._object_boxes[c] = box
            if restart:
                self._sift_counts[c] = None

    def skip_frame(self, reason: str) -> FrameResult:
        """Account for an unusable frame: keep the pose, flag it (the next step uses the last good images)."""
        self.frame += 1
        self._last_motion = None
        renders = self._renders_for_result(self.pose, self._renders) if self._renders else []
        return FrameResult(self.frame, self.pose, "bad_frame", {"frame": self.frame, "status": "bad_frame", "reason": reason}, renders)

    # -- cues -----------------------------------------------------------------------------
    def _vertex_arrays(self):
        return self.model.vertices, self.model.vertex_segments

    def _flow_correspondences(
        self, grey, guess: Pose | None = None, images=None, about_start: bool = False
    ) -> list[Correspondences]:
        """Flow correspondences of every camera, the flow started from ``guess``'s model flow
        (and smoothed about it with ``about_start``) where given."""
        from cuetrack.cues.flow import compute_flow, flow_correspondences, translation_search

        cfg = self.config

        def one_camera(c, render):
            if not render.mask.any():
                return None
            initial_flow = None if guess is None else self._model_flow(render, guess)
            if initial_flow is None and cfg.flow_translation_search > 0 and not self.model.is_articulated:
                radius = max(cfg.flow.search_margin, cfg.flow_translation_search * np.sqrt(render.mask.sum()))
                pair = (self._previous_grey[c], grey[c])
                if cfg.flow_translation_search_colour and images is not None and images[c].ndim == 3:
                    pair = (self._previous_images[c], images[c])
                shift = translation_search(*pair, render.mask, render.roi, radius)
                if shift is not None:
                    initial_flow = np.empty(render.mask.shape + (2,), np.float32)
                    initial_flow[...] = shift[:2]
            flow_config = cfg.flow
            if self.model.is_articulated:
                flow_config = replace(
                    flow_config, boundary_data_px=cfg.articulated_flow_boundary_data_px,
                    clean_smoothness_weight=None,
                )
                if cfg.articulated_flow_smoothness > 0:
                    flow_config = replace(flow_config, smoothness_weight=cfg.articulated_flow_smoothness)
            if about_start:
                flow_config = replace(flow_config, smooth_about_initial=True)
            flow_config = self._in_working_pixels(c, flow_config)
            if initial_flow is not None:
                # Only the residual motion is left: a shallow pyramid keeps the coarse levels, where
                # object and background mix, from pulling the good start away.
                flow_config = replace(flow_config, max_levels=min(cfg.flow.max_levels, cfg.flow_levels_with_guess))
            keep_map = self._keep_maps[c]
            weights = None if keep_map is None else render.paste(keep_map, fill=1.0)
            if self.model.is_articulated and cfg.articulated_flow_groups != "none":
                return self._grouped_flow(c, render, grey, weights, flow_config, initial_flow)
            result = compute_flow(
                self._previous_grey[c], grey[c], mask=render.paste(render.mask, fill=False), weights=weights,
                roi=render.roi, config=flow_config, initial_flow=initial_flow,
            )
            sampling = cfg.flow_sampling
            if sampling == "auto":
                sampling = "vertices" if self.model.is_articulated else "pixels"
            if sampling == "pixels":
                pixels, points, segments, occluded_samples = self._surface_samples(render, keep_map)
                visible = np.ones(len(pixels), bool)
            else:
                pixels, visible, occluded_samples = render.vertices_pixels, render.visible_vertices, self._occluded_vertices[c]
                points, segments = self.model.vertices, self.model.vertex_segments
            return flow_correspondences(result, pixels, visible, points, segments, c, occluded=occluded_samples)

        out = self._map(one_camera, range(len(self._renders)), self._renders)
        return [c for c in out if c is not None and len(c)]

    def _flow_groups(self) -> np.ndarray:
        """Per segment, its flow group (``articulated_flow_groups``)."""
        if self._segment_flow_groups is None:
            mode = self.config.articulated_flow_groups
            self._segment_flow_groups = flow_groups(self.model.tree, mode)
        return self._segment_flow_groups

    def _grouped_flow(self, c, render, grey, weights, flow_config, initial_flow):
        """Flow correspondences of an articulated model with one flow per segment group: each
        group's flow is smoothed only within the group's pixels, and its visible vertices sample
        it."""
        from cuetrack.cues.flow import compute_flow, flow_correspondences

        group_of = self._flow_groups()
        pixel_groups = np.where(render.mask, group_of[np.maximum(render.segment_ids, 0)], -1)
        vertex_groups = group_of[self.model.vertex_segments]
        whole = None
        if self.config.articulated_flow_group_seed:
            # One flow over the whole silhouette first: its coarse levels reach motions that a
            # thin limb's own pyramid, cut short by the limb's small ROI, cannot.
            whole = compute_flow(
                self._previous_grey[c], grey[c], mask=render.paste(render.mask, fill=False),
                weights=weights, roi=render.roi, config=flow_config, initial_flow=initial_flow,
            )
            start = np.nan_to_num(whole.full_flow(fill=0.0))
        elif initial_flow is not None:
            start = render.paste(initial_flow, fill=0.0)
        else:
            start = None
        parts, skipped = [], np.zeros(len(vertex_groups), bool)
        for g in np.unique(pixel_groups[pixel_groups >= 0]):
            local = pixel_groups == g
            if np.count_nonzero(local) < _MIN_FLOW_GROUP_PIXELS:
                skipped |= vertex_groups == g
                continue
            result = compute_flow(
                self._previous_grey[c], grey[c], mask=render.paste(local, fill=False),
                weights=weights, config=flow_config, initial_flow=start,
            )
            visible = render.visible_vertices & (vertex_groups == g)
            parts.append(flow_correspondences(
                result, render.vertices_pixels, visible, self.model.vertices,
                self.model.vertex_segments, c, occluded=self._occluded_vertices[c],
            ))
        if whole is not None and skipped.any():
            # groups too small for a flow of their own sample the whole silhouette's flow
            parts.append(flow_correspondences(
                whole, render.vertices_pixels, render.visible_vertices & skipped,
                self.model.vertices, self.model.vertex_segments, c,
                occluded=self._occluded_vertices[c],
            ))
        parts = [p for p in parts if len(p)]
        if not parts:
            return None
        joined = {
            name: np.concatenate([getattr(p, name) for p in parts])
            for name in ("pixels", "points_model", "segment_ids", "weights")
        }
        vertex_index = np.concatenate([p.info["vertex_index"] for p in parts])
        return Correspondences(c, cue="flow", info={"vertex_index": vertex_index}, **joined)

    def _surface_samples(self, render: TrackingRender, keep_map: np.ndarray | None):
        """Pixels on a grid inside the silhouette, at least ``flow_boundary_margin_px`` from its
        contour, with their surface points: (pixels (N, 2) full image, points_model (N, 3),
        segment_ids (N,), occluded (N,) bool). At most about ``flow_max_points`` of them."""
        cfg = self.config
        sdf, segments = render.sdf, render.segment_ids
        # Per segment, the margin shrinks to half the segment's largest depth inside the
        # silhouette, so thin parts (limbs, handles) keep samples along their middle.
        labels = np.where(render.mask, segments, -1)
        deepest = np.zeros(self.model.tree.num_segments, np.float64)
        if deepest.size == 1:  # rigid: one segment (np.maximum.at is slow)
            deepest[0] = max(float(sdf[render.mask].max()), 0.0)
        else:
            np.maximum.at(deepest, labels[render.mask], sdf[render.mask])
        margin = np.minimum(cfg.flow_boundary_margin_px, 0.5 * deepest)
        inside = render.mask & (sdf > margin[np.maximum(labels, 0)])
        count = int(np.count_nonzero(inside))
        stride = max(1, int(np.ceil(np.sqrt(count / max(cfg.flow_max_points, 1)))))
        grid = np.zeros_like(inside)
        grid[stride // 2 :: stride, stride // 2 :: stride] = True
        ys, xs = np.nonzero(inside & grid)
        pixels = np.stack([xs, ys], axis=1).astype(np.float64) + render.offset
        occluded = np.zeros(len(xs), bool) if keep_map is None else keep_map[ys, xs] == 0
        return pixels, render.points_model[ys, xs].astype(np.float64), render.segment_ids[ys, xs], occluded

    @staticmethod
    def _silhouette_shift(old: TrackingRender, new: TrackingRender) -> tuple[float, float]:
        """(dx, dy) from the centroid of ``old``'s silhouette to ``new``'s, pixels; zero where
        either is empty."""
        centroids = []
        for render in (old, new):
            ys, xs = np.nonzero(render.mask)
            if not xs.size:
                return 0.0, 0.0
            centroids.append(np.array([xs.mean(), ys.mean()]) + render.offset)
        dx, dy = centroids[1] - centroids[0]
        return float(dx), float(dy)

    def _region_config(self, c: int, render: TrackingRender, moved: bool = False):
        """The region config for camera ``c``'s render (window rho scaled to its silhouette, in
        its working pixels); ``moved``: the refinement starts at a pose the motion cues
        predicted, where ``region_previous_densities="unmoved"`` leaves out the iterations with
        the previous frame's densities."""
        region = self.config.region_for_silhouette(int(np.count_nonzero(render.mask)), self.model.is_articulated)
        if moved and self.config.region_previous_densities == "unmoved" and region.num_iter_previous:
            region = replace(region, num_iter_previous=0)
        return self._in_working_pixels(c, region)

    def _occluded_pixels(self, renders: list[TrackingRender], images, colour_images) -> list[np.ndarray | None]:
        """Per camera, a full-image bool map of object pixels found occluded in ``renders`` (Eq. 9,
        and by colour with ``occlusion_by_colour``), grown by a few pixels; None where nothing is
        occluded. Neither model is updated. ``images``, ``colour_images``: as for
        :meth:`_update_appearance`."""
        appearance = self._cues["occlusion"]
        out = []
        for c, render in enumerate(renders):
            if not render.mask.any():
                out.append(None)
                continue
            occluded, _ = appearance.detect(c, images[c], render.vertices_pixels,
                                            self._modelled_visible(render), mask=render.mask, roi=render.roi)
            local = self._occlusion_weights(render, occluded) == 0 if occluded.any() else None
            colour = self._colour_occlusion
            if colour is not None:
                by_colour = colour.detect(c, colour_images[c], render.mask, render.roi, self._input_noise[c])
                if by_colour is not None and by_colour.any():
                    local = by_colour if local is None else local | by_colour
            if local is None or not local.any():
                out.append(None)
                continue
            grow = 2 * int(self.config.occlusion_contour_margin_px) + 1
            local = cv2.dilate(local.astype(np.uint8), np.ones((grow, grow), np.uint8)) > 0
            out.append(render.paste(local, fill=False))
        return out

    def _model_flow(self, render: TrackingRender, pose: Pose) -> np.ndarray:
        """(h, w, 2) flow of the render's surface points from its pose to ``pose`` (ROI-sized)."""
        flow = np.zeros(render.mask.shape + (2,), np.float32)
        ys, xs = np.nonzero(render.mask)
        moved = self.model.tree.posed_points(pose, render.points_model[ys, xs], render.segment_ids[ys, xs])
        camera = render.camera
        flow[ys, xs] = camera.project(moved) - np.stack([xs + render.roi[0], ys + render.roi[1]], axis=1)
        return flow

    def _robust_solve(self, contour, flow, sift, start: Pose):
        """Solve (Section V weights), drop correspondences whose reprojection error is an outlier
        (> max(``outlier_threshold_px``, 3 robust sigmas)), solve again from the first result.

        Returns (SolverResult or None, the kept correspondences).
        """
        fused = fuse(contour, flow, sift, self.config.fusion)
        if not fused:
            return None, []
        result = self.solver.solve(self.model, self.cameras, fused, start)
        if not result.pose_estimated:
            return result, fused
        errors = [self._reprojection_errors(c, result.pose) for c in fused]
        all_errors = np.concatenate(errors)
        finite = all_errors[np.isfinite(all_errors)]  # points behind the camera are inf
        if finite.size == 0:
            return result, fused
        median = float(np.median(finite))
        mad = float(np.median(np.abs(finite - median))) * 1.4826
        threshold = max(self.config.outlier_threshold_px, median + 3.0 * mad)
        kept = [c.subset(e <= threshold) for c, e in zip(fused, errors)]
        kept = [c for c in kept if len(c)]
        if sum(len(c) for c in kept) == sum(len(c) for c in fused) or not kept:
            return result, fused
        again = self.solver.solve(self.model, self.cameras, kept, result.pose)
        return (again if again.pose_estimated else result), kept

    def _consistent(self, result, corrs: list[Correspondences]) -> bool:
        """A motion-only pose is trusted when enough matches agree with it to within
        ``outlier_threshold_px`` (median)."""
        if result is None or not result.pose_estimated:
            return False
        errors = np.concatenate([self._reprojection_errors(c, result.pose) for c in corrs]) if corrs else np.zeros(0)
        return errors.size >= self.config.min_sift_for_flow_guess and float(np.median(errors)) <= 0.5 * self.config.outlier_threshold_px

    def _silhouette_scores(self, renders: list[list[TrackingRender]], images, grey) -> np.ndarray | None:
        """How well each candidate's silhouettes (``renders[i]``: its renders, one per camera)
        explain the new images: summed over the cameras, the log-likelihood of the images under
        colour histograms of object and background learnt from the previous frame at the last
        pose (the measure of ``arbitrate_predictions``), all candidates scored over one region
        per camera. None where no camera has histograms."""
        from cuetrack.cues.colour_model import ColourHistograms, silhouette_log_likelihood

        previous = self._previous_grey if self.config.region_grey else self._previous_images
        now = grey if self.config.region_grey else images
        scores = np.zeros(len(renders))
        scored = False
        for c, last in enumerate(self._renders):
            if not last.mask.any():
                continue
            histograms = ColourHistograms.from_silhouette(previous[c], last.mask, last.roi)
            if histograms is None:
                continue
            boxes = [last.roi] + [r[c].roi for r in renders if r[c].mask.any()]
            region = (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes))
            for i, r in enumerate(renders):
                scores[i] += silhouette_log_likelihood(now[c], histograms, r[c].mask, r[c].roi, region)
            scored = True
        return scores if scored else None

    def _explains_image_better(self, candidate: Pose, images, grey) -> bool:
        """Whether ``candidate``'s silhouettes explain the new images better than those of the
        last pose (:meth:`_silhouette_scores`, :mod:`cuetrack.cues.colour_model`)."""
        scores = self._silhouette_scores([self._render_all(candidate), self._renders], images, grey)
        return scores is not None and scores[0] > scores[1]

    def _reprojection_errors(self, corr: Correspondences, pose: Pose) -> np.ndarray:
        camera = self.cameras[corr.camera_index]
        points = self.model.tree.posed_points(pose, corr.points_model, corr.segment_ids)
        z = camera.world_to_camera(points)[:, 2]
        errors = np.linalg.norm(camera.project(points) - corr.pixels, axis=1)
        errors[~(z > 0)] = np.inf
        return errors

    def _occlusion_weights(self, render: TrackingRender, occluded: np.ndarray) -> np.ndarray:
        """r(x) (Eq. 7) in the render's ROI from per-vertex occlusion decisions."""
        from cuetrack.cues.occlusion import occlusion_map

        tested = self._modelled_visible(render)
        occluded_map = occlusion_map(render.vertices_pixels, tested, occluded, render.mask, roi=render.roi)
        return (~occluded_map).astype(np.float32)

    def _sift_correspondences(self, grey_u8) -> list[Correspondences]:
        from cuetrack.cues.sift import match_sift, sift_correspondences

        cfg = self.config
        points, segments = self._vertex_arrays()
        self._sift_margins = [None] * len(self.cameras)

        def one_camera(c, render):
            if not render.mask.any():
                return None
            keep_map = self._keep_maps[c]

            def matches_within(sift_config):
                return match_sift(
                    self._previous_u8[c], grey_u8[c], render.mask, roi_t=render.roi, config=sift_config,
                    occluded_t=None if keep_map is None else keep_map == 0, cache=self._sift_caches[c],
                    key_t=self.frame, key_t1=self.frame + 1,
                )

            margin = self._sift_search_margin(c)
            narrowed = margin < cfg.sift.roi_margin_px
            matches = matches_within(replace(cfg.sift, roi_margin_px=margin) if narrowed else cfg.sift)
            last = self._sift_counts[c]
            if narrowed and len(matches) < max(cfg.min_sift_for_flow_guess, 0.5 * (last or 0)):
                margin = cfg.sift.roi_margin_px  # the object may have left the narrowed region
                matches = matches_within(cfg.sift)
            self._sift_counts[c] = len(matches)
            self._sift_margins[c] = margin
            if cfg.sift_transfer == "pixels":
                corr = self._sift_pixel_correspondences(matches, render, c, cfg.sift_boundary_margin_px)
                if self._keyframes is not None:
                    corr = _concat(corr, self._keyframe_correspondences(c))
                return corr
            visible = render.visible_vertices & ~self._occluded_vertices[c]
            return sift_correspondences(matches, render.vertices_pixels, visible, points, segments, c, cfg.sift)

        out = self._map(one_camera, range(len(self._renders)), self._renders)
        # Too few matches in a camera escape the cue's geometric check (RANSAC needs 4 or more).
        return [c for c in out if c is not None and len(c) >= cfg.sift_min_matches_per_camera]

    def _sift_search_margin(self, c: int) -> int:
        """Margin of camera ``c``'s SIFT search region in the new frame (``sift_search_motion``)."""
        full = int(self.config.sift.roi_margin_px)
        motion = self._box_motion[c]
        if motion is None:
            return full
        factor, minimum = self.config.sift_search_motion
        return int(min(full, math.ceil(minimum + factor * motion)))

    def _keyframe_features(self, renders: list[TrackingRender]) -> list:
        """SIFT keypoints of the first frame with their surface points (rigid models): matched
        against every later frame they give drift-free correspondences. Not in the paper."""
        from cuetrack.cues.sift import detect_sift

        out = []
        for c, render in enumerate(renders):
            if not render.mask.any():
                out.append(None)
                continue
            # at the object region's own scale: on occluders (anchors matched after the occluder
            # has passed) 0.78 deg mean, against 1.28 deg at the scale of the later search regions
            features = detect_sift(self._previous_u8[c], render.roi, self.config.sift, region_mask=render.mask)
            q = np.round(features.points)
            points, segments, valid = render.lookup(q)
            out.append((features.descriptors[valid], points[valid], segments[valid], (q - features.points)[valid]))
        return out

    def _keyframe_correspondences(self, c: int) -> Correspondences:
        """First-frame keypoints matched into the current frame (ratio test, conflicts, PnP RANSAC)."""
        from cuetrack.cues.sift import conflict_free, ratio_test_matches

        key = self._keyframes[c]
        current = self._sift_caches[c].get(self.frame + 1)
        if key is None or current is None or len(key[0]) < 6 or len(current.points) < 6:
            return Correspondences.empty(c, "sift")
        index_key, index_now, _ = ratio_test_matches(key[0], current.descriptors, self.config.sift.ratio)
        keep = conflict_free(index_now, len(current.points))
        index_key, index_now = index_key[keep], index_now[keep]
        if len(index_key) < 6:
            return Correspondences.empty(c, "sift")
        camera = self.cameras[c]
        pixels = current.points[index_now] + key[3][index_key]
        points = key[1][index_key]
        object2camera = camera.world2camera @ self.pose.object2world
        rvec, _ = cv2.Rodrigues(object2camera[:3, :3])
        ok, rvec, _tvec, inliers = cv2.solvePnPRansac(
            points.astype(np.float64), pixels.astype(np.float64), camera.K,
            camera.dist if camera.dist.size else None, rvec.copy(), object2camera[:3, 3].copy().reshape(3, 1),
            useExtrinsicGuess=True, reprojectionError=float(self.config.outlier_threshold_px), iterationsCount=200,
        )
        if not ok or inliers is None or len(inliers) < 6:
            return Correspondences.empty(c, "sift")
        inliers = inliers.ravel()
        return Correspondences(c, pixels[inliers], points[inliers], key[2][index_key][inliers], 1.0, "sift")

    @staticmethod
    def _sift_pixel_correspondences(matches, render: TrackingRender, camera_index: int,
                                    boundary_margin_px: float = 0.0) -> Correspondences:
        """Fig. 3 at pixel scale: keypoint p -> p' gives the surface point X of the pixel q = round(p)
        and the correspondence (q + p' - p, X); the render knows X at every pixel, so no vertex is needed.
        Keypoints closer than ``boundary_margin_px`` to the silhouette's contour are left out."""
        p, p1 = np.asarray(matches.points_t, float), np.asarray(matches.points_t1, float)
        if len(p) == 0:
            return Correspondences.empty(camera_index, "sift")
        q = np.round(p)
        points, segments, valid = render.lookup(q)
        if boundary_margin_px > 0 and valid.any():
            local = (q[valid] - render.offset).astype(np.int64)
            valid[valid] = render.sdf[local[:, 1], local[:, 0]] >= boundary_margin_px
        return Correspondences(
            camera_index, (q + p1 - p)[valid], points[valid], segments[valid], np.ones(int(valid.sum())), "sift"
        )


def _concat(a: Correspondences, b: Correspondences) -> Correspondences:
    if not len(b):
        return a
    if not len(a):
        return b
    return Correspondences(
        a.camera_index, np.vstack([a.pixels, b.pixels]), np.vstack([a.points_model, b.points_model]),
        np.concatenate([a.segment_ids, b.segment_ids]), np.concatenate([a.weights, b.weights]), a.cue,
    )


def _motion_between(a: Pose, b: Pose) -> tuple[np.ndarray, np.ndarray]:
    """The motion from ``a`` to ``b``: the root's in ``a``'s object frame and the joint-angle change."""
    relative = np.linalg.solve(a.object2world, b.object2world)
    relative[3] = (0.0, 0.0, 0.0, 1.0)
    u, _, vt = np.linalg.svd(relative[:3, :3])  # re-orthonormalise against round-off
    relative[:3, :3] = u @ vt
    return relative, b.joint_angles - a.joint_angles


def _counts(corrs: list[Correspondences]) -> dict:
    return {"count": int(sum(len(c) for c in corrs)), "weight": float(sum(c.total_weight for c in corrs))}


def _check_occluders(occluders) -> list[tuple[Model, Pose]]:
    """``Tracker.step``'s ``occluders`` as a list of ``(Model, Pose)`` pairs (empty for None)."""
    if occluders is None:
        return []
    if not isinstance(occluders, (list, tuple)):
        raise InputError(f"expected a list of (model, pose) pairs for `occluders`, got {type(occluders).__name__}")
    if len(occluders) == 2 and isinstance(occluders[0], Model):
        raise InputError("expected a list of (model, pose) pairs for `occluders`, got one pair (wrap it in a list)")
    out = []
    for index, item in enumerate(occluders):
        if not (isinstance(item, (tuple, list)) and len(item) == 2):
            raise InputError(
                f"expected (model, pose) pairs for `occluders`, got {type(item).__name__} at index {index}"
            )
        model, pose = item
        if not isinstance(model, Model):
            raise InputError(f"expected a Model for `occluders[{index}][0]`, got {type(model).__name__}")
        if not isinstance(pose, Pose):
            raise InputError(f"expected a Pose for `occluders[{index}][1]`, got {type(pose).__name__}")
        try:  # a Pose is finite by construction; its joint angles must fit its model
            model.tree.check_angles(pose.joint_angles)
        except CuetrackError as exc:
            raise InputError(f"expected joint angles of its model for `occluders[{index}][1]`: {exc}") from None
        out.append((model, pose))
    return out


def _union(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    """``a | b`` of two bool maps where either may be None (nothing set)."""
    if a is None:
        return b
    return a if b is None else a | b


def _vertices_in(render: TrackingRender, roi_map: np.ndarray) -> np.ndarray:
    """(V,) bool: the vertices whose (rounded) pixel lies on a set pixel of an ROI-sized map."""
    pixels = render.vertices_pixels - render.offset
    finite = np.all(np.isfinite(pixels), axis=1)
    out = np.zeros(len(pixels), bool)
    index = np.flatnonzero(finite)
    rounded = np.rint(pixels[index]).astype(np.int64)
    height, width = roi_map.shape
    inside = (rounded[:, 0] >= 0) & (rounded[:, 1] >= 0) & (rounded[:, 0] < width) & (rounded[:, 1] < height)
    index, rounded = index[inside], rounded[inside]
    out[index] = roi_map[rounded[:, 1], rounded[:, 0]]
    return out


def _outside_masks(corrs: list[Correspondences], masks) -> list[Correspondences]:
    """The correspondences whose pixels lie outside ``masks[camera]`` (full-image bool maps,
    None: keep all); empty sets are dropped."""
    out = []
    for corr in corrs:
        mask = masks[corr.camera_index] if corr.camera_index < len(masks) else None
        if mask is not None and len(corr):
            pixels = np.rint(corr.pixels).astype(np.int64)
            height, width = mask.shape
            inside = (pixels[:, 0] >= 0) & (pixels[:, 1] >= 0) & (pixels[:, 0] < width) & (pixels[:, 1] < height)
            hidden = np.zeros(len(corr), bool)
            hidden[inside] = mask[pixels[inside, 1], pixels[inside, 0]]
            if hidden.any():
                corr = corr.subset(np.flatnonzero(~hidden))
        if len(corr):
            out.append(corr)
    return out


def _solver_summary(result) -> dict | None:
    if result is None:
        return None
    return {
        "converged": bool(result.converged),
        "num_iter": int(result.num_iter),
        "rms_residual_m": float(result.rms_residual),
        "degenerate": bool(result.degenerate),
        "reason": result.degenerate_reason,
    }


def _lost_measure(region_diag: dict) -> float | None:
    """The lowest agreement (IoU of segmentation and projected silhouette) over the cameras."""
    values = [v.get("agreement") for v in region_diag.values() if isinstance(v, dict) and v.get("agreement") is not None]
    return float(np.min(values)) if values else None


def pose_error(a: Pose, b: Pose) -> tuple[float, float]:
    """(rotation error in degrees, translation error in metres) between two poses."""
    rot = np.degrees(rotation_angle_between(a.object2world[:3, :3], b.object2world[:3, :3]))
    return float(rot), float(np.linalg.norm(a.object2world[:3, 3] - b.object2world[:3, 3]))
