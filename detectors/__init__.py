"""detectors: find plane markers, keypoints, object corners and matches in images.

Modules: ``types`` (result dataclasses), ``markers`` (ArUco/AprilTag with line-fit
corners), ``features`` (backend protocol, options, matching), ``backends/*`` (OpenCV,
kornia, scikit-image), ``registry`` (names -> backends), ``corners`` (Shi–Tomasi and
silhouette polygons), ``robust`` (MAGSAC homographies, several planes, the epipole,
guided matching), ``options`` (the option classes the automatic run configures, with its
defaults; light to import) and ``checks`` (their one validation helper). Import the module
you need; nothing heavy is imported here.
"""

__all__: list[str] = []
