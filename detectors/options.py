"""The options of the detectors that the automatic run configures, with the run's defaults.

Frozen dataclasses of plain values (PoseLib's option structs are the model): each
detector takes its options as one argument, ``pipeline.config`` nests these classes
in its tree (``detect.features``, ``detect.planes``, ...), and a step passes its
group straight to the detector. Their defaults are the ones every run uses; a preset
or ``--set`` overrides them. The module imports no image library, so that reading a
config stays light. Each class is re-exported by its detector's module
(:mod:`detectors.features`, :mod:`detectors.robust`, :mod:`detectors.regions`,
:mod:`detectors.faces`).
"""

from __future__ import annotations

from dataclasses import dataclass

from .checks import check, integer, number, one_of

__all__ = ["HOMOGRAPHY_METHOD_NAMES", "FeatureOptions", "HomographyOptions", "MultiPlaneOptions", "EpipoleOptions",
           "RegionOptions", "FaceOptions",
           "DenseParallaxOptions"]

# the robust estimators of cv2.findHomography, by name (detectors.robust.HOMOGRAPHY_METHODS maps them)
HOMOGRAPHY_METHOD_NAMES: tuple[str, ...] = ("magsac", "ransac", "usac_accurate")


@dataclass(frozen=True)
class FeatureOptions:
    """Detection options shared by all backends.

    Attributes:
        max_keypoints: keep at most this many keypoints, strongest first (> 0).
        contrast_threshold: SIFT's DoG contrast threshold on [0, 1] intensities, in (0, 1).
            0.01, not OpenCV's 0.04: Middlebury's concrete floor needs it to give a plane,
            and the bundled scenes score the same (BENCHMARKS.md §7b, §7d). Backends
            without DoG map it onto their own threshold (documented per backend).
        sigma: the blur of SIFT's finest scale, pixels (> 0; OpenCV's and scikit-image's
            SIFT, 1.6 as Lowe's; the other backends have no such scale). 1.0 finds the
            fine texture of a small photo: the quarter-size Playtable's carpet gives 359
            matches on the floor H instead of 11 (the automatic run detects again so where the
            planes explain few matches: :data:`pipeline.planes.MIN_PLANE_SHARE`).
        clahe: equalise contrast locally (CLAHE) before detection.
        clahe_clip: CLAHE clip limit (> 0).
        clahe_tiles: CLAHE tile grid size per axis (>= 1).
    """

    max_keypoints: int = 4000
    contrast_threshold: float = 0.01
    sigma: float = 1.6
    clahe: bool = False
    clahe_clip: float = 2.0
    clahe_tiles: int = 8

    def __post_init__(self) -> None:
        check(self, max_keypoints=integer(1), contrast_threshold=number(0, 1, "()"), sigma=number(0, ends="()"),
              clahe_clip=number(0, ends="()"), clahe_tiles=integer(1))


@dataclass(frozen=True)
class HomographyOptions:
    """Robust homography options.

    Attributes:
        method: one of ``HOMOGRAPHY_METHOD_NAMES``.
        threshold_px: inlier threshold on the transfer error in B, pixels (> 0).
        min_inliers: fewer inliers than this is a failure (>= 4).
        confidence: RANSAC confidence in (0, 1).
        max_iters: RANSAC iteration cap (>= 1).
    """

    method: str = "magsac"
    threshold_px: float = 2.0
    min_inliers: int = 30
    confidence: float = 0.999
    max_iters: int = 10000

    def __post_init__(self) -> None:
        check(self, method=one_of(HOMOGRAPHY_METHOD_NAMES), threshold_px=number(0, ends="()"), min_inliers=integer(4),
              confidence=number(0, 1, "()"), max_iters=integer(1))


@dataclass(frozen=True)
class MultiPlaneOptions:
    """When sequential fitting accepts another plane.

    Attributes:
        homography: options of each single-plane fit (its ``min_inliers`` is the floor).
        max_planes: stop after this many planes (>= 1). The automatic run counts its marker
            planes too (those of the most markers first) and fits the rest here.
        min_support: a further plane needs at least this fraction of all matches, in (0, 1).
        min_extent: its inliers' convex hull must cover at least this fraction of the
            hull of all matches in A, in [0, 1) (rejects clustered chance fits).
        min_separation_px: its inliers' median transfer error under every plane already
            found must exceed this (else it is the same plane), > 0.
        min_homology: without a known epipole, ``|mu - 1|`` of its relation to each plane
            already found must exceed this (:func:`homology_invariant`), in [0, 1): rejects
            a plane matched to a shifted copy of its repeated texture, but also a plane
            parallel to one found when the cameras are at equal heights (pass ``e_a``).
        max_vertex_angle_deg: with a known epipole ``e_a``, the homology's vertex must lie
            within this angle of it, seen from the matches' centroid in A, > 0.
        max_pair_split: ``H_1^-1 H_k`` must be a homology: its two closest eigenvalues may
            differ by at most this fraction, in (0, 1). (Measured on SIFT + MAGSAC planes of
            the rendered room corner: 0.2 % for the two walls, 7 % for a tiled-texture copy.)
        layer_spread, layer_min_px: a fit whose inliers' median residual exceeds both
            ``layer_spread`` times the tightest fit's and ``layer_min_px`` is a *layer*
            (:func:`is_layer`): a solid seen over a small range of depths, not a plane.
        max_layers: layers found on the way do not count toward ``max_planes``; at most
            this many more fits are made for them.
        tight_threshold_px: where the largest consensus is loose, the threshold for
            looking for a tight plane inside it first (:func:`_fit_tight_first`), > 0.
        tight_method: the estimator of that search, one of ``HOMOGRAPHY_METHOD_NAMES``.
    """

    homography: HomographyOptions = HomographyOptions()
    max_planes: int = 3
    min_support: float = 0.1
    min_extent: float = 0.02
    min_separation_px: float = 4.0
    min_homology: float = 0.02
    max_vertex_angle_deg: float = 2.0
    max_pair_split: float = 0.03
    layer_spread: float = 2.5
    layer_min_px: float = 0.5
    max_layers: int = 3
    tight_threshold_px: float = 0.75
    tight_method: str = "usac_accurate"

    def __post_init__(self) -> None:
        if self.tight_method not in HOMOGRAPHY_METHOD_NAMES:
            raise ValueError(f"tight_method must be one of {HOMOGRAPHY_METHOD_NAMES}, got {self.tight_method!r}")
        positive = number(0, ends="()")
        check(self, max_planes=integer(1), min_support=number(0, 1, "()"), min_extent=number(0, 1, "[)"),
              min_separation_px=positive, min_homology=number(0, 1, "[)"), max_vertex_angle_deg=positive,
              max_pair_split=number(0, 1, "()"), layer_spread=number(1, ends="()"), layer_min_px=positive,
              max_layers=integer(0), tight_threshold_px=positive)


@dataclass(frozen=True)
class EpipoleOptions:
    """Robust epipole options.

    Attributes:
        threshold_px: inlier threshold on the distance of ``x_b`` from its epipolar line (> 0).
        min_parallax_px: matches with less plane parallax carry no direction and are skipped (> 0).
        min_inliers: fewer inliers is a failure (>= 2).
        max_trials: RANSAC trials (>= 1).
        seed: RANSAC's random seed.
    """

    threshold_px: float = 1.5
    min_parallax_px: float = 3.0
    min_inliers: int = 8
    max_trials: int = 1000
    seed: int = 0

    def __post_init__(self) -> None:
        check(self, threshold_px=number(0, ends="()"), min_parallax_px=number(0, ends="()"), min_inliers=integer(2),
              max_trials=integer(1), seed=integer(0))


@dataclass(frozen=True)
class RegionOptions:
    """Plane-consistency and segmentation options.

    Attributes:
        blur_sigma: Gaussian blur before the colour difference, px (> 0).
        diff_threshold: a pixel no plane explains differs by more than this in some
            channel (8-bit levels, > 0).
        plane_diff: a confirmed plane pixel differs by less than this (> 0, <= diff_threshold).
        ncc_radius: half-size of the NCC window of the plane test (>= 1).
        min_ncc: a confirmed plane pixel's window correlates at least this well, in (0, 1).
        min_texture: ... and its grey window has at least this standard deviation
            (levels, >= 0): untextured pixels agree under any warp and prove nothing.
        min_object_fraction: objects smaller than this fraction of the image are dropped, in (0, 1).
        grabcut_iterations: ``cv2.grabCut`` iterations (>= 1).
        grow_px: undecided pixels up to this far from the decided object pixels may
            join an object (>= 1): parts whose colour agrees in both views.
        grabcut_scale: run the graph cut on the images resized by this, in (0, 1], and
            recut the outline at full resolution in a band. 0.5 makes the object step
            2-3x faster for about 0.01 less mask IoU, but the face corners are sensitive
            to it (BENCHMARKS.md §7b), so every preset keeps 1.
        grabcut_model_scale: at ``grabcut_scale`` 1, learn the cut's colour models on
            the images resized by this, in (0, 1]; the cut itself stays at full size
            in the objects' window (BENCHMARKS.md §7e).
        bg_margin_px: plane-confirmed pixels within this of the seeds are left to the cut
            instead of being certain background (>= 0): an object's foot has too little
            parallax to be told from its plane by the warp.
        unlike_below: an undecided pixel within ``grow_px`` of an object whose (blurred)
            plane likeness, a log-ratio, is below this is taken as object too. An
            untextured face warps onto itself under H when the parallax is smaller
            than the face, so plane consistency alone leaves it undecided; this raised
            the mask IoU on multi_objects from 0.82 to 0.88.
    """

    blur_sigma: float = 1.5
    diff_threshold: float = 25.0
    plane_diff: float = 15.0
    ncc_radius: int = 3
    min_ncc: float = 0.7
    min_texture: float = 4.0
    min_object_fraction: float = 0.002
    grabcut_iterations: int = 5
    grow_px: int = 40
    unlike_below: float = -1.0
    grabcut_scale: float = 1.0
    grabcut_model_scale: float = 0.35
    bg_margin_px: int = 0

    def __post_init__(self) -> None:
        check(self, blur_sigma=number(0, ends="()"), diff_threshold=number(0, ends="()"),
              plane_diff=number(0, self.diff_threshold, "(]"), ncc_radius=integer(1), min_ncc=number(0, 1, "()"),
              min_texture=number(0), min_object_fraction=number(0, 1, "()"), grabcut_iterations=integer(1),
              grow_px=integer(1), unlike_below=number(), grabcut_scale=number(0, 1, "(]"),
              grabcut_model_scale=number(0, 1, "(]"), bg_margin_px=integer(0))


@dataclass(frozen=True)
class FaceOptions:
    """Face splitting and corner matching.

    Attributes:
        edge_threshold: Lab colour gradient (Sobel, per channel max) above which a pixel is a face edge (> 0).
        min_face_px: a face seed has at least this many pixels (>= 1).
        polygon_tol_px: face outline fit tolerance (> 0).
        max_colour_diff: faces of A and B pair if their mean Lab colours differ by at most this (> 0).
        base_px: a corner whose parallax under the plane homography is below this is on the plane (> 0).
        tol_px: a corner pair agrees with an epipole when it is within this of its epipolar line (> 0).
        max_parallax: corners further apart than this times the object's size are not paired (> 0).
        min_support: at least this many off-plane corners must agree with the epipole (>= 3).
    """

    edge_threshold: float = 20.0
    min_face_px: int = 120
    polygon_tol_px: float = 3.0
    max_colour_diff: float = 12.0
    base_px: float = 3.0
    tol_px: float = 3.0
    max_parallax: float = 1.5
    min_support: int = 4

    def __post_init__(self) -> None:
        positive = number(0, ends="()")
        check(self, edge_threshold=positive, min_face_px=integer(1), polygon_tol_px=positive, max_colour_diff=positive,
              base_px=positive, tol_px=positive, max_parallax=positive, min_support=integer(3))


@dataclass(frozen=True)
class DenseParallaxOptions:
    """Dense plane parallax (:func:`gamma_map`).

    Attributes:
        enabled: measure it at all (off: objects are modelled from their corners only).
        max_side: the images are matched at most this large (longer side, pixels);
            the map is returned at the input's size (>= 64). 640 / 900 / 1024 give the
            motorcycle (741 px) any-shadow IoU 0.678 / 0.712 / 0.712 and the 1362 px
            Playtable 0.452 / 0.505 / 0.535 in 15.4 / 16.9 / 18.4 s (BENCHMARKS.md §7d).
        block_size: SGBM's matching block, odd (>= 1).
        max_parallax_px: the largest plane parallax searched (at ``max_side``), pixels;
            0 takes it from the off-plane matches given (their 99th percentile, with a
            margin), else a quarter of the longer side.
        below_px: parallax of the other sign searched as well (points under the plane,
            noise), pixels (>= 0).
        uniqueness: SGBM's uniqueness ratio, per cent (>= 0).
        lr_tolerance_px: the left-right check: the two disparities agree to this (> 0).
        min_texture: the grey-level gradient along the epipolar line (Sobel, box-averaged
            over the block) below which a match has no confidence (>= 0).
        min_parallax_px: a confident match with at least this much parallax (matching
            pixels) stands off the plane (> 0).
        max_gap_px: unmatched cells between two off-plane cells of an epipolar line, at
            most this far apart, are filled (:func:`occluder_sheet`; >= 0).
        min_area_px: off-plane regions of fewer cells are matching noise (>= 1).
        link_fraction: neighbouring off-plane cells whose gammas differ by less than this
            part of the largest gamma are one surface, whose shadow is continuous
            (``shadow.sheet.sheet_visibility``; > 0).
    """

    enabled: bool = True
    max_side: int = 1024
    block_size: int = 1
    max_parallax_px: float = 0.0
    below_px: float = 16.0
    uniqueness: int = 5
    lr_tolerance_px: float = 1.0
    min_texture: float = 4.0
    min_parallax_px: float = 1.5
    max_gap_px: float = 0.0
    min_area_px: int = 40
    link_fraction: float = 0.05

    def __post_init__(self) -> None:
        check(self, max_side=integer(64), block_size=integer(1), max_parallax_px=number(0), below_px=number(0),
              uniqueness=integer(0), lr_tolerance_px=number(0, ends="()"), min_texture=number(0),
              min_parallax_px=number(0, ends="()"), max_gap_px=number(0), min_area_px=integer(1),
              link_fraction=number(0, ends="()"))
        if self.block_size % 2 == 0:
            raise ValueError(f"block_size must be odd, got {self.block_size}")
