"""The rendered truth against an independent computation.

The generator's visibility comes from Mitsuba's ray tracer.  Here the same
quantity is recomputed without Mitsuba: each pixel is back-projected onto its
plane with K, R, t, and each of the 256 shadow segments is clipped against the
objects' polyhedral models (Cyrus-Beck) and against the other receiving planes'
rectangles (a low wall shades the floor behind it).  For box / prism / slab scenes the
models are the exact rendered shapes, so the two must agree up to rays that graze
an edge."""
from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.scenes import load_scene

EXACT_MODEL_SCENES = ["box_markers", "hard", "low_texture_floor", "low_wall", "multi_objects", "no_markers",
                      "room_corner", "slab", "textured_objects", "unequal_heights"]


def _convex(obj):
    """Outward (normals (F,3), offsets (F,)) of a convex polyhedron: n.X <= h inside."""
    V = np.asarray(obj["model"]["vertices_3d"], float)
    idx = {f"v{k}": k for k in range(len(V))}
    c = V.mean(0)
    N, h = [], []
    for f in obj["faces"]:
        P = V[[idx[i] for i in f]]
        n = np.zeros(3)
        for i in range(len(P)):  # Newell's normal
            a, b = P[i], P[(i + 1) % len(P)]
            n += np.cross(a, b)
        n /= np.linalg.norm(n)
        if n @ (P.mean(0) - c) < 0:
            n = -n
        N.append(n)
        h.append(n @ P.mean(0))
    return np.array(N), np.array(h)


def _segment_hits(P, L, N, h, eps=1e-9):
    """Does segment P -> L (arrays (..., 3)) cross the open convex polyhedron?"""
    D = L - P
    num = h[None, :] - P @ N.T          # (M, F)
    den = D @ N.T
    s_in = np.zeros(num.shape[0])
    s_out = np.ones(num.shape[0])
    outside = np.zeros(num.shape[0], bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = num / den
    for f in range(N.shape[0]):
        d, n_, rf = den[:, f], num[:, f], r[:, f]
        par = np.abs(d) < eps
        outside |= par & (n_ <= 0)
        s_out = np.where(d > eps, np.minimum(s_out, rf), s_out)
        s_in = np.where(d < -eps, np.maximum(s_in, rf), s_in)
    return ~outside & (s_in < s_out - 1e-9)


def _rectangle_hits(P, L, corners, normal, d):
    """Does segment P -> L (arrays (M, 3)) cross the convex planar polygon ``corners`` (K, 3)?"""
    hp, hl = P @ normal - d, L @ normal - d
    crosses = (hp * hl < 0) & (np.abs(hp) > 1e-9)
    with np.errstate(divide="ignore", invalid="ignore"):
        X = P + (hp / (hp - hl))[:, None] * (L - P)
    inside = crosses.copy()
    for i in range(len(corners)):
        edge = corners[(i + 1) % len(corners)] - corners[i]
        inside &= (np.cross(edge, X - corners[i]) @ normal) >= 0
    return inside


@pytest.mark.parametrize("name", EXACT_MODEL_SCENES)
def test_visibility_matches_polyhedral_clipping(name):
    s = load_scene(name)
    pj = json.loads(s.points_path.read_text())
    polys = [_convex(o) for o in pj["objects"]]
    ca, cb = s.cameras["a"].centre, s.cameras["b"].centre
    n_light = s.meta["render"]["light_samples_truth"]
    mu = (np.arange(n_light) + 0.5) / n_light
    Ls = ca[None] + mu[:, None] * (cb - ca)[None]
    rng = np.random.default_rng(1)
    for v in "ab":
        cam = s.cameras[v]
        vis, pid = s.truth.get("vis", v), s.truth.get("plane_id", v)
        ys, xs = np.nonzero(pid >= 0)
        shadow = vis[ys, xs] < 1
        pick = np.r_[rng.choice(np.nonzero(shadow)[0], min(800, shadow.sum()), replace=False),
                     rng.choice(np.nonzero(~shadow)[0], 400, replace=False)]
        ys, xs = ys[pick], xs[pick]
        d = np.c_[xs, ys, np.ones(len(xs))] @ np.linalg.inv(cam.K).T @ cam.R
        normals = np.array([p.normal for p in s.planes])[pid[ys, xs]]
        dd = np.array([p.d for p in s.planes])[pid[ys, xs]]
        t = (dd - normals @ cam.centre) / np.einsum("nk,nk->n", d, normals)
        P = cam.centre + t[:, None] * d
        blocked = np.zeros((len(P), n_light), bool)
        for j, L in enumerate(Ls):
            LL = np.broadcast_to(L, P.shape)
            for N, h in polys:
                blocked[:, j] |= _segment_hits(P, LL, N, h)
            for k, plane in enumerate(s.meta["planes"]):
                corners = np.asarray(plane["corners_3d"], float)
                if k == 0 or len(corners) < 3:  # the ground lies under everything
                    continue
                normal = np.asarray(plane["normal"], float)
                if np.cross(corners[1] - corners[0], corners[2] - corners[0]) @ normal < 0:
                    corners = corners[::-1]
                other = pid[ys, xs] != k
                blocked[other, j] |= _rectangle_hits(P[other], LL[other], corners, normal, float(plane["d"]))
            blocked[:, j] |= np.einsum("nk,nk->n", L - P, normals) <= 0
        mine = 1.0 - blocked.mean(1)
        diff = np.abs(mine - vis[ys, xs])
        # identical light-sample counts, but for the odd ray grazing an edge
        assert np.mean(diff < 0.5 / n_light) > 0.995, (v, np.sort(diff)[-10:] * n_light)
        assert diff.max() <= 2.5 / n_light, (v, diff.max() * n_light)
