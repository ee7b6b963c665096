"""Loading the bundled rendered scenes (data/scenes/) and the Middlebury real pair.

Only numpy / json (and cv2 / skimage lazily, inside functions) are used here, so
importing this module is cheap.  Formats are documented in data/README.md.

Conventions: OpenCV cameras, ``x_cam = R X + t``, ``pixel ~ K x_cam``, pixel
centres at integer coordinates.  ``homography_ab`` maps view-A pixels of a plane to
view-B pixels (``x_b ~ H x_a``), normalised so that ``H[2, 2] == 1``.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "SCENES_DIR", "bundled_scenes_dir", "DEFAULT_SCENE", "Camera", "PlaneInfo", "Truth", "Scene",
    "list_scenes", "load_scene", "load_middlebury", "fit_floor_disparity", "detect_markers",
    "marker_reprojection", "REAL_DIR", "list_real_pairs", "load_real_pair",
]

# An installed wheel carries the scenes inside the package (pyproject.toml's force-include);
# a checkout has them in data/scenes beside the source tree.
_INSTALLED_DIR = Path(__file__).resolve().parent / "bundled_scenes"
_CHECKOUT_DIR = Path(__file__).resolve().parents[1] / "data" / "scenes"


def bundled_scenes_dir() -> Path:
    """Where the bundled scenes are: ``$SHADOWPAIR_DATA`` when set, else the installed
    package's ``pipeline/bundled_scenes``, else the checkout's ``data/scenes``."""
    env = os.environ.get("SHADOWPAIR_DATA")
    if env:
        return Path(env)
    return _INSTALLED_DIR if _INSTALLED_DIR.is_dir() else _CHECKOUT_DIR


SCENES_DIR: Path = bundled_scenes_dir()
DEFAULT_SCENE = "box_markers"

VIEWS = ("a", "b")


@dataclass(frozen=True)
class Camera:
    K: np.ndarray       # 3x3
    R: np.ndarray       # 3x3, world -> camera
    t: np.ndarray       # 3
    centre: np.ndarray  # 3, = -R^T t

    def project(self, X) -> np.ndarray:
        """Pixel coordinates (N, 2) of world points X (N, 3)."""
        X = np.atleast_2d(np.asarray(X, float))
        p = (X @ self.R.T + self.t) @ self.K.T
        return p[:, :2] / p[:, 2:3]

    def depth(self, X) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, float))
        return (X @ self.R.T + self.t)[:, 2]


@dataclass(frozen=True)
class PlaneInfo:
    id: str
    homography_ab: np.ndarray          # 3x3, view-A pixels -> view-B pixels
    normal: np.ndarray | None = None   # unit, towards the cameras (None: unknown)
    d: float | None = None             # plane: normal . X = d
    height_a: float | None = None      # distance of C_A from the plane
    height_b: float | None = None


@dataclass(frozen=True)
class Truth:
    """Per-view truth arrays (H, W).  vis_*: float32, NaN off the receiving planes;
    plane_id_* / object_id_*: int8, -1 where not that kind of surface."""
    vis_a: np.ndarray | None
    vis_b: np.ndarray | None
    plane_id_a: np.ndarray | None
    plane_id_b: np.ndarray | None
    object_id_a: np.ndarray | None
    object_id_b: np.ndarray | None
    vis_point_b_a: np.ndarray | None
    vis_point_b_b: np.ndarray | None

    def get(self, kind: str, view: str):
        return getattr(self, f"{kind}_{view}")


@dataclass(frozen=True)
class Scene:
    name: str
    path: Path | None
    image_a_path: Path | None
    image_b_path: Path | None
    points_path: Path | None
    width: int
    height: int
    cameras: dict                 # view -> Camera (empty when unknown)
    planes: tuple                 # PlaneInfo, plane 0 = base plane
    height_ratio: float | None    # h_B / h_A for plane 0 (None when unknown)
    truth: Truth
    objects: tuple = ()           # dicts {"id", "kind", ...} from scene.json
    markers: tuple = ()           # dicts {"dictionary", "id", "plane", "corners_3d"}
    meta: dict = field(default_factory=dict, repr=False)  # the whole scene.json
    images: tuple | None = field(default=None, repr=False)  # (img_a, img_b) RGB uint8 when not on disk

    def plane(self, plane_id: str) -> PlaneInfo:
        for p in self.planes:
            if p.id == plane_id:
                return p
        raise KeyError(f"scene {self.name!r} has no plane {plane_id!r}: {[p.id for p in self.planes]}")

    @property
    def plane_ids(self) -> list[str]:
        return [p.id for p in self.planes]

    def load_images(self) -> tuple[np.ndarray, np.ndarray]:
        """(img_a, img_b) as RGB uint8 arrays."""
        if self.images is not None:
            return self.images
        import cv2
        out = []
        for p in (self.image_a_path, self.image_b_path):
            im = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if im is None:
                raise ValueError(f"cannot read image {p}")
            out.append(np.ascontiguousarray(im[..., ::-1]))
        return out[0], out[1]

    def load_points(self) -> dict:
        if self.points_path is None:
            raise ValueError(f"scene {self.name!r} has no points.json")
        return json.loads(Path(self.points_path).read_text())


def list_scenes() -> list[str]:
    """Names of the bundled scenes (directories holding a scene.json)."""
    d = bundled_scenes_dir()
    if not d.is_dir():
        return []
    return sorted(p.name for p in d.iterdir() if (p / "scene.json").is_file())


def load_scene(name_or_path: str | os.PathLike) -> Scene:
    """Load a bundled scene by name, or a scene directory by path."""
    p = Path(name_or_path)
    if not (p / "scene.json").is_file():
        cand = bundled_scenes_dir() / str(name_or_path)
        if (cand / "scene.json").is_file():
            p = cand
        else:
            raise ValueError(f"unknown scene {str(name_or_path)!r}: expected one of {', '.join(list_scenes())} "
                             f"or a directory with scene.json")
    p = p.resolve()
    meta = json.loads((p / "scene.json").read_text())
    cams = {}
    for v in VIEWS:
        c = meta["cameras"][v]
        cams[v] = Camera(np.asarray(c["K"], float), np.asarray(c["R"], float), np.asarray(c["t"], float),
                         np.asarray(c["centre"], float))
    planes = tuple(PlaneInfo(pl["id"], np.asarray(pl["homography_ab"], float), np.asarray(pl["normal"], float),
                             float(pl["d"]), float(pl["height_a"]), float(pl["height_b"]))
                   for pl in meta["planes"])
    tp = p / "truth.npz"
    if tp.is_file():
        with np.load(tp) as z:
            arr = {k: z[k] for k in z.files}
        truth = Truth(**{f: arr.get(f) for f in Truth.__dataclass_fields__})
    else:
        truth = Truth(*([None] * 8))
    return Scene(
        name=meta["name"], path=p, image_a_path=p / "a.png", image_b_path=p / "b.png",
        points_path=(p / "points.json") if (p / "points.json").is_file() else None,
        width=int(meta["width"]), height=int(meta["height"]), cameras=cams, planes=planes,
        height_ratio=float(meta["height_ratio"]), truth=truth, objects=tuple(meta.get("objects", ())),
        markers=tuple(meta.get("markers", ())), meta=meta,
    )


# ----------------------------------------------------------------------------
# Middlebury 2014 "motorcycle" (skimage.data.stereo_motorcycle)
# ----------------------------------------------------------------------------

def fit_floor_disparity(disp: np.ndarray, region: np.ndarray | None = None, threshold: float = 0.5,
                        seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Robustly fit d = a x + b y + c to the finite disparities inside `region`.

    Returns ((a, b, c), inlier mask over the whole image with |residual| < 2*threshold)."""
    H, W = disp.shape
    ys, xs = np.mgrid[0:H, 0:W]
    ok = np.isfinite(disp) & (disp > 0)
    if region is not None:
        ok &= region
    X = np.stack([xs[ok], ys[ok], np.ones(ok.sum())], 1).astype(float)
    y = disp[ok].astype(float)
    rng = np.random.default_rng(seed)
    best, best_n = None, -1
    for _ in range(300):
        idx = rng.choice(len(y), 3, replace=False)
        try:
            coef = np.linalg.solve(X[idx], y[idx])
        except np.linalg.LinAlgError:
            continue
        n = int((np.abs(X @ coef - y) < threshold).sum())
        if n > best_n:
            best, best_n = coef, n
    inl = np.abs(X @ best - y) < threshold
    coef = np.linalg.lstsq(X[inl], y[inl], rcond=None)[0]
    full = np.isfinite(disp) & (np.abs(disp - (coef[0] * xs + coef[1] * ys + coef[2])) < 2 * threshold)
    return coef, full


def load_middlebury() -> Scene:
    """The rectified Middlebury 2014 motorcycle pair with its floor plane.

    Disparity convention (checked photometrically): x_right = x_left - d.  The
    floor is a plane, so its disparity is affine, d = a x + b y + c; it is fitted
    with RANSAC on the lower 30% of the image.  The floor homography (left=A ->
    right=B) is x_b = x - (a x + b y + c), y_b = y.  truth.plane_id_a marks the
    floor pixels of view A (0) where the GT disparity agrees with the plane to
    1 px; there is no visibility truth (vis_* = None), no cameras, no height ratio.
    """
    import skimage.data
    left, right, disp = skimage.data.stereo_motorcycle()
    disp = np.asarray(disp, np.float32)
    H, W = disp.shape
    ys, xs = np.mgrid[0:H, 0:W]
    region = ys > 0.7 * H
    (a, b, c), inl = fit_floor_disparity(disp, region)
    # keep the floor component(s) connected to the fitting region's inliers
    import cv2
    n, lab = cv2.connectedComponents(inl.astype(np.uint8), connectivity=8)
    keep = np.unique(lab[inl & region])
    keep = keep[keep > 0]
    sizes = np.bincount(lab.ravel(), minlength=n)
    keep = [k for k in keep if sizes[k] > 500]
    mask = np.isin(lab, keep) & inl
    Hab = np.array([[1.0 - a, -b, -c], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    plane_id = np.where(mask, 0, -1).astype(np.int8)
    truth = Truth(vis_a=None, vis_b=None, plane_id_a=plane_id, plane_id_b=None, object_id_a=None,
                  object_id_b=None, vis_point_b_a=None, vis_point_b_b=None)
    return Scene(
        name="middlebury_motorcycle", path=None, image_a_path=None, image_b_path=None, points_path=None,
        width=W, height=H, cameras={}, planes=(PlaneInfo("floor", Hab),), height_ratio=None, truth=truth,
        meta={"source": "skimage.data.stereo_motorcycle (Middlebury 2014, rectified)",
              "disparity_plane": [float(a), float(b), float(c)], "disparity": disp},
        images=(np.ascontiguousarray(left), np.ascontiguousarray(right)),
    )


# ----------------------------------------------------------------------------
# Real photo pairs (data/real/<name>/: a.png, b.png, origin and licence notes, maybe gt.npz)
# ----------------------------------------------------------------------------

REAL_DIR: Path = Path(__file__).resolve().parents[1] / "data" / "real"


def list_real_pairs() -> list[str]:
    """Names of the real photo pairs in data/real (folders holding a.png and b.png)."""
    if not REAL_DIR.is_dir():
        return []
    return sorted(p.name for p in REAL_DIR.iterdir() if (p / "a.png").is_file() and (p / "b.png").is_file())


def _png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk, without decoding the image."""
    head = Path(path).read_bytes()[:24]
    if head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        raise ValueError(f"{path} is not a PNG")
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def load_real_pair(name_or_path: str | os.PathLike) -> Scene:
    """A real photo pair of data/real by name (``list_real_pairs()``), or a folder by path.

    Without a ``gt.npz`` the scene has only its images (no cameras, planes or truth).
    With one (``middlebury2014_playtable_q``: the Middlebury 2014 PlaytableP quarter-size
    pair and a ray-marched truth from its GT disparity, see its README.txt) it has the
    cameras, the floor plane and the visibility truth of both views in this module's
    conventions: metres (gt.npz is in mm), camera A = world, plane ``normal . X = d``
    with the normal towards the cameras, ``vis_*`` NaN off the floor. The truth knows
    only the surfaces the GT disparity sees (see data/README.md for its limits);
    ``meta["gt"]`` holds the raw arrays (``visibility_b_extended`` included).
    """
    p = Path(name_or_path)
    if not ((p / "a.png").is_file() and (p / "b.png").is_file()):
        cand = REAL_DIR / str(name_or_path)
        if not ((cand / "a.png").is_file() and (cand / "b.png").is_file()):
            raise ValueError(f"unknown real pair {str(name_or_path)!r}: expected one of "
                             f"{', '.join(list_real_pairs()) or '(none: no data/real folder)'} or a folder with a.png, b.png")
        p = cand
    p = p.resolve()
    width, height = _png_size(p / "a.png")
    notes = {f.name: f.read_text() for f in sorted(p.glob("*.txt"))}
    meta = {"source": "data/real", "notes": notes}
    gt_path = p / "gt.npz"
    if not gt_path.is_file():
        return Scene(name=p.name, path=p, image_a_path=p / "a.png", image_b_path=p / "b.png", points_path=None,
                     width=width, height=height, cameras={}, planes=(), height_ratio=None,
                     truth=Truth(*([None] * 8)), meta=meta)
    with np.load(gt_path) as z:
        gt = {k: z[k] for k in z.files}
    scale = {"mm": 1e-3, "m": 1.0}[str(gt.get("units", "m"))]
    cams = {}
    for k, v in enumerate(VIEWS):
        Rt = np.asarray(gt[f"Rt_{v}"], float)
        R, t = Rt[:, :3], Rt[:, 3] * scale
        cams[v] = Camera(np.asarray(gt[f"K_{v}"], float), R, t, np.asarray(gt["centers"][k], float) * scale)
    planes = []
    for k, (plane, H) in enumerate(zip(np.asarray(gt["planes"], float), np.asarray(gt["homography_ab"], float))):
        normal, d = plane[:3] / np.linalg.norm(plane[:3]), plane[3] * scale / np.linalg.norm(plane[:3])
        h_a, h_b = (float(normal @ cams[v].centre - d) for v in VIEWS)
        planes.append(PlaneInfo("floor" if k == 0 else f"plane{k}", H / H[2, 2], normal, float(d), h_a, h_b))
    for v in VIEWS:
        if gt[f"visibility_{v}"].shape != (height, width):
            raise ValueError(f"{gt_path}: visibility_{v} is {gt[f'visibility_{v}'].shape}, the images {(height, width)}")
    truth = Truth(vis_a=gt["visibility_a"].astype(np.float32), vis_b=gt["visibility_b"].astype(np.float32),
                  plane_id_a=gt["plane_id_a"].astype(np.int8), plane_id_b=gt["plane_id_b"].astype(np.int8),
                  object_id_a=None, object_id_b=None, vis_point_b_a=None, vis_point_b_b=None)
    meta["gt"] = gt
    return Scene(name=p.name, path=p, image_a_path=p / "a.png", image_b_path=p / "b.png", points_path=None,
                 width=width, height=height, cameras=cams, planes=tuple(planes),
                 height_ratio=planes[0].height_b / planes[0].height_a, truth=truth, meta=meta)


# ----------------------------------------------------------------------------
# Convention check: ArUco detections vs reprojected 3D marker corners
# ----------------------------------------------------------------------------

def detect_markers(image_rgb: np.ndarray, dictionary: str = "DICT_4X4_50", linearise: bool = True) -> dict:
    """Detect ArUco markers; returns {id: (4, 2) corners} in cv2.aruco order.

    Subpixel corner refinement (CORNER_REFINE_SUBPIX, relative window 0.5).  With
    `linearise` the sRGB image is first converted to linear intensity: blur in a
    camera (or renderer) happens in linear light, and detecting on the sRGB-encoded
    image biases the corners of a black square on white paper inwards (measured
    ~0.3 px on our renders)."""
    import cv2
    g = cv2.cvtColor(np.asarray(image_rgb), cv2.COLOR_RGB2GRAY) if np.ndim(image_rgb) == 3 else np.asarray(image_rgb)
    if linearise:
        x = g.astype(np.float32) / 255.0
        lin = np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)
        g = np.clip(np.round(255.0 * lin), 0, 255).astype(np.uint8)
    prm = cv2.aruco.DetectorParameters()
    prm.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    prm.relativeCornerRefinmentWinSize = 0.5
    prm.cornerRefinementWinSize = 8
    prm.cornerRefinementMinAccuracy = 0.01
    prm.cornerRefinementMaxIterations = 100
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), prm)
    corners, ids, _ = det.detectMarkers(g)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2).astype(float) for i, c in zip(ids.ravel(), corners)}


def marker_reprojection(scene: Scene, linearise: bool = True) -> dict:
    """Per view: errors (px) between detected and reprojected marker corners.

    Returns {view: {"errors": (N*4,) array, "detected": [ids], "expected": [ids]}}."""
    imgs = dict(zip(VIEWS, scene.load_images()))
    out = {}
    for v in VIEWS:
        cam = scene.cameras[v]
        det = detect_markers(imgs[v], linearise=linearise)
        errs, found = [], []
        for m in scene.markers:
            if m["id"] in det:
                p = cam.project(np.asarray(m["corners_3d"], float))
                errs.append(np.linalg.norm(det[m["id"]] - p, axis=1))
                found.append(m["id"])
        out[v] = {"errors": np.concatenate(errs) if errs else np.zeros(0), "detected": found,
                  "expected": [m["id"] for m in scene.markers], "unexpected": sorted(set(det) - set(found))}
    return out
