"""Physically built synthetic scenes with exact 3D truth (docs/geometry.md §7).

Random cameras (K, R, t), planes ``n . X = d`` with finite polygonal extents, and
polyhedral objects. Everything a test or a benchmark needs comes from the 3D
model: the 2D correspondences the pipeline gets, each pixel's visible surface by
ray casting, and the visibility of the light segment ``C_A -> C_B`` by shadow rays
to many light points (or by an analytic 3D interval computation that is checked
against those shadow rays).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shadow.scene import Correspondences, LiftedObject, Plane, SceneObject, ViewGeometry, lift_objects, solve_view

__all__ = [
    "Camera",
    "Plane3D",
    "Object3D",
    "Scene3D",
    "look_at_camera",
    "box",
    "cylinder",
    "sphere",
    "make_scene",
    "correspondences",
    "visible_in_both",
    "ray_cast",
    "truth_visibility",
    "analytic_visibility",
    "sampled_visibility",
    "light_points",
    "SCENE_KINDS",
    "CURVED_KINDS",
    "PLANE_OCCLUDER_KINDS",
    "render_flat",
    "render_textured",
    "view_inputs",
    "shadow_edge_band",
    "surface_gamma",
]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera ``x ~ K (R X + t)``, pixel centres at integers.

    Attributes:
        K: (3, 3) intrinsics. R: (3, 3) rotation. t: (3,) translation.
        size: (W, H) in pixels.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]

    @property
    def centre(self) -> np.ndarray:
        return -self.R.T @ self.t

    def project(self, X: np.ndarray) -> np.ndarray:
        """(N, 3) world points to (N, 2) pixels."""
        cam = X @ self.R.T + self.t
        pix = cam @ self.K.T
        return pix[:, :2] / pix[:, 2:3]

    def depth(self, X: np.ndarray) -> np.ndarray:
        return (X @ self.R.T + self.t)[:, 2]

    def rays(self) -> np.ndarray:
        """(H, W, 3) world directions through every pixel centre."""
        w, h = self.size
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
        pix = np.stack([xs, ys, np.ones_like(xs)], axis=-1)
        return pix @ np.linalg.inv(self.K).T @ self.R


@dataclass(frozen=True)
class Plane3D:
    """A receiving plane ``normal . X = d`` (unit normal towards the cameras), convex extent (M, 3)."""

    id: str
    normal: np.ndarray
    d: float
    polygon: np.ndarray


@dataclass(frozen=True)
class Object3D:
    """A polyhedron: (V, 3) vertices, faces as index tuples, base flags, support plane index."""

    id: str
    vertices: np.ndarray
    faces: tuple[tuple[int, ...], ...]
    base: np.ndarray
    plane: int = 0


@dataclass(frozen=True)
class Scene3D:
    cameras: tuple[Camera, Camera]
    planes: tuple[Plane3D, ...]
    objects: tuple[Object3D, ...]
    extra: dict = field(default_factory=dict)

    def height_ratio(self, k: int = 0) -> float:
        """``h_B / h_A``: camera heights above plane k (normals point to the cameras)."""
        p = self.planes[k]
        h_a, h_b = (float(p.normal @ c.centre - p.d) for c in self.cameras)
        return h_b / h_a

    def intrinsics(self) -> dict[str, np.ndarray]:
        """The cameras' ``K`` keyed by view, ``{"a": K_a, "b": K_b}`` (as :func:`pipeline.points_io.points_document` takes)."""
        return {"a": self.cameras[0].K, "b": self.cameras[1].K}


def look_at_camera(centre, target, f: float, size: tuple[int, int], rng=None, pp_jitter: float = 0.0) -> Camera:
    """An OpenCV camera at ``centre`` looking at ``target`` with world up +z."""
    centre, target = np.asarray(centre, float), np.asarray(target, float)
    forward = (target - centre) / np.linalg.norm(target - centre)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])
    w, h = size
    jitter = (rng.uniform(-pp_jitter, pp_jitter, 2) if rng is not None else np.zeros(2))
    K = np.array([[f, 0, (w - 1) / 2 + jitter[0]], [0, f, (h - 1) / 2 + jitter[1]], [0, 0, 1.0]])
    return Camera(K, R, -R @ centre, size)


_BOX_FACES = ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))


def box(centre_xy, size_xyz, yaw: float = 0.0, z0: float = 0.0, ident: str = "box", plane: int = 0) -> Object3D:
    """An axis-aligned (up to yaw) box standing on the horizontal plane z = z0."""
    sx, sy, sz = size_xyz
    c, s = np.cos(yaw), np.sin(yaw)
    corners = np.array([[-sx, -sy], [sx, -sy], [sx, sy], [-sx, sy]]) / 2
    corners = corners @ np.array([[c, s], [-s, c]]) + np.asarray(centre_xy)
    bottom = np.c_[corners, np.full(4, z0)]
    top = np.c_[corners, np.full(4, z0 + sz)]
    base = np.r_[np.ones(4, bool), np.zeros(4, bool)]
    return Object3D(ident, np.vstack([bottom, top]), _BOX_FACES, base, plane)


def _ring(centre_xy, radius: float, z: float, count: int) -> np.ndarray:
    """(count, 3) points on a horizontal circle, counter-clockwise seen from above."""
    angle = 2 * np.pi * np.arange(count) / count
    xy = np.asarray(centre_xy, float) + radius * np.c_[np.cos(angle), np.sin(angle)]
    return np.c_[xy, np.full(count, z)]


def _band_faces(lower: int, upper: int, count: int) -> tuple[tuple[int, ...], ...]:
    """Outward quads between two rings of ``count`` vertices starting at indices ``lower`` and ``upper``."""
    return tuple((lower + i, lower + (i + 1) % count, upper + (i + 1) % count, upper + i) for i in range(count))


def cylinder(centre_xy, radius: float, height: float, facets: int = 24, z0: float = 0.0, ident: str = "cylinder",
             plane: int = 0) -> Object3D:
    """A vertical prism over a regular ``facets``-gon (a faceted cylinder) standing on the plane z = z0.

    Vertices: the bottom ring (the base, on the plane) then the top ring; faces: the
    bottom and top polygons and one quad per facet, ordered like :func:`box`'s
    (counter-clockwise seen from outside).
    """
    if facets < 3:
        raise ValueError(f"a cylinder needs at least 3 facets, got {facets}")
    bottom, top = _ring(centre_xy, radius, z0, facets), _ring(centre_xy, radius, z0 + height, facets)
    faces = ((0, *range(facets - 1, 0, -1)), tuple(range(facets, 2 * facets)), *_band_faces(0, facets, facets))
    base = np.r_[np.ones(facets, bool), np.zeros(facets, bool)]
    return Object3D(ident, np.vstack([bottom, top]), faces, base, plane)


def sphere(centre_xy, radius: float, rings: int = 8, segments: int = 16, z0: float = 0.0, ident: str = "sphere",
           plane: int = 0) -> Object3D:
    """A UV sphere (all vertices on the sphere) resting on the plane z = z0 at its bottom pole.

    Vertices: the bottom pole (the one base vertex, touching the plane), ``rings - 1``
    rings of ``segments`` vertices from the bottom up, the top pole. Faces: triangle
    fans at the poles and planar trapezoids between rings, ordered like :func:`box`'s
    (counter-clockwise seen from outside). The polyhedron is convex.
    """
    if rings < 2 or segments < 3:
        raise ValueError(f"a sphere needs rings >= 2 and segments >= 3, got {rings} and {segments}")
    polar = np.pi * np.arange(1, rings) / rings
    centre_z = z0 + radius
    circles = [_ring(centre_xy, radius * np.sin(a), centre_z - radius * np.cos(a), segments) for a in polar]
    bottom_pole = np.r_[np.asarray(centre_xy, float), z0]
    top_pole = np.r_[np.asarray(centre_xy, float), z0 + 2 * radius]
    vertices = np.vstack([bottom_pole, *circles, top_pole])
    top = len(vertices) - 1
    last = 1 + (rings - 2) * segments
    faces = [(0, 1 + (j + 1) % segments, 1 + j) for j in range(segments)]
    for r in range(rings - 2):
        faces += _band_faces(1 + r * segments, 1 + (r + 1) * segments, segments)
    faces += [(top, last + j, last + (j + 1) % segments) for j in range(segments)]
    base = np.zeros(len(vertices), bool)
    base[0] = True
    return Object3D(ident, vertices, tuple(faces), base, plane)


def _ground(extent: float = 6.0, z: float = 0.0, ident: str = "ground") -> Plane3D:
    poly = np.array([[-extent, -extent, z], [extent, -extent, z], [extent, extent, z], [-extent, extent, z]])
    return Plane3D(ident, np.array([0.0, 0.0, 1.0]), z, poly)


def _wall_x(x0: float, extent: float = 6.0, height: float = 3.0) -> Plane3D:
    """Wall x = x0 facing +x (the cameras stand at x > x0)."""
    poly = np.array([[x0, -extent, 0], [x0, extent, 0], [x0, extent, height], [x0, -extent, height]], float)
    return Plane3D("wall", np.array([1.0, 0.0, 0.0]), x0, poly)


def _cameras(rng, size, f, heights=(2.2, 2.2), baseline=1.0, rectified=False) -> tuple[Camera, Camera]:
    target = np.array([0.0, 0.0, 0.2]) + rng.normal(0, 0.05, 3)
    dist = 2.6 + rng.uniform(-0.2, 0.2)
    angle = rng.uniform(-0.3, 0.3)
    mid = np.array([dist * np.cos(angle), dist * np.sin(angle), 0.0])
    side = np.array([-np.sin(angle), np.cos(angle), 0.0])
    ca = mid - side * baseline / 2 + [0, 0, heights[0]]
    cb = mid + side * baseline / 2 + [0, 0, heights[1]]
    if rectified:
        cam_a = look_at_camera(ca, target, f, size)
        # Same orientation, centre shifted along the camera's x axis: epipole at infinity.
        cb = ca + cam_a.R[0] * baseline
        return cam_a, Camera(cam_a.K, cam_a.R, -cam_a.R @ cb, size)
    return (
        look_at_camera(ca, target + rng.normal(0, 0.05, 3), f * rng.uniform(0.95, 1.05), size, rng, 4.0),
        look_at_camera(cb, target + rng.normal(0, 0.05, 3), f * rng.uniform(0.95, 1.05), size, rng, 4.0),
    )


SCENE_KINDS = ("box", "rectified", "unequal", "wall", "slab", "two_boxes")
# Scenes with faceted curved objects or several objects; kept out of SCENE_KINDS, which
# the exact-visibility benchmarks and tests sweep.
CURVED_KINDS = ("cylinder", "sphere", "clutter")
# A low free-standing wall, whose shadow falls on the floor that both views see behind it.
PLANE_OCCLUDER_KINDS = ("partition",)


def make_scene(kind: str, seed: int = 0, size: tuple[int, int] = (240, 180)) -> Scene3D:
    """A random physical scene of a given kind (see :data:`SCENE_KINDS` and :data:`CURVED_KINDS`)."""
    rng = np.random.default_rng(seed)
    f = 0.9 * size[0]
    yaw = rng.uniform(0, np.pi / 2)
    main_box = box(rng.normal(0, 0.05, 2), rng.uniform([0.3, 0.3, 0.3], [0.5, 0.5, 0.6]), yaw)
    if kind == "box":
        return Scene3D(_cameras(rng, size, f), (_ground(),), (main_box,))
    if kind == "rectified":
        return Scene3D(_cameras(rng, size, f, rectified=True), (_ground(),), (main_box,))
    if kind == "unequal":
        return Scene3D(_cameras(rng, size, f, heights=(1.6, 2.8)), (_ground(),), (main_box,))
    if kind == "two_boxes":
        other = box(rng.normal([0.55, 0.45], 0.05), rng.uniform([0.2, 0.2, 0.2], [0.3, 0.3, 0.5]), -yaw, ident="box2")
        return Scene3D(_cameras(rng, size, f), (_ground(),), (main_box, other))
    if kind == "wall":
        near_wall = box([-0.55, 0.0], [0.3, 0.4, 0.9], 0.1, ident="tall")
        return Scene3D(_cameras(rng, size, f), (_ground(), _wall_x(-0.8)), (near_wall,))
    if kind == "slab":
        slab_top = 0.35
        slab = box([0.0, 0.0], [0.9, 0.9, slab_top], 0.0, ident="slab")
        top = Plane3D("slab", np.array([0.0, 0.0, 1.0]), slab_top, slab.vertices[4:])
        on_slab = box([0.05, -0.05], [0.2, 0.2, 0.3], yaw, z0=slab_top, ident="cube", plane=1)
        return Scene3D(_cameras(rng, size, f), (_ground(), top), (slab, on_slab))
    if kind == "partition":
        wall = _wall_x(-0.75 + rng.uniform(-0.05, 0.05), extent=rng.uniform(0.6, 0.9), height=rng.uniform(0.35, 0.5))
        return Scene3D(_cameras(rng, size, f, heights=(2.2, 2.6)), (_ground(), wall), (main_box,))
    if kind == "cylinder":
        drum = cylinder(rng.normal(0, 0.05, 2), rng.uniform(0.15, 0.25), rng.uniform(0.3, 0.6))
        return Scene3D(_cameras(rng, size, f), (_ground(),), (drum, _side_box(rng, yaw)))
    if kind == "sphere":
        ball = sphere(rng.normal(0, 0.05, 2), rng.uniform(0.18, 0.26))
        return Scene3D(_cameras(rng, size, f), (_ground(),), (ball, _side_box(rng, yaw)))
    if kind == "clutter":
        cameras = _cameras(rng, size, f)
        return Scene3D(cameras, (_ground(),), _clutter(rng, cameras))
    raise ValueError(f"unknown scene kind '{kind}': expected one of "
                     f"{', '.join(SCENE_KINDS + CURVED_KINDS + PLANE_OCCLUDER_KINDS)}")


def _side_box(rng, yaw: float) -> Object3D:
    """A smaller box beside an object at the origin."""
    return box(rng.normal([0.55, 0.45], 0.03), rng.uniform([0.2, 0.2, 0.2], [0.28, 0.28, 0.45]), -yaw, ident="box")


def _clutter(rng, cameras: tuple[Camera, Camera]) -> tuple[Object3D, ...]:
    """Four objects laid out in the cameras' frame: a low cylinder in front hides part of a tall box from view A.

    ``u`` points from the origin towards the cameras (horizontally), ``s`` from camera A
    towards camera B. Seen from A, the front cylinder (on A's side) covers the lower
    part of the tall box behind it; from B it stands clear of it.
    """
    ca, cb = (c.centre for c in cameras)
    s = np.r_[(cb - ca)[:2], 0.0]
    s /= np.linalg.norm(s)
    u = np.cross(s, [0.0, 0.0, 1.0])
    u *= np.sign(u @ (ca + cb))

    def at(du, ds):
        return (du * u + ds * s)[:2] + rng.normal(0, 0.015, 2)

    facing = np.arctan2(u[1], u[0])
    return (
        box(at(-0.45, 0.0), rng.uniform([0.24, 0.24, 0.7], [0.28, 0.28, 0.85]), facing + rng.uniform(-0.2, 0.2), ident="tall"),
        cylinder(at(0.15, -0.22), rng.uniform(0.09, 0.11), rng.uniform(0.5, 0.55), ident="front"),
        box(at(0.3, 0.38), rng.uniform([0.16, 0.16, 0.18], [0.22, 0.22, 0.3]), rng.uniform(0, np.pi / 2), ident="small"),
        cylinder(at(-0.3, 0.55), rng.uniform(0.13, 0.16), rng.uniform(0.15, 0.25), facets=16, ident="drum"),
    )


# --- 2D data from the 3D model -------------------------------------------------------------


def _clip_front(poly3: np.ndarray, cam: Camera, near: float = 0.05) -> np.ndarray:
    """Clip a 3D polygon to the part at depth >= near (Sutherland-Hodgman)."""
    z = cam.depth(poly3) - near
    out = []
    for i in range(len(poly3)):
        p, q, zp, zq = poly3[i], poly3[(i + 1) % len(poly3)], z[i], z[(i + 1) % len(poly3)]
        if zp >= 0:
            out.append(p)
        if (zp >= 0) != (zq >= 0):
            out.append(p + zp / (zp - zq) * (q - p))
    return np.array(out)


def _plane_samples(plane: Plane3D, rng, n: int) -> np.ndarray:
    """n random points inside a convex 3D polygon (barycentric over a fan)."""
    poly = plane.polygon
    tris = [(poly[0], poly[i], poly[i + 1]) for i in range(1, len(poly) - 1)]
    areas = np.array([np.linalg.norm(np.cross(b - a, c - a)) for a, b, c in tris])
    pick = rng.choice(len(tris), n, p=areas / areas.sum())
    r1, r2 = rng.uniform(size=n), rng.uniform(size=n)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    a, b, c = (np.array([tris[i][j] for i in pick]) for j in range(3))
    return a + r1[:, None] * (b - a) + r2[:, None] * (c - a)


def _visible_reference_points(scene: Scene3D, k: int, rng, n: int) -> np.ndarray:
    """n points of plane k seen (unoccluded, inside the image) in both views."""
    found = []
    for _ in range(50):
        pts = _plane_samples(scene.planes[k], rng, 4 * n)
        ok = np.ones(len(pts), bool)
        for cam in scene.cameras:
            ok &= _sees(scene, cam, pts, k)
        found.extend(pts[ok])
        if len(found) >= n:
            break
    return np.array(found[:n])


def _sees(scene: Scene3D, cam: Camera, pts: np.ndarray, k: int) -> np.ndarray:
    w, h = cam.size
    pix = cam.project(pts)
    inside = (cam.depth(pts) > 0) & (pix[:, 0] >= 0) & (pix[:, 0] <= w - 1) & (pix[:, 1] >= 0) & (pix[:, 1] <= h - 1)
    dirs = pts - cam.centre
    hit_t, _ = _first_hit(scene, np.broadcast_to(cam.centre, pts.shape), dirs)
    return inside & (np.abs(hit_t - 1.0) < 1e-6)


def visible_in_both(scene: Scene3D, k: int, points: np.ndarray) -> np.ndarray:
    """(N,) bool: which 3D points of plane k both cameras see (in the image, unoccluded)."""
    points = np.asarray(points, dtype=np.float64)
    return _sees(scene, scene.cameras[0], points, k) & _sees(scene, scene.cameras[1], points, k)


def correspondences(scene: Scene3D, rng=None, noise_px: float = 0.0, n_points: int = 12) -> Correspondences:
    """The 2D input the pipeline sees: reference points, regions and object vertices.

    Args:
        scene: the 3D scene.
        rng: generator for the reference points and the noise.
        noise_px: Gaussian noise (pixels) added to every point independently.
        n_points: reference points per plane.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    cam_a, cam_b = scene.cameras
    # The noise has its own generator, drawn first and always, so that the reference
    # points placed next are the same whatever noise_px is (a noise sweep then varies
    # only the noise).
    noise_rng = np.random.default_rng(rng.integers(2**63))

    def noisy(x):
        return x + noise_rng.normal(0.0, noise_px, x.shape) if noise_px > 0 else x

    planes = []
    for k, plane in enumerate(scene.planes):
        pts = _visible_reference_points(scene, k, rng, n_points)
        regions = [cam.project(_clip_front(plane.polygon, cam)) for cam in scene.cameras]
        ids = tuple(f"{plane.id}{i}" for i in range(len(pts)))
        planes.append(Plane(plane.id, ids, noisy(cam_a.project(pts)), noisy(cam_b.project(pts)), *regions))
    objects = []
    for obj in scene.objects:
        ids = tuple(f"{obj.id}_{i}" for i in range(len(obj.vertices)))
        objects.append(
            SceneObject(obj.id, obj.plane, ids, noisy(cam_a.project(obj.vertices)), noisy(cam_b.project(obj.vertices)),
                        obj.base.copy(), obj.faces)
        )
    return Correspondences(tuple(planes), tuple(objects))


# --- ray casting and shadow rays ----------------------------------------------------------


def _triangles(scene: Scene3D) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3, 3) world triangles of all objects and (T,) their object index."""
    tris, owner = [], []
    for n, obj in enumerate(scene.objects):
        for f in obj.faces:
            for i in range(1, len(f) - 1):
                tris.append(obj.vertices[[f[0], f[i], f[i + 1]]])
                owner.append(n)
    return np.array(tris), np.array(owner)


def _occluder_triangles(scene: Scene3D) -> np.ndarray:
    """(T, 3, 3) world triangles of everything opaque: the objects and the planes' polygons (convex, fanned)."""
    tris = [_triangles(scene)[0].reshape(-1, 3, 3)]
    for plane in scene.planes:
        poly = plane.polygon
        tris.append(np.array([poly[[0, i, i + 1]] for i in range(1, len(poly) - 1)]))
    return np.concatenate(tris)


def _ray_triangles(origins: np.ndarray, dirs: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Moller-Trumbore: (N, T) ray parameters of hits (inf for misses)."""
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    pvec = np.cross(dirs[:, None, :], e2[None])
    det = np.einsum("tk,ntk->nt", e1, pvec)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        tvec = origins[:, None, :] - v0[None]
        u = np.einsum("ntk,ntk->nt", tvec, pvec) * inv
        qvec = np.cross(tvec, e1[None])
        v = np.einsum("nk,ntk->nt", dirs, qvec) * inv
        t = np.einsum("tk,ntk->nt", e2, qvec) * inv
    ok = (np.abs(det) > 1e-14) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    return np.where(ok, t, np.inf)


def _plane_hits(plane: Plane3D, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """(N,) ray parameters where rays meet the plane inside its polygon (inf otherwise)."""
    denom = dirs @ plane.normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (plane.d - origins @ plane.normal) / denom
    pts = origins + t[:, None] * dirs
    poly = plane.polygon
    winding = np.sign(np.cross(poly[1] - poly[0], poly[2] - poly[0]) @ plane.normal)
    inside = np.ones(len(pts), bool)
    for i in range(len(poly)):
        edge = poly[(i + 1) % len(poly)] - poly[i]
        inside &= winding * (np.cross(edge, pts - poly[i]) @ plane.normal) >= 0
    return np.where((t > 1e-9) & inside & np.isfinite(t), t, np.inf)


def _rays_near(origins: np.ndarray, dirs: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """(N,) bool: rays whose line passes within ``radius`` of ``centre`` (with a small margin)."""
    rel = centre - origins
    along = np.einsum("nk,nk->n", rel, dirs) / np.einsum("nk,nk->n", dirs, dirs)
    miss = rel - along[:, None] * dirs
    return np.einsum("nk,nk->n", miss, miss) <= (radius * (1 + 1e-6) + 1e-9) ** 2


def _object_hits(scene: Scene3D, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest object triangle of each ray: parameter (N,) (inf for none) and index into :func:`_triangles` (-1).

    Each object's triangles are tested only on the rays that pass its bounding sphere.
    """
    best = np.full(len(dirs), np.inf)
    index = np.full(len(dirs), -1)
    tris, owner = _triangles(scene)
    for n in range(len(scene.objects)):
        own = np.flatnonzero(owner == n)
        corners = tris[own].reshape(-1, 3)
        centre = (corners.min(axis=0) + corners.max(axis=0)) / 2
        radius = float(np.linalg.norm(corners - centre, axis=1).max())
        rays = np.flatnonzero(_rays_near(origins, dirs, centre, radius))
        for chunk in range(0, len(rays), 4096):
            r = rays[chunk : chunk + 4096]
            t = _ray_triangles(origins[r], dirs[r], tris[own])
            j = t.argmin(axis=1)
            t = t[np.arange(len(r)), j]
            closer = t < best[r]
            best[r[closer]], index[r[closer]] = t[closer], own[j[closer]]
    return best, index


def _nearest_hits(scene: Scene3D, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hit of each ray: parameter, label (plane index, -2 object, -1 none) and object triangle (-1), all (N,)."""
    origins, dirs = np.asarray(origins, float), np.asarray(dirs, float)
    best = np.full(len(dirs), np.inf)
    label = np.full(len(dirs), -1)
    for k, plane in enumerate(scene.planes):
        t = _plane_hits(plane, origins, dirs)
        better = t < best
        best[better], label[better] = t[better], k
    triangle = np.full(len(dirs), -1)
    if scene.objects:
        t, index = _object_hits(scene, origins, dirs)
        better = t < best - 1e-9
        best[better], label[better], triangle[better] = t[better], -2, index[better]
    return best, label, triangle


def _first_hit(scene: Scene3D, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of each ray: parameter (N,) and label (N,) = plane index, -2 object, -1 none."""
    best, label, _ = _nearest_hits(scene, origins, dirs)
    return best, label


def _view_hits(scene: Scene3D, view: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every pixel's ray of a view: parameters, labels and object triangles (H*W,), and directions (H*W, 3)."""
    cam = scene.cameras[view]
    dirs = cam.rays().reshape(-1, 3)
    t, label, triangle = _nearest_hits(scene, np.broadcast_to(cam.centre, dirs.shape), dirs)
    return t, label, triangle, dirs


def ray_cast(scene: Scene3D, view: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel visible surface of a view: (H, W) labels and (H, W, 3) world points."""
    cam = scene.cameras[view]
    w, h = cam.size
    t, label, _, dirs = _view_hits(scene, view)
    pts = cam.centre + np.where(np.isfinite(t), t, 0.0)[:, None] * dirs
    return label.reshape(h, w), pts.reshape(h, w, 3)


def truth_visibility(
    scene: Scene3D, view: int, mu_range: tuple[float, float] = (0.0, 1.0), samples: int | None = None
) -> np.ndarray:
    """Visibility of the light segment from each receiving-plane pixel of a view.

    With ``samples=None`` it is computed analytically in metric 3D: for a plane point
    P and a triangle, the light points L whose segment to P crosses the triangle
    are those inside the triangle's cone from P, beyond the triangle: four linear
    conditions on ``mu``. With ``samples=N`` it is measured by shadow rays to the
    midpoints of N equal steps of the light (uniform in 3D along ``C_A -> C_B``),
    whose error is at most (occluded intervals) / N per pixel. A light point behind
    the receiving plane counts as not visible.

    Returns:
        (H, W) float64 in [0, 1], NaN off the receiving planes.
    """
    labels, pts = ray_cast(scene, view)
    vis = np.full(labels.shape, np.nan)
    for k in range(len(scene.planes)):
        rows, cols = np.nonzero(labels == k)
        if samples is None:
            vis[rows, cols] = analytic_visibility(scene, k, pts[rows, cols], mu_range)
        else:
            vis[rows, cols] = sampled_visibility(scene, k, pts[rows, cols], mu_range, samples)
    return vis


def light_points(scene: Scene3D, mu_range: tuple[float, float], samples: int) -> np.ndarray:
    """(N, 3) midpoints of N equal steps of the light segment."""
    ca, cb = (c.centre for c in scene.cameras)
    mu = mu_range[0] + (np.arange(samples) + 0.5) * (mu_range[1] - mu_range[0]) / samples
    return ca + mu[:, None] * (cb - ca)


def sampled_visibility(scene: Scene3D, k: int, points: np.ndarray, mu_range, samples: int) -> np.ndarray:
    """Share of ``samples`` light points reaching each point of plane k, by shadow rays (Moller-Trumbore)."""
    plane = scene.planes[k]
    lights = light_points(scene, mu_range, samples)
    in_front = (lights @ plane.normal - plane.d) > 0
    tris = _occluder_triangles(scene)
    out = np.empty(len(points))
    for start in range(0, len(points), 32):
        chunk = points[start : start + 32]
        origins = np.repeat(lights[None], len(chunk), axis=0).reshape(-1, 3)
        dirs = (chunk[:, None, :] - lights[None]).reshape(-1, 3)
        t = _ray_triangles(origins, dirs, tris).min(axis=1).reshape(len(chunk), len(lights))
        out[start : start + 32] = ((t >= 1.0 - 1e-9) & in_front[None]).mean(axis=1)
    return out


def analytic_visibility(scene: Scene3D, k: int, points: np.ndarray, mu_range) -> np.ndarray:
    """Exact share of the light [mu0, mu1] reaching each point of plane k, in metric 3D."""
    mu0, mu1 = mu_range
    ca, cb = (c.centre for c in scene.cameras)
    tris = _occluder_triangles(scene)
    lo = np.full((len(points), len(tris)), mu0)
    hi = np.full((len(points), len(tris)), mu0)
    for t, tri in enumerate(tris):
        lo[:, t], hi[:, t] = _cone_interval(points, tri, ca, cb - ca, mu0, mu1)
    blocked = _union(lo, hi)
    plane = scene.planes[k]
    # Light points behind the receiving plane reach nothing on it.
    h0, h1 = (plane.normal @ (ca + m * (cb - ca)) - plane.d for m in (mu0, mu1))
    behind = 0.0
    if min(h0, h1) < 0:
        root = mu0 + (mu1 - mu0) * h0 / (h0 - h1)
        behind = (root - mu0) if h0 < 0 else (mu1 - root)
    return np.clip(1.0 - (blocked + behind) / (mu1 - mu0), 0.0, 1.0)


def _cone_interval(points, tri, origin, direction, mu0, mu1):
    """Per point, the mu-interval where ``origin + mu direction`` lies in the triangle's shadow cone."""
    rel = [tri[i][None] - points for i in range(3)]
    conds_a, conds_b = [], []  # condition value = a + mu b >= 0
    for i, j, m in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        n = np.cross(rel[i], rel[j])
        side = np.sign(np.einsum("nk,nk->n", n, rel[m]))[:, None] * n
        conds_a.append(np.einsum("nk,nk->n", side, origin[None] - points))
        conds_b.append(side @ direction)
    normal = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    normal = normal / np.linalg.norm(normal)
    offset = (points - tri[0]) @ normal
    # A point on the triangle's own plane (a slab's top) is never behind it.
    p_side = np.where(np.abs(offset) < 1e-9, 0.0, np.sign(offset))
    conds_a.append(-p_side * ((origin - tri[0]) @ normal))
    conds_b.append(-p_side * (direction @ normal))
    a, b = np.stack(conds_a, 1), np.stack(conds_b, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        root = -a / b
    lo = np.maximum(np.where(b > 0, root, -np.inf).max(1), mu0)
    hi = np.minimum(np.where(b < 0, root, np.inf).min(1), mu1)
    dead = ((b == 0) & (a < 0)).any(1) | (p_side == 0)
    empty = dead | ~(hi > lo)
    return np.where(empty, mu0, lo), np.where(empty, mu0, hi)


def _union(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    order = np.argsort(lo, axis=1)
    lo, hi = np.take_along_axis(lo, order, 1), np.take_along_axis(hi, order, 1)
    total = hi[:, 0] - lo[:, 0]
    reach = hi[:, 0].copy()
    for m in range(1, lo.shape[1]):
        total += np.clip(hi[:, m] - np.maximum(lo[:, m], reach), 0, None)
        reach = np.maximum(reach, hi[:, m])
    return total


def surface_gamma(scene: Scene3D, view: int, geom: ViewGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel's visible surface and its relative affine structure in ``geom``'s frame.

    The ray-cast point of every pixel (:func:`ray_cast`) is projected into the other
    camera, and its ``gamma`` solved from ``x_other ~ H x_own + gamma e_other``
    (:func:`shadow.epipolar.relative_affine_structure`) with the frame's oriented ``H``
    and ``e_other``: 0 on plane 0, positive above it on the cameras' side.

    Args:
        geom: the view's geometry (``view_inputs(scene, view)[0]``).

    Returns:
        ``(labels, gamma)``: (H, W) labels as :func:`ray_cast` gives them, and (H, W)
        gamma, NaN where the ray hits nothing.
    """
    from shadow.epipolar import relative_affine_structure

    labels, pts = ray_cast(scene, view)
    h, w = labels.shape
    hit = labels != -1
    ys, xs = np.nonzero(hit)
    other = scene.cameras[1 - view].project(pts[hit])
    gamma = np.full((h, w), np.nan)
    gamma[hit] = relative_affine_structure(geom.frame.H, geom.frame.e_other, np.stack([xs, ys], 1).astype(float), other)
    return labels, gamma


def render_flat(scene: Scene3D, view: int) -> np.ndarray:
    """A simple 8-bit BGR picture of a view: checkered planes, grey-shaded objects.

    Not photoreal (that is the Mitsuba data's job); it gives the CLI real image
    files whose pixels agree with the geometry.
    """
    labels, pts = ray_cast(scene, view)
    h, w = labels.shape
    img = np.full((h, w, 3), 40, dtype=np.uint8)
    for k, _plane in enumerate(scene.planes):
        m = labels == k
        u = np.floor(pts[..., 0] * 4) + np.floor(pts[..., 1] * 4) + np.floor(pts[..., 2] * 4)
        shade = np.where(u % 2 == 0, 170, 120) + 20 * k
        img[m] = np.clip(shade[m], 0, 255)[:, None]
    img[labels == -2] = (90, 110, 200)
    return img


# Textured rendering: colour is a function of the world point, so the views agree.
_BACKGROUND_GREY = 40
# BGR base colours, planes first then objects (cycled when there are more surfaces).
_PLANE_COLOURS = ((130, 150, 170), (165, 140, 120), (120, 160, 140))
_OBJECT_COLOURS = ((70, 95, 200), (85, 175, 95), (195, 115, 70), (60, 175, 200), (175, 85, 165), (160, 160, 60))
_LIGHT = np.array([0.4, 0.3, 1.0]) / np.linalg.norm([0.4, 0.3, 1.0])
_AMBIENT = 0.3
# Wave periods in pixels at the objects' distance, their amplitudes, waves per scale, and contrast.
_TEXTURE_PERIODS_PX = (12.0, 28.0, 64.0)
_TEXTURE_AMPLITUDES = (0.6, 0.8, 1.0)
_WAVES_PER_SCALE = 8
_TEXTURE_CONTRAST = 0.3
# Waves fade out between these image periods (pixels) instead of aliasing.
_ALIAS_FADE_PX = (3.0, 5.0)


@dataclass(frozen=True)
class _Texture:
    """Sinusoids ``sum_m amplitude_m cos(waves_m . X + phases[surface, m])``: (M, 3) rad/m, (M,), (S, M)."""

    waves: np.ndarray
    amplitudes: np.ndarray
    phases: np.ndarray


def _metres_per_pixel(scene: Scene3D) -> float:
    """Footprint of a pixel at the objects (or the world origin), averaged over the two cameras."""
    target = np.mean([o.vertices.mean(axis=0) for o in scene.objects], axis=0) if scene.objects else np.zeros(3)
    return float(np.mean([c.depth(target[None])[0] / c.K[0, 0] for c in scene.cameras]))


def _random_texture(scene: Scene3D, rng) -> _Texture:
    """Random 3D sinusoids at the scales of :data:`_TEXTURE_PERIODS_PX`, with independent phases per surface."""
    scale = _metres_per_pixel(scene)
    waves, amplitudes = [], []
    for period, amplitude in zip(_TEXTURE_PERIODS_PX, _TEXTURE_AMPLITUDES):
        direction = rng.normal(size=(_WAVES_PER_SCALE, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        length = period * scale * rng.uniform(0.85, 1.15, _WAVES_PER_SCALE)
        waves.append(2 * np.pi * direction / length[:, None])
        amplitudes.append(np.full(_WAVES_PER_SCALE, amplitude))
    surfaces = len(scene.planes) + len(scene.objects)
    phases = rng.uniform(0, 2 * np.pi, (surfaces, _WAVES_PER_SCALE * len(_TEXTURE_PERIODS_PX)))
    return _Texture(np.concatenate(waves), np.concatenate(amplitudes), phases)


def _image_frequencies(cam: Camera, t: np.ndarray, dirs: np.ndarray, normals: np.ndarray, waves: np.ndarray) -> np.ndarray:
    """(N, M) radians per pixel of each wave on each pixel's surface, seen in ``cam``.

    The world point of a pixel on a surface with normal n is ``C + t d`` with
    ``t = (n . (P - C)) / (n . d)``, so ``dX/du = t (I - d n^T / (n . d)) dd/du``.
    """
    ray_step = cam.R.T @ np.linalg.inv(cam.K)[:, :2]  # dd/d(u, v), (3, 2)
    along = (dirs @ waves.T) / np.einsum("nk,nk->n", dirs, normals)[:, None]
    grad = t[:, None, None] * ((waves @ ray_step)[None] - along[:, :, None] * (normals @ ray_step)[:, None, :])
    return np.linalg.norm(grad, axis=2)


def _alias_fade(frequency: np.ndarray) -> np.ndarray:
    """Weight in [0, 1] of a wave of the given radians per pixel: 0 below the fade's shorter period, 1 above its longer."""
    lo, hi = _ALIAS_FADE_PX
    with np.errstate(divide="ignore"):
        period = 2 * np.pi / frequency
    x = np.clip((period - lo) / (hi - lo), 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _texture_values(texture: _Texture, pts: np.ndarray, surface: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(N,) texture of unit variance (before fading) at world points of the given surfaces."""
    waves = np.cos(pts @ texture.waves.T + texture.phases[surface])
    norm = np.sqrt(np.sum(texture.amplitudes**2) / 2)
    return (waves * weights) @ texture.amplitudes / norm


def _surface_normals(scene: Scene3D, label: np.ndarray, triangle: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals of the hit surfaces: the plane's, or the hit triangle's (outward); zero for no hit."""
    normals = np.zeros((len(label), 3))
    for k, plane in enumerate(scene.planes):
        normals[label == k] = plane.normal
    tris, _ = _triangles(scene)
    if len(tris):
        face = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        face /= np.linalg.norm(face, axis=1, keepdims=True)
        on_object = label == -2
        normals[on_object] = face[triangle[on_object]]
    return normals


def _surface_index(scene: Scene3D, label: np.ndarray, triangle: np.ndarray) -> np.ndarray:
    """(N,) surface of each hit: plane k is k, object n is ``len(planes) + n``; -1 for no hit."""
    surface = np.where(label >= 0, label, -1)
    if scene.objects:
        _, owner = _triangles(scene)
        on_object = label == -2
        surface[on_object] = len(scene.planes) + owner[triangle[on_object]]
    return surface


def _base_colours(scene: Scene3D) -> np.ndarray:
    """(S, 3) BGR base colour of every surface, planes first."""
    planes = [_PLANE_COLOURS[k % len(_PLANE_COLOURS)] for k in range(len(scene.planes))]
    objects = [_OBJECT_COLOURS[n % len(_OBJECT_COLOURS)] for n in range(len(scene.objects))]
    return np.array(planes + objects, dtype=np.float64).reshape(-1, 3)


def _lambert(normals: np.ndarray) -> np.ndarray:
    """(N,) ambient plus diffuse shading under the fixed directional light :data:`_LIGHT`."""
    return _AMBIENT + (1 - _AMBIENT) * np.clip(normals @ _LIGHT, 0.0, None)


def render_textured(scene: Scene3D, view: int, seed: int = 0, noise: float = 0.0) -> np.ndarray:
    """An 8-bit BGR picture of a view with band-limited texture fixed to the surfaces.

    Each pixel's colour is a function of its ray-cast world point (:func:`ray_cast`) and
    surface only, so a point has the same colour in both views: a base colour per
    surface (each plane, each object) times ``1 + 0.3 texture``, where the texture is a
    sum of random 3D sinusoids (8 directions at each of 3 scales, periods of about 12,
    28 and 64 pixels at the objects' distance), shaded by ``0.3 + 0.7 max(0, n . l)``
    with the surface's normal (an object's from its hit face) and a fixed light
    direction. A wave whose period on the image falls below 5 pixels (a far or grazing
    surface) fades out, gone at 3, instead of aliasing; only there do the views'
    colours differ by more than resampling. Pixels that hit nothing are dark grey.

    Args:
        scene: the 3D scene.
        view: 0 for camera A, 1 for camera B.
        seed: the texture (the same for both views of a seed) and the noise.
        noise: standard deviation (grey levels) of Gaussian noise added to every
            pixel and channel independently, different in each view.

    Returns:
        (H, W, 3) uint8.
    """
    cam = scene.cameras[view]
    w, h = cam.size
    texture_seed, *noise_seeds = np.random.SeedSequence(seed).spawn(3)
    t, label, triangle, dirs = _view_hits(scene, view)
    hit = label != -1
    pts = cam.centre + t[hit, None] * dirs[hit]
    normals = _surface_normals(scene, label, triangle)[hit]
    surface = _surface_index(scene, label, triangle)[hit]
    texture = _random_texture(scene, np.random.default_rng(texture_seed))
    fade = _alias_fade(_image_frequencies(cam, t[hit], dirs[hit], normals, texture.waves))
    albedo = _base_colours(scene)[surface] * (1 + _TEXTURE_CONTRAST * _texture_values(texture, pts, surface, fade))[:, None]
    img = np.full((h * w, 3), float(_BACKGROUND_GREY))
    img[hit] = albedo * _lambert(normals)[:, None]
    if noise > 0:
        img += np.random.default_rng(noise_seeds[view]).normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8).reshape(h, w, 3)


# --- shared by tests and benchmarks ---------------------------------------------------------


def view_inputs(
    scene: Scene3D, view: int, rng=None, noise_px: float = 0.0
) -> tuple[ViewGeometry, Correspondences, list[LiftedObject]]:
    """One view's geometry, correspondences (that view as A) and lifted objects, solved from 2D data.

    The height ratio is the scene's true one (``1 / rho`` for view B).
    """
    corr = correspondences(scene, rng, noise_px)
    rho = scene.height_ratio()
    if view == 1:
        corr, rho = corr.swapped(), 1.0 / rho
    geom = solve_view(corr, rho)
    lifted, _ = lift_objects(geom, corr)
    return geom, corr, lifted


def shadow_edge_band(reference: np.ndarray) -> np.ndarray:
    """(H, W) pixels within 1 px of a shadow edge or surface boundary of a visibility map.

    An edge is a jump of more than 0.1 between 4-neighbours (NaN counts as -1).
    """
    from skimage.morphology import dilation, disk

    filled = np.where(np.isfinite(reference), reference, -1.0)
    jump = np.zeros(reference.shape, bool)
    jump[:, 1:] |= np.abs(np.diff(filled, axis=1)) > 0.1
    jump[1:, :] |= np.abs(np.diff(filled, axis=0)) > 0.1
    return dilation(jump, disk(1))
