"""Invariants of the bundled rendered scenes (no rendering needed)."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline import evaluate as ev
from pipeline.scenes import DEFAULT_SCENE, list_scenes, load_scene, marker_reprojection

EXPECTED = ["box_markers", "clutter", "curved", "curved_textured", "hard", "low_texture_floor", "low_wall",
            "multi_objects", "no_markers", "room_corner", "slab", "textured_objects", "unequal_heights"]
# scenes without markers (their points.json holds projected plane points)
NO_MARKERS = ["clutter", "no_markers", "textured_objects"]
SCENES = list_scenes()


@pytest.fixture(scope="module", params=SCENES)
def scene(request):
    return load_scene(request.param)


def test_all_scenes_bundled():
    assert SCENES == EXPECTED
    assert DEFAULT_SCENE in SCENES


def test_unknown_scene_message():
    with pytest.raises(ValueError, match=r"unknown scene 'nope': expected one of .*box_markers"):
        load_scene("nope")


def test_images(scene):
    a, b = scene.load_images()
    for im in (a, b):
        assert im.shape == (scene.height, scene.width, 3) and im.dtype == np.uint8
        assert 40 < im.mean() < 220 and im.std() > 10  # exposed, textured


def test_truth_arrays(scene):
    t = scene.truth
    H, W = scene.height, scene.width
    for v in "ab":
        vis, pid, oid, pb = t.get("vis", v), t.get("plane_id", v), t.get("object_id", v), t.get("vis_point_b", v)
        assert vis.shape == pid.shape == oid.shape == pb.shape == (H, W)
        assert vis.dtype == np.float32 and pb.dtype == np.float32
        assert pid.dtype == np.int8 and oid.dtype == np.int8
        on = pid >= 0
        assert np.array_equal(np.isfinite(vis), on)
        assert np.array_equal(np.isfinite(pb), on)
        assert not np.any(on & (oid >= 0)), "a pixel is both plane and object"
        assert pid.max() < len(scene.planes) and pid.min() >= -1
        assert oid.max() < len(scene.objects) and oid.min() >= -1
        assert (oid >= 0).any() and on.mean() > 0.3
        assert np.all((vis[on] >= 0) & (vis[on] <= 1))
        assert set(np.unique(pb[on])) <= {0.0, 1.0}
        # a visibility quantised to the light samples (>= 256)
        n_light = scene.meta["render"]["light_samples_truth"]
        assert n_light >= 256
        assert np.allclose(vis[on] * n_light, np.round(vis[on] * n_light), atol=1e-3)
        # the soft shadow is partly visible in each view, mostly lit elsewhere
        shadow = (vis[on] < 0.98).mean()
        assert 0.003 < shadow < 0.2
        assert (vis[on] == 1).mean() > 0.8
        # C_B ends the segment: where it is hidden the segment is (almost always)
        # partly hidden, and the segment's umbra is in C_B's shadow.  C_B itself is
        # not one of the midpoint samples, so grazing pixels may disagree.
        hidden_b = pb[on] == 0
        if v == "a":
            assert hidden_b.sum() > 100
        assert (vis[on][hidden_b] == 1).sum() <= max(10, 0.02 * hidden_b.sum())
        umbra = vis[on] == 0
        if v == "a":
            assert (pb[on][umbra] == 1).sum() <= max(10, 0.02 * umbra.sum())
        else:  # B sees what C_B lights: a full umbra is seen only at grazing pixels
            assert umbra.sum() < 1e-3 * on.sum()
    # view B sees everything a light at C_B lights: the point-light shadow of C_B is
    # invisible in view B, up to pixels grazing the objects' silhouettes
    pb_b = t.vis_point_b_b[t.plane_id_b >= 0]
    assert (pb_b == 0).mean() < 1e-3


def test_cameras(scene):
    for v in "ab":
        c = scene.cameras[v]
        assert np.allclose(c.R @ c.R.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(c.R), 1)
        assert np.allclose(c.centre, -c.R.T @ c.t, atol=1e-9)
        assert c.K[2, 2] == 1 and c.K[0, 1] == 0
    base = np.linalg.norm(scene.cameras["a"].centre - scene.cameras["b"].centre)
    assert 0.5 <= base <= 2.5


def _homography_from_points(scene, plane, rng):
    """Fit H_ab from projections of random 3D points of the plane (independent of the
    closed form used by the generator)."""
    n, d = plane.normal, plane.d
    e1 = np.cross(n, [0.3, 0.5, 0.8])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    P0 = n * d + 0.3 * e1
    st = rng.uniform(-1.0, 1.0, (50, 2))
    X = P0 + st[:, :1] * e1 + st[:, 1:] * e2
    xa, xb = scene.cameras["a"].project(X), scene.cameras["b"].project(X)
    # normalised DLT
    A = []
    for (x, y), (u, w) in zip(xa, xb):
        A.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        A.append([0, 0, 0, -x, -y, -1, w * x, w * y, w])
    H = np.linalg.svd(np.asarray(A))[2][-1].reshape(3, 3)
    return H / H[2, 2], xa, xb


def test_planes_and_homographies(scene):
    rng = np.random.default_rng(0)
    ca, cb = scene.cameras["a"].centre, scene.cameras["b"].centre
    for p in scene.planes:
        assert np.isclose(np.linalg.norm(p.normal), 1)
        assert p.height_a > 0.2 and p.height_b > 0.2  # normal points towards the cameras
        assert np.isclose(p.height_a, p.normal @ ca - p.d) and np.isclose(p.height_b, p.normal @ cb - p.d)
        assert p.homography_ab[2, 2] == pytest.approx(1.0)
        Hfit, xa, xb = _homography_from_points(scene, p, rng)
        assert np.allclose(Hfit, p.homography_ab, rtol=1e-6, atol=1e-8)
        q = np.c_[xa, np.ones(len(xa))] @ p.homography_ab.T
        assert np.abs(q[:, :2] / q[:, 2:] - xb).max() < 1e-6
    g = scene.planes[0]
    assert scene.planes[0].id == "ground"
    assert scene.height_ratio == pytest.approx(g.height_b / g.height_a)


def test_unequal_heights_ratio():
    s = load_scene("unequal_heights")
    assert abs(s.height_ratio - 1) > 0.35
    for nm in ("box_markers", "no_markers"):
        assert abs(load_scene(nm).height_ratio - 1) < 0.1


def _backproject_to_plane(cam, xy, plane):
    d = np.c_[xy, np.ones(len(xy))] @ np.linalg.inv(cam.K).T @ cam.R
    s = (plane.d - plane.normal @ cam.centre) / (d @ plane.normal)
    return cam.centre + s[:, None] * d


def _poly_mask(poly, H, W):
    m = np.zeros((H * 4, W * 4), np.uint8)
    pts = np.round((np.asarray(poly) + 0.5) * 4 - 0.5).astype(np.int32)
    cv2.fillPoly(m, [pts], 1)
    return cv2.resize(m, (W, H), interpolation=cv2.INTER_AREA) > 0


def test_points_json(scene):
    pj = json.loads(scene.points_path.read_text())
    assert pj["schema"] == "shadowpair.points/1"
    assert [p["id"] for p in pj["planes"]] == scene.plane_ids
    H, W = scene.height, scene.width
    t = scene.truth
    for k, (pe, plane) in enumerate(zip(pj["planes"], scene.planes)):
        pa, pb = pe["points"]["a"], pe["points"]["b"]
        assert set(pa) == set(pb) and len(pa) >= 8, (plane.id, len(pa))
        ids = sorted(pa)
        xa = np.array([pa[i] for i in ids])
        xb = np.array([pb[i] for i in ids])
        for xy, v in ((xa, "a"), (xb, "b")):
            assert np.all((xy >= 0) & (xy <= [W - 1, H - 1]))
            # on this plane and unoccluded: the nearest pixel's first hit is this plane
            r = np.round(xy).astype(int)
            assert np.all(t.get("plane_id", v)[r[:, 1], r[:, 0]] == k), (plane.id, v)
        # the pair is a correspondence of ONE 3D point of the plane
        Xa = _backproject_to_plane(scene.cameras["a"], xa, plane)
        assert np.abs(scene.cameras["b"].project(Xa) - xb).max() < 1e-6
        # ... and homography_ab carries the view-A points onto the view-B points
        q = np.c_[xa, np.ones(len(xa))] @ plane.homography_ab.T
        assert np.abs(q[:, :2] / q[:, 2:] - xb).max() < 1e-6
        # well spread: hull covers a good part of the plane's visible area in A
        hull = cv2.contourArea(cv2.convexHull(xa.astype(np.float32)))
        vis_area = (t.plane_id_a == k).sum()
        assert hull > 0.05 * min(vis_area, H * W / 2), (plane.id, hull, vis_area)
        # region: a polygon within the image containing all the plane's pixels
        for v in "ab":
            poly = np.asarray(pe["region"][v])
            assert poly.ndim == 2 and poly.shape[1] == 2 and len(poly) >= 3
            assert np.all((poly >= -0.5 - 1e-6) & (poly <= np.array([W, H]) - 0.5 + 1e-6))
            inside = _poly_mask(poly, H, W)
            pix = t.get("plane_id", v) == k
            assert (pix & ~inside).sum() <= 0.002 * pix.sum() + 5, (plane.id, v)


def _triangulate(scene, xa, xb):
    def P(c):
        return c.K @ np.c_[c.R, c.t]
    X = cv2.triangulatePoints(P(scene.cameras["a"]), P(scene.cameras["b"]), xa.T.astype(float), xb.T.astype(float))
    return (X[:3] / X[3]).T


def test_objects_json(scene):
    pj = json.loads(scene.points_path.read_text())
    assert [o["id"] for o in pj["objects"]] == [o["id"] for o in scene.objects]
    planes = {p.id: p for p in scene.planes}
    for o in pj["objects"]:
        va, vb = o["vertices"]["a"], o["vertices"]["b"]
        assert set(va) == set(vb)
        ids = sorted(va, key=lambda s: int(s[1:]))
        X = _triangulate(scene, np.array([va[i] for i in ids]), np.array([vb[i] for i in ids]))
        X = dict(zip(ids, X))
        sup = planes[o["plane"]]
        assert o["base"] and set(o["base"]) <= set(va)
        for b in o["base"]:
            assert abs(sup.normal @ X[b] - sup.d) < 1e-6, (o["id"], b)
        # every other vertex lies on the cameras' side of the support plane
        for i in ids:
            assert sup.normal @ X[i] - sup.d > -1e-6
        # faces: planar convex polygons covering a closed surface
        edges = {}
        for f in o["faces"]:
            assert len(f) >= 3 and set(f) <= set(va)
            P = np.array([X[i] for i in f])
            c = P.mean(0)
            nrm = np.linalg.svd(P - c)[2][-1]
            assert np.abs((P - c) @ nrm).max() < 1e-6, (o["id"], f)
            for i in range(len(f)):
                e = tuple(sorted((f[i], f[(i + 1) % len(f)])))
                edges[e] = edges.get(e, 0) + 1
        assert set(edges.values()) == {2}, (o["id"], "surface not closed")
        # the object is where the truth says: its vertices' projections in view A
        # surround its pixels
        oid = [x["id"] for x in scene.objects].index(o["id"])
        pix = scene.truth.object_id_a == oid
        xa = np.array([va[i] for i in ids], np.float32)
        inside = _poly_mask(cv2.convexHull(xa).reshape(-1, 2), scene.height, scene.width)
        # curved objects: the model's vertices lie ON the true surface (inscribed
        # polyhedron), so its silhouette is slightly smaller than the rendered one
        tol = 0.05 if o["model"]["kind"] in ("sphere", "cylinder") else 0.01
        assert pix.any()
        assert (pix & ~inside).sum() <= tol * pix.sum() + 5, o["id"]


@pytest.mark.parametrize("name", [s for s in EXPECTED if s not in NO_MARKERS])
def test_marker_reprojection(name):
    """The convention check: detected ArUco corners vs reprojected 3D corners."""
    s = load_scene(name)
    res = marker_reprojection(s)
    limit = 0.5 if s.meta["render"]["degrade"] is None else 1.0
    for v in "ab":
        r = res[v]
        assert not r["unexpected"]
        assert len(r["detected"]) >= 4, (v, r["detected"])
        assert r["errors"].mean() < limit, (v, r["errors"].mean())
        assert np.median(r["errors"]) < limit
    # every plane with markers has them detected in both views
    for p in {m["plane"] for m in s.markers}:
        ids = {m["id"] for m in s.markers if m["plane"] == p}
        assert ids & set(res["a"]["detected"]) and ids & set(res["b"]["detected"]), p


@pytest.mark.parametrize("name", NO_MARKERS)
def test_no_markers_scene_has_none(name):
    s = load_scene(name)
    assert s.markers == ()
    res = marker_reprojection(s)
    assert res["a"]["detected"] == [] and res["a"]["unexpected"] == []


def _write_run(tmp_path, scene, vis_a, vis_b, planes):
    np.save(tmp_path / "visibility_a.npy", vis_a.astype(np.float32))
    np.save(tmp_path / "visibility_b.npy", vis_b.astype(np.float32))
    (tmp_path / "report.json").write_text(json.dumps({"planes": planes}))


def test_oracle_scores(scene, tmp_path):
    t = scene.truth
    fill = lambda a: np.where(np.isfinite(a), a, 1.0)
    planes = [{"id": p.id, "homography_ab": p.homography_ab.tolist()} for p in scene.planes]
    _write_run(tmp_path, scene, fill(t.vis_a), fill(t.vis_b), planes)
    r = ev.evaluate_run(tmp_path, scene)
    for v in "ab":
        s = r["views"][v]
        assert s["mae"] == 0 and s["mae_shadow"] == 0 and s["iou_umbra"] == 1 and s["iou_shadow"] == 1
        b = r["baseline_point_b"][v]
        assert b["mae"] > 0 and b["mae_shadow"] > 0.05 and b["iou_shadow"] < 1
    for p in scene.planes:
        e = r["planes"][p.id]
        assert e["n"] == (t.plane_id_a == scene.plane_ids.index(p.id)).sum()
        assert e["max"] < 1e-9
    table = ev.format_table(r)
    assert scene.name in table and "point light" in table


def test_evaluate_missing_files(tmp_path):
    s = load_scene(DEFAULT_SCENE)
    with pytest.raises(ValueError, match="lacks visibility_a.npy"):
        ev.evaluate_run(tmp_path, s)
    with pytest.raises(ValueError, match="does not exist"):
        ev.evaluate_run(tmp_path / "nothing", s)


def test_points_json_accepted_by_cli_reader(scene):
    """The CLI's own reader (pipeline.points_io) accepts the oracle file as is."""
    try:
        from pipeline.points_io import read_points
    except ImportError as exc:  # the CLI side is developed in parallel
        pytest.skip(f"pipeline.points_io not importable: {exc}")
    pf = read_points(scene.points_path)
    assert [p.id for p in pf.correspondences.planes] == scene.plane_ids
    assert not pf.warnings


def test_loading_api_imports_are_light():
    """pipeline.scenes / pipeline.evaluate import no torch, kornia, cv2, skimage or mitsuba."""
    import subprocess
    import sys
    code = ("import sys, pipeline.scenes, pipeline.evaluate; "
            "print(','.join(m for m in ('torch', 'kornia', 'cv2', 'skimage', 'mitsuba') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=str(Path(__file__).resolve().parents[2]))
    assert out.stdout.strip() == ""
