"""Cues: each turns images (and a tracking render) into :class:`~cuetrack.Correspondences`.

- ``region``/``shape_match``: level-set segmentation with shape prior and contour matching (Section IV)
- ``flow``: variational optical flow with confidence (Section III-A/B)
- ``occlusion``: appearance-model occlusion detection (Section III-C)
- ``sift``: SIFT matches moved onto model vertices (Section III-D)
"""
