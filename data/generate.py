#!/usr/bin/env python
"""Render the shadowpair scenes with Mitsuba 3 and compute their exact truth.

Usage (from the repository root)::

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so \
        python data/generate.py --all            # every scene into data/scenes/
    python data/generate.py --scene box_markers  # one scene

Conventions (see data/README.md):

* World frame: metres, Z up, ground plane z = 0.
* Cameras: OpenCV, ``x_cam = R X + t``, ``pixel ~ K x_cam``, pixel centres at
  integer coordinates.  Mitsuba's camera frame is OpenCV's rotated by 180 deg
  about the optical axis and its film puts pixel centres at ``i + 0.5``; the
  sensor built by :func:`mitsuba_sensor` accounts for both (checked at run time
  by :func:`check_sensor`).
* Truth is computed by ray casting the SAME Mitsuba scene from the integer pixel
  centres through K, R, t (not through Mitsuba's sensor).

Mitsuba is an optional dependency (``pip install .[render]``); nothing in the
shadowpair runtime imports this file.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENES_DIR = ROOT / "data" / "scenes"
ARUCO_DICT = "DICT_4X4_50"
N_LIGHT = 256  # light samples along C_A -> C_B for the truth (midpoints)

_MI = None  # the mitsuba module once a variant is set
_DR = None


# ----------------------------------------------------------------------------
# Mitsuba set-up
# ----------------------------------------------------------------------------

def _find_libllvm() -> str | None:
    cands = [os.environ.get("DRJIT_LIBLLVM_PATH", "")]
    for v in (19, 18, 17, 16):
        cands += [f"/usr/lib/x86_64-linux-gnu/libLLVM-{v}.so",
                  f"/usr/lib/x86_64-linux-gnu/libLLVM.so.{v}.1",
                  f"/usr/lib/llvm-{v}/lib/libLLVM-{v}.so",
                  f"/usr/lib/llvm-{v}/lib/libLLVM.so.{v}.1"]
    for c in cands:
        if c and Path(c).exists():
            return c
    return None


def init_mitsuba(variant: str | None = None) -> str:
    """Import mitsuba and select ``llvm_ad_rgb`` (fallback ``scalar_rgb``)."""
    global _MI, _DR
    candidates = [variant] if variant else ["scalar_rgb"]
    if variant is None:
        lib = _find_libllvm()
        if lib and "DRJIT_LIBLLVM_PATH" not in os.environ:
            os.environ["DRJIT_LIBLLVM_PATH"] = lib
        # Only try the vectorised variant with an LLVM >= 16: drjit rejects 14, and
        # LLVM 15 aborts the whole process instead of raising.
        if lib:
            candidates.insert(0, "llvm_ad_rgb")
    import drjit as dr
    import mitsuba as mi
    chosen = None
    for v in candidates:
        try:
            mi.set_variant(v)
            if v.startswith("llvm"):
                # force the JIT to actually start (it fails lazily otherwise)
                _ = np.array(dr.arange(mi.Float, 4) * 2.0)
            chosen = v
            break
        except Exception as exc:  # pragma: no cover - depends on the machine
            print(f"[generate] variant {v} unavailable: {exc}", file=sys.stderr)
    if chosen is None:
        raise RuntimeError("no usable Mitsuba variant (tried llvm_ad_rgb, scalar_rgb)")
    _MI, _DR = mi, dr
    return chosen


def is_vectorised() -> bool:
    return _MI.variant().startswith(("llvm", "cuda"))


# ----------------------------------------------------------------------------
# Cameras
# ----------------------------------------------------------------------------

def look_at(C, target, up=(0.0, 0.0, 1.0)):
    """OpenCV R, t for a camera at C looking at target (x right, y down)."""
    C = np.asarray(C, float)
    f = np.asarray(target, float) - C
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(up, float))
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    R = np.stack([r, d, f])
    t = -R @ C
    return R, t


def intrinsics(fx, cx, cy, scale=1.0):
    """K for a (possibly scaled-down) image; pixel centres at integers."""
    # scaling an image by s maps continuous edge coords e -> s e, and pixel-centre
    # coords x = e - 0.5 -> s (x + 0.5) - 0.5
    return np.array([[fx * scale, 0.0, (cx + 0.5) * scale - 0.5],
                     [0.0, fx * scale, (cy + 0.5) * scale - 0.5],
                     [0.0, 0.0, 1.0]])


def project(K, R, t, X):
    X = np.atleast_2d(np.asarray(X, float))
    xc = X @ R.T + t
    p = xc @ K.T
    return p[:, :2] / p[:, 2:3], xc[:, 2]


def mitsuba_sensor(K, R, t, width, height, spp, seed, rfilter="box"):
    """A Mitsuba ``perspective`` sensor reproducing the OpenCV camera (K, R, t)."""
    mi = _MI
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if abs(fx - fy) > 1e-9 * fx or abs(K[0, 1]) > 0:
        raise ValueError("mitsuba_sensor needs square pixels and no skew")
    fov_x = math.degrees(2.0 * math.atan(width / (2.0 * fx)))
    # OpenCV centre coords x <-> Mitsuba film coords x + 0.5.  Mitsuba's offset is a
    # fraction of the film size, with the sign opposite to the image axes (it is
    # applied in its flipped camera frame); verified by check_sensor().
    ppx = -((cx + 0.5) - width / 2.0) / width
    ppy = -((cy + 0.5) - height / 2.0) / height
    C = -R.T @ t
    cam_to_world = np.eye(4)
    # Mitsuba camera axes = OpenCV axes rotated 180 deg about z: (-x, -y, z)
    cam_to_world[:3, :3] = R.T @ np.diag([-1.0, -1.0, 1.0])
    cam_to_world[:3, 3] = C
    return mi.load_dict({
        "type": "perspective",
        "fov": fov_x,
        "fov_axis": "x",
        "principal_point_offset_x": ppx,
        "principal_point_offset_y": ppy,
        "near_clip": 0.01,
        "far_clip": 1000.0,
        "to_world": mi.ScalarTransform4f(cam_to_world.tolist()),
        "sampler": {"type": "independent", "sample_count": spp, "seed": int(seed)},
        "film": {"type": "hdrfilm", "width": int(width), "height": int(height),
                 "rfilter": {"type": rfilter}, "pixel_format": "rgb"},
    })


def check_sensor(sensor, K, R, t, width, height) -> float:
    """Max pixel error between Mitsuba's primary rays and the OpenCV projection."""
    mi = _MI
    xs = np.array([0.0, width - 1.0, 17.0, 0.5 * width, width - 3.0])
    ys = np.array([0.0, height - 1.0, 0.7 * height, 0.5 * height, 5.0])
    C = -R.T @ t
    err = 0.0
    for x, y in zip(xs, ys):
        ray = sensor.sample_ray(0.0, 0.5, mi.Point2f(float((x + 0.5) / width), float((y + 0.5) / height)),
                                mi.Point2f(0.5, 0.5))[0]
        d = np.array(ray.d, dtype=float).reshape(-1)[:3]
        o = np.array(ray.o, dtype=float).reshape(-1)[:3]
        X = o + 3.0 * d
        p, _ = project(K, R, t, X)
        err = max(err, float(np.hypot(p[0, 0] - x, p[0, 1] - y)))
        # the ray must start on the line through the camera centre
        err = max(err, float(np.linalg.norm(np.cross(o - C, d))) * K[0, 0])
    return err


# ----------------------------------------------------------------------------
# Textures
# ----------------------------------------------------------------------------

def _smooth_noise(rng, shape, cell):
    """Low-frequency value noise in [0,1] (bicubic upsampled random grid)."""
    import cv2
    gh, gw = max(2, shape[0] // cell + 2), max(2, shape[1] // cell + 2)
    g = rng.random((gh, gw)).astype(np.float32)
    up = cv2.resize(g, (gw * cell, gh * cell), interpolation=cv2.INTER_CUBIC)
    return np.clip(up[: shape[0], : shape[1]], 0, 1)


def photo_texture(kind: str, shape, rng) -> np.ndarray:
    """A large, non-repeating-looking linear-RGB texture from a real photo.

    Tiles of a scikit-image photo (gravel, grass, brick), randomly rotated and
    flipped, are blended with overlapping windows (variance-preserving), then
    colourised with low-frequency colour variation.  Values are reflectances.
    """
    import skimage.data as sd
    src = {"gravel": sd.gravel, "grass": sd.grass, "brick": sd.brick}[kind]().astype(np.float32) / 255.0
    src = (src - src.mean()) / (src.std() + 1e-6)
    variants = []
    for k in range(4):
        r = np.rot90(src, k)
        variants += [r, r[:, ::-1]]
    if kind == "brick":  # brick rows must stay horizontal: no 90 deg rotations
        variants = [src, src[:, ::-1], src[::-1, :], src[::-1, ::-1]]
    H, W = shape
    T = src.shape[0]
    step = T * 3 // 4
    win1 = np.sin(np.linspace(0, np.pi, T, dtype=np.float32)) ** 2 + 1e-3
    win = np.outer(win1, win1)
    acc = np.zeros((H + step + T, W + step + T), np.float32)
    acc_w2 = np.zeros_like(acc)
    for y0 in range(-step, H, step):
        for x0 in range(-step, W, step):
            tile = variants[rng.integers(len(variants))]
            if kind == "brick":
                tile = np.roll(tile, int(rng.integers(T)), axis=1)
            ys, xs = y0 + step, x0 + step
            acc[ys:ys + T, xs:xs + T] += win * tile
            acc_w2[ys:ys + T, xs:xs + T] += win * win
    lum = acc / np.sqrt(acc_w2 + 1e-8)
    lum = lum[step:step + H, step:step + W]
    lo = _smooth_noise(rng, shape, 256)
    lo2 = _smooth_noise(rng, shape, 64)
    if kind == "gravel":
        base = np.array([0.36, 0.32, 0.27], np.float32)
        contrast = 0.30
        tint = np.stack([1.0 + 0.15 * (lo - 0.5), 1.0 + 0.05 * (lo2 - 0.5), 1.0 - 0.15 * (lo - 0.5)], -1)
    elif kind == "grass":
        base = np.array([0.13, 0.22, 0.07], np.float32)
        contrast = 0.40
        tint = np.stack([1.0 + 0.6 * (lo - 0.5), 1.0 + 0.2 * (lo2 - 0.5), 1.0 + 0.2 * (lo - 0.5)], -1)
    else:  # brick
        base = np.array([0.40, 0.19, 0.13], np.float32)
        contrast = 0.35
        tint = np.stack([1.0 + 0.2 * (lo2 - 0.5), 1.0 + 0.2 * (lo - 0.5), 1.0 + 0.1 * (lo - 0.5)], -1)
    shade = np.clip(1.0 + contrast * lum, 0.15, 2.2)
    tex = base[None, None, :] * tint * shade[..., None] * (0.85 + 0.3 * lo[..., None])
    return np.clip(tex, 0.01, 0.95).astype(np.float32)


def far_texture(near: np.ndarray, lu: float, lv: float, rng, tpm: float = 25.0, lo_base: float = 0.85,
                lo_amp: float = 0.3, fine_amp: float = 0.06) -> np.ndarray:
    """Coarse texture for a plane's far extension: the detailed texture's mean
    colour with low-frequency and per-texel variation (what gravel / grass averages
    to over a distant pixel's footprint)."""
    nu, nv = int(round(lu * tpm)), int(round(lv * tpm))
    mean = near.reshape(-1, 3).mean(0)
    lo = _smooth_noise(rng, (nv, nu), 40)
    fine = 1.0 + fine_amp * rng.standard_normal((nv, nu)).astype(np.float32)
    return np.clip(mean[None, None, :] * ((lo_base + lo_amp * lo) * fine)[..., None], 0.01,
                   0.95).astype(np.float32)


# far-extension variation per procedural floor (the photo floors use the defaults)
# (lo_base, lo_amp, fine_amp)
FAR_AMPLITUDES = {"plain": (0.98, 0.04, 0.01), "tiles": (0.925, 0.15, 0.05), "concrete": (0.9, 0.2, 0.05),
                  "planks": (0.9, 0.2, 0.06)}


def sky_envmap(rng, w=512, h=256) -> np.ndarray:
    """Procedural overcast sky (CIE-overcast-like gradient, soft bright lobe,
    dim brownish below the horizon), linear RGB, equirectangular, row 0 = zenith."""
    v = (np.arange(h) + 0.5) / h
    u = (np.arange(w) + 0.5) / w
    theta = v * np.pi  # from zenith
    phi = u * 2 * np.pi
    TH, PH = np.meshgrid(theta, phi, indexing="ij")
    EL = np.pi / 2 - TH
    sky = (1.0 + 2.0 * np.sin(np.clip(EL, 0, None))) / 3.0
    # a broad brighter region where the (hidden) sun is, no hard shadows
    sun_phi, sun_el = rng.uniform(0, 2 * np.pi), rng.uniform(0.5, 1.0)
    sdir = np.array([np.cos(sun_el) * np.cos(sun_phi), np.cos(sun_el) * np.sin(sun_phi), np.sin(sun_el)])
    dirs = np.stack([np.cos(EL) * np.cos(PH), np.cos(EL) * np.sin(PH), np.sin(EL)], -1)
    cosang = dirs @ sdir
    lobe = 0.9 * np.exp((cosang - 1.0) / 0.12)
    rgb = np.stack([0.92 * sky, 0.97 * sky, 1.08 * sky], -1) + lobe[..., None] * np.array([1.0, 0.97, 0.9])
    below = EL < 0
    rgb[below] = np.array([0.20, 0.18, 0.15])
    return (1.35 * rgb).astype(np.float32)


# ----------------------------------------------------------------------------
# Procedural textures for the textured scenes (floors and objects)
# ----------------------------------------------------------------------------
# All values are linear-RGB reflectances.  Object textures are images seen upright
# from outside the face (row 0 = the face's top edge, column 0 = its left edge).

OBJ_TPM = 400.0  # texels per metre on textured objects
_PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "hubble_deep_field", "immunohistochemistry")
_PHOTO_CACHE: dict = {}


def _srgb_to_linear(x):
    x = np.asarray(x, np.float32)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def _hsv(h, s, v):
    import colorsys
    return _srgb_to_linear(np.array(colorsys.hsv_to_rgb(h % 1.0, s, v), np.float32))


def _noise(rng, shape, cell_y, cell_x=None):
    """Value noise in [0,1]; anisotropic when cell_x != cell_y (streaks along the larger cell)."""
    import cv2
    cell_x = cell_y if cell_x is None else cell_x
    cy, cx = max(1, int(round(cell_y))), max(1, int(round(cell_x)))
    gh, gw = shape[0] // cy + 3, shape[1] // cx + 3
    g = rng.random((gh, gw)).astype(np.float32)
    up = cv2.resize(g, (gw * cx, gh * cy), interpolation=cv2.INTER_CUBIC)
    return np.clip(up[: shape[0], : shape[1]], 0, 1)


def _fbm(rng, shape, cells, amps, aniso=1.0):
    """Sum of value-noise octaves a_k (noise_k - 0.5); aniso > 1 stretches along x."""
    out = np.zeros(shape, np.float32)
    for c, a in zip(cells, amps):
        out += a * (_noise(rng, shape, c, c * aniso) - 0.5)
    return out


def _grain(rng, shape, amp):
    """Per-texel noise of standard deviation `amp`, slightly correlated (print / paper grain)."""
    import cv2
    g = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), 0.7)
    return amp * g / (g.std() + 1e-6)


def floor_texture(kind: str, shape, rng, tpm: float) -> np.ndarray:
    """Procedural floors: 'plain' (nearly uniform), 'tiles', 'concrete', 'planks'."""
    H, W = shape
    if kind == "plain":
        base = np.array([0.50, 0.48, 0.45], np.float32)
        shade = (1.0 + 0.05 * (_noise(rng, shape, 2.5 * tpm) - 0.5) + 0.02 * (_noise(rng, shape, 0.15 * tpm) - 0.5)
                 + _grain(rng, shape, 0.012))
        return np.clip(base * shade[..., None], 0.01, 0.95).astype(np.float32)
    if kind == "tiles":
        t, g = int(round(0.30 * tpm)), max(2, int(round(0.008 * tpm)))
        ty, tx = (np.arange(H) + t // 3) // t, (np.arange(W) + t // 5) // t
        ny, nx = ty.max() + 1, tx.max() + 1
        base = np.array([0.58, 0.50, 0.40], np.float32)
        per = base * (1.0 + 0.10 * rng.standard_normal((ny, nx, 1))) * (1.0 + 0.05 * rng.standard_normal((ny, nx, 3)))
        img = per.astype(np.float32)[ty[:, None], tx[None, :]]
        warp = _fbm(rng, shape, [0.25 * tpm, 0.08 * tpm, 0.02 * tpm], [6.0, 2.5, 0.8])
        xs = np.arange(W, dtype=np.float32)[None, :] * (2 * np.pi / (0.35 * tpm))
        ys = np.arange(H, dtype=np.float32)[:, None] * (2 * np.pi / (0.9 * tpm))
        veins = np.exp(-(np.sin(xs + 0.6 * ys + warp) / 0.12) ** 2)
        shade = (1.0 + 0.18 * _fbm(rng, shape, [0.1 * tpm, 0.03 * tpm, 0.008 * tpm], [1.0, 0.8, 0.6])
                 - 0.35 * veins + _grain(rng, shape, 0.03))
        img *= shade[..., None]
        grout = ((np.arange(H) + t // 3) % t < g)[:, None] | ((np.arange(W) + t // 5) % t < g)[None, :]
        gcol = np.array([0.22, 0.21, 0.20], np.float32)
        jitter = (1.0 + 0.08 * rng.standard_normal(int(grout.sum()))).astype(np.float32)
        img[grout] = gcol * jitter[:, None]
        return np.clip(img, 0.01, 0.95).astype(np.float32)
    if kind == "concrete":
        import cv2
        base = np.array([0.36, 0.35, 0.33], np.float32)
        shade = 1.0 + _fbm(rng, shape, [1.5 * tpm, 0.4 * tpm, 0.1 * tpm, 0.03 * tpm, 0.01 * tpm],
                           [0.45, 0.33, 0.27, 0.24, 0.2]) + _grain(rng, shape, 0.06)
        pores = (rng.random(shape) < 0.004).astype(np.uint8)
        pores = cv2.dilate(pores, np.ones((2, 2), np.uint8)) > 0
        shade[pores] *= 0.45
        light = rng.random(shape) < 0.002
        shade[light] *= 1.5
        tint = np.stack([1.0 + 0.04 * (_noise(rng, shape, 0.8 * tpm) - 0.5)] * 2
                        + [1.0 - 0.04 * (_noise(rng, shape, 0.8 * tpm) - 0.5)], -1)
        return np.clip(base * tint * shade[..., None], 0.01, 0.95).astype(np.float32)
    if kind == "planks":
        wpl, lpl = int(round(0.15 * tpm)), int(round(1.2 * tpm))
        row = np.arange(H) // wpl
        nrow = row.max() + 1
        offs = rng.integers(0, lpl, nrow)
        col = (np.arange(W)[None, :] + offs[row][:, None]) // lpl          # (H, W) plank index along the row
        pid = (row[:, None] * 1000 + col) % 9973
        phase = rng.random(9973).astype(np.float32) * 50.0
        tone = (1.0 + 0.15 * rng.standard_normal(9973)).astype(np.float32)
        yl = (np.arange(H) % wpl).astype(np.float32)[:, None]
        warp = _fbm(rng, shape, [0.3 * tpm, 0.08 * tpm], [8.0, 2.0], aniso=6.0)
        rings = 0.5 + 0.5 * np.sin(yl * (2 * np.pi / (0.012 * tpm)) * (1.0 + 0.3 * np.sin(phase[pid])) + phase[pid] + warp)
        streak = _fbm(rng, shape, [0.01 * tpm, 0.003 * tpm], [1.0, 0.8], aniso=12.0)
        light, dark = np.array([0.46, 0.29, 0.15], np.float32), np.array([0.26, 0.14, 0.06], np.float32)
        m = np.clip(0.55 * rings ** 3 + 0.8 * streak + 0.2, 0, 1)[..., None]
        img = (light + m * (dark - light)) * tone[pid][..., None]
        gap = ((np.arange(H) % wpl) == 0)[:, None] | ((np.arange(W)[None, :] + offs[row][:, None]) % lpl == 0)
        img[gap] *= 0.3
        img *= (1.0 + _grain(rng, shape, 0.03))[..., None]
        return np.clip(img, 0.01, 0.95).astype(np.float32)
    raise ValueError(kind)


def _photo(name: str) -> np.ndarray:
    if name not in _PHOTO_CACHE:
        import skimage.data as sd
        im = getattr(sd, name)()
        if im.ndim == 2:
            im = np.repeat(im[..., None], 3, -1)
        _PHOTO_CACHE[name] = _srgb_to_linear(im[..., :3].astype(np.float32) / 255.0)
    return _PHOTO_CACHE[name]


def _photo_crop(rng, w, h):
    import cv2
    src = _photo(_PHOTOS[rng.integers(len(_PHOTOS))])
    sh, sw = src.shape[:2]
    scale = min(sw / w, sh / h) * rng.uniform(0.55, 1.0)
    cw, ch = max(2, int(w * scale)), max(2, int(h * scale))
    x0, y0 = int(rng.integers(0, sw - cw + 1)), int(rng.integers(0, sh - ch + 1))
    crop = src[y0:y0 + ch, x0:x0 + cw]
    return cv2.resize(crop, (w, h), interpolation=cv2.INTER_AREA if scale > 1 else cv2.INTER_CUBIC)


def _text(img, rng, x, y, height_px, colour, n_chars=None, bold=False):
    """Random capital words at (x, y) (baseline-left), letter height ~height_px texels."""
    import cv2
    letters = "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"
    n = int(n_chars or rng.integers(4, 14))
    words, k = [], 0
    while k < n:
        L = int(rng.integers(2, 8))
        words.append("".join(letters[i] for i in rng.integers(0, len(letters), L)))
        k += L + 1
    scale = max(0.2, height_px / 22.0)
    th = max(1, int(round(scale * (2.2 if bold else 1.2))))
    font = cv2.FONT_HERSHEY_DUPLEX if bold else cv2.FONT_HERSHEY_SIMPLEX
    _blend_mask(img, lambda m: cv2.putText(m, " ".join(words), (int(x), int(y)), font, scale, 255, th, cv2.LINE_AA),
                colour)


def _blend_mask(img, draw, colour):
    """Draw with `draw` (an OpenCV call on a uint8 mask: putText needs 8-bit images) and
    blend `colour` into the float image through that anti-aliased mask."""
    m = np.zeros(img.shape[:2], np.uint8)
    draw(m)
    a = (m.astype(np.float32) / 255.0)[..., None]
    img *= 1.0 - a
    img += a * np.asarray(colour, np.float32)


def _stripes(h, w, period, angle_deg, colours, phase=0.0):
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    a = math.radians(angle_deg)
    coord = (xs * math.cos(a) + ys * math.sin(a) + phase) / period
    k = np.floor(coord).astype(np.int64) % len(colours)
    return np.asarray(colours, np.float32)[k]


def _bricks(rng, h, w, tpm):
    bw, bh, mo = int(round(0.12 * tpm)), int(round(0.045 * tpm)), max(2, int(round(0.008 * tpm)))
    ys, xs = np.mgrid[0:h, 0:w]
    r = ys // (bh + mo)
    c = (xs + (r % 2) * (bw + mo) // 2) // (bw + mo)
    pid = (r * 131 + c) % 4093
    tone = (np.array([0.42, 0.16, 0.09], np.float32) * (1.0 + 0.14 * rng.standard_normal((4093, 1)))
            * (1.0 + 0.06 * rng.standard_normal((4093, 3)))).astype(np.float32)
    img = tone[pid] * (1.0 + 0.18 * _fbm(rng, (h, w), [0.02 * tpm, 0.006 * tpm], [1.0, 1.0])
                       + _grain(rng, (h, w), 0.05))[..., None]
    mortar = (ys % (bh + mo) < mo) | ((xs + (r % 2) * (bw + mo) // 2) % (bw + mo) < mo)
    jitter = (1.0 + 0.08 * rng.standard_normal(int(mortar.sum()))).astype(np.float32)
    img[mortar] = np.array([0.40, 0.38, 0.34], np.float32) * jitter[:, None]
    return img


def _wood(rng, h, w, tpm, tone=1.0):
    warp = _fbm(rng, (h, w), [0.2 * tpm, 0.05 * tpm], [6.0, 1.5], aniso=5.0)
    ys = np.arange(h, dtype=np.float32)[:, None]
    rings = 0.5 + 0.5 * np.sin(ys * (2 * np.pi / (0.014 * tpm)) + rng.uniform(0, 50) + warp)
    streak = _fbm(rng, (h, w), [0.01 * tpm, 0.003 * tpm], [1.0, 0.8], aniso=10.0)
    light, dark = np.array([0.52, 0.33, 0.17], np.float32), np.array([0.27, 0.15, 0.065], np.float32)
    m = np.clip(0.6 * rings ** 3 + 0.9 * streak + 0.2, 0, 1)[..., None]
    return (light + m * (dark - light)) * tone * (1.0 + _grain(rng, (h, w), 0.03))[..., None]


def object_texture(style: str, w: int, h: int, rng, face: str = "side", tpm: float = OBJ_TPM) -> np.ndarray:
    """One face's texture (h, w, 3), upright.  Styles: printed, wood, cardboard, bricks,
    stripes, label (a can's wrap-around label), ball (an equirectangular sphere map)."""
    w, h = max(4, int(w)), max(4, int(h))
    m = min(w, h)
    if style == "printed":
        hue = rng.random()
        img = np.ones((h, w, 3), np.float32) * _hsv(hue, rng.uniform(0.55, 0.9), rng.uniform(0.6, 0.9))
        # a band of a second colour with a pattern
        bh = max(2, int(h * rng.uniform(0.12, 0.2)))
        y0 = int(rng.integers(0, max(1, h - bh)))
        img[y0:y0 + bh] = _stripes(bh, w, max(3, m / 10), rng.choice([30, 45, 60, 120]),
                                   [_hsv(hue + 0.5, 0.8, 0.9), _hsv(hue + 0.15, 0.3, 0.95)])
        # a photo panel
        pw, ph = max(2, int(w * rng.uniform(0.45, 0.7))), max(2, int(h * rng.uniform(0.35, 0.55)))
        px, py = int(rng.integers(0, max(1, w - pw))), int(rng.integers(0, max(1, h - ph)))
        img[py:py + ph, px:px + pw] = 0.03 + 0.85 * _photo_crop(rng, pw, ph)
        # a title and lines of small print
        dark = rng.random() < 0.5
        ink = (0.02, 0.02, 0.025) if dark else (0.85, 0.85, 0.82)
        _text(img, rng, 0.05 * w, 0.05 * h + 0.12 * m, 0.12 * m, ink, n_chars=int(rng.integers(4, 9)), bold=True)
        n_lines = int(rng.integers(3, 7))
        for i in range(n_lines):
            _text(img, rng, 0.05 * w, h * (0.6 + 0.35 * i / n_lines) + 0.04 * m, max(5, 0.04 * m), ink)
        img *= (1.0 + _grain(rng, (h, w), 0.02))[..., None]
    elif style == "wood":
        img = _wood(rng, h, w, tpm)
    elif style == "cardboard":
        kraft = np.array([0.48, 0.31, 0.16], np.float32)
        shade = 1.0 + 0.25 * _fbm(rng, (h, w), [0.1 * tpm, 0.02 * tpm], [1.0, 0.6]) + _grain(rng, (h, w), 0.05) \
            + 0.15 * _fbm(rng, (h, w), [0.004 * tpm], [1.0], aniso=6.0)
        img = kraft * shade[..., None]
        if face == "top":  # packing tape across the top
            tw = max(2, int(0.05 * tpm))
            y0 = h // 2 - tw // 2
            img[y0:y0 + tw] = img[y0:y0 + tw] * 0.6 + np.array([0.55, 0.45, 0.30], np.float32) * 0.5
        ink = (0.03, 0.025, 0.02)
        _text(img, rng, 0.08 * w, 0.1 * h + 0.15 * m, 0.15 * m, ink, n_chars=int(rng.integers(5, 10)), bold=True)
        for i in range(int(rng.integers(1, 4))):
            _text(img, rng, 0.08 * w, 0.55 * h + i * 0.1 * m + 0.06 * m, max(5, 0.06 * m), ink)
    elif style == "bricks":
        img = _bricks(rng, h, w, tpm)
    elif style == "stripes":
        cols = [_hsv(rng.random(), 0.75, 0.85), _hsv(rng.random(), 0.2, 0.95), _hsv(rng.random(), 0.8, 0.5)]
        img = _stripes(h, w, 0.02 * tpm, 45.0, cols[: int(rng.integers(2, 4))], phase=rng.uniform(0, 100))
        img = img * (1.0 + _grain(rng, (h, w), 0.03) + 0.1 * _fbm(rng, (h, w), [0.05 * tpm], [1.0]))[..., None]
    elif style == "label":
        hue = rng.random()
        img = np.ones((h, w, 3), np.float32) * _hsv(hue, 0.7, 0.8)
        bh = max(2, int(0.12 * h))
        img[:bh] = _hsv(hue + 0.5, 0.6, 0.9)
        img[h - bh:] = _stripes(bh, w, max(3, 0.02 * tpm), 60.0, [_hsv(hue + 0.3, 0.8, 0.7), _hsv(hue, 0.1, 0.95)])
        # photo panels around the can
        ph = max(2, int(0.45 * h))
        x = 0
        while x < w - 8:
            pw = min(w - x, max(8, int(rng.uniform(0.6, 1.2) * ph)))
            if pw < 8:
                break
            img[int(0.3 * h):int(0.3 * h) + ph, x:x + pw - 4] = 0.03 + 0.85 * _photo_crop(rng, pw - 4, ph)
            x += pw + 6
        ink = (0.9, 0.9, 0.88)
        _text(img, rng, 0.02 * w, 0.12 * h + 0.12 * h, 0.1 * h, ink, n_chars=int(w / (0.08 * h)), bold=True)
        _text(img, rng, 0.02 * w, 0.82 * h, max(5, 0.04 * h), (0.02, 0.02, 0.02), n_chars=int(w / (0.03 * h)))
        img *= (1.0 + _grain(rng, (h, w), 0.02))[..., None]
    elif style == "ball":
        n_gores = 8
        cols = [_hsv(k / n_gores + rng.uniform(-0.03, 0.03), 0.8, 0.85) if k % 2 == 0 else _hsv(0, 0, 0.9)
                for k in range(n_gores)]
        xs = np.arange(w)
        img = np.asarray(cols, np.float32)[(xs * n_gores // w) % n_gores][None, :, :].repeat(h, 0)
        # polka dots and marbling for texture at every scale
        import cv2
        for _ in range(int(w * h / 400)):
            cx_, cy_ = int(rng.integers(0, w)), int(rng.integers(int(0.08 * h), int(0.92 * h)))
            r_ = int(rng.integers(2, max(3, int(0.03 * h))))
            col = _hsv(rng.random(), 0.9, rng.uniform(0.2, 0.9))
            _blend_mask(img, lambda m, c=(cx_, cy_), r=r_: cv2.circle(m, c, r, 255, -1, cv2.LINE_AA), col)
        for i in range(3):
            _text(img, rng, rng.uniform(0, 0.4) * w, (0.35 + 0.15 * i) * h, 0.07 * h, (0.03, 0.03, 0.03), bold=i == 0)
        img = img * (1.0 + 0.25 * _fbm(rng, (h, w), [0.05 * tpm, 0.015 * tpm], [1.0, 0.7])
                     + _grain(rng, (h, w), 0.03))[..., None]
    elif style == "cap":
        img = np.ones((h, w, 3), np.float32) * np.array([0.55, 0.55, 0.58], np.float32)
        img = img * (1.0 + 0.2 * _fbm(rng, (h, w), [4, 2], [1.0, 0.6]) + _grain(rng, (h, w), 0.04))[..., None]
    else:
        raise ValueError(style)
    return np.clip(img, 0.01, 0.95).astype(np.float32)


def box_faces_uv(o: Obj, tpm: float = OBJ_TPM):
    """Face sizes in texels of a box's six faces, in object_model's face order
    (bottom, top, 4 sides): list of (name, w, h)."""
    sx, sy, sz = o.size
    dims = [("bottom", sy, sx), ("top", sx, sy), ("side0", sx, sz), ("side1", sy, sz), ("side2", sx, sz),
            ("side3", sy, sz)]
    return [(nm, max(4, int(round(a * tpm))), max(4, int(round(b * tpm)))) for nm, a, b in dims]


def object_textures(o: Obj, j: int, seed: int) -> dict:
    """Textures of a textured object (own generator, so the scene's other random
    streams are unchanged): {'obj:j': ...} (+ 'objcap:j' for a cylinder).  A box
    gets an atlas (faces stacked vertically, 2-texel replicated borders) and the
    per-face texel rectangles (c0, r0, w, h)."""
    import cv2
    rng = np.random.default_rng([int(seed), 9001, int(j)])
    out = {}
    if o.kind == "box":
        faces = box_faces_uv(o)
        pad = 2
        AW = max(w for _, w, _ in faces) + 2 * pad
        AH = sum(h + 2 * pad for _, _, h in faces)
        atlas = np.zeros((AH, AW, 3), np.float32)
        rects, r0 = [], 0
        for nm, w, h in faces:
            img = object_texture(o.texture, w, h, rng, face=nm)
            img = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
            atlas[r0:r0 + h + 2 * pad, : w + 2 * pad] = img
            rects.append((pad, r0 + pad, w, h))
            r0 += h + 2 * pad
        out[f"obj:{j}"] = (atlas, rects)
    elif o.kind == "cylinder":
        r, hgt = o.size
        w, h = int(round(2 * np.pi * r * OBJ_TPM)), int(round(hgt * OBJ_TPM))
        # Mitsuba's cylinder has v = 0 at p0 (the bottom): store the label flipped
        out[f"obj:{j}"] = np.ascontiguousarray(object_texture(o.texture, w, h, rng)[::-1])
        out[f"objcap:{j}"] = object_texture("cap", 64, 64, rng)
    elif o.kind == "sphere":
        (r,) = o.size
        w, h = int(round(2 * np.pi * r * OBJ_TPM)), int(round(np.pi * r * OBJ_TPM))
        out[f"obj:{j}"] = object_texture(o.texture, w, h, rng)  # v = theta / pi: row 0 at the top pole
    else:
        raise ValueError(f"textures are implemented for box, cylinder and sphere, not {o.kind}")
    return out


# ----------------------------------------------------------------------------
# Scene specification
# ----------------------------------------------------------------------------

@dataclass
class Plane:
    id: str
    origin: tuple  # corner of the rectangle (s = 0, t = 0)
    u: tuple       # unit vector along s (texture columns)
    v: tuple       # unit vector along t (texture rows); normal = u x v
    lu: float
    lv: float
    texture: str = "gravel"
    tpm: float = 400.0  # texels per metre
    markers: list = field(default_factory=list)  # (aruco id, s_centre, t_centre, size)
    far: float = 0.0    # > 0: a coarse "far" extension of this plane, `far` metres on each side

    def extent_corners(self):
        """Corners of the whole visible extent (with the far extension)."""
        f = self.far
        return self.point(np.array([-f, self.lu + f, self.lu + f, -f]), np.array([-f, -f, self.lv + f, self.lv + f]))

    @property
    def normal(self):
        n = np.cross(self.u, self.v)
        return n / np.linalg.norm(n)

    @property
    def d(self):
        return float(self.normal @ np.asarray(self.origin, float))

    def point(self, s, t):
        s, t = np.asarray(s, float), np.asarray(t, float)
        return (np.asarray(self.origin, float) + s[..., None] * np.asarray(self.u, float)
                + t[..., None] * np.asarray(self.v, float))

    def corners(self):
        return self.point(np.array([0, self.lu, self.lu, 0.0]), np.array([0, 0, self.lv, self.lv]))


@dataclass
class Obj:
    id: str
    kind: str       # box | prism | cylinder | sphere | slab
    plane: str      # support plane id
    centre: tuple   # (x, y, z of the base)
    size: tuple     # box/slab: (sx, sy, sz); prism: (radius, height, n); cylinder: (r, h); sphere: (r,)
    yaw: float = 0.0
    colour: tuple = (0.5, 0.5, 0.5)
    material: str = "plastic"
    texture: str | None = None  # None: plain `colour`; else a style of object_texture()


@dataclass
class Spec:
    name: str
    seed: int
    cam_a: tuple
    cam_b: tuple
    target: tuple
    planes: list
    objects: list
    fx: float = 600.0
    cx: float = 322.0
    cy: float = 236.0
    width: int = 640
    height: int = 480
    spp: int = 128
    degrade: dict | None = None
    target_b: tuple | None = None


def _rotz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def object_model(o: Obj):
    """Polyhedral model: (vertices (N,3), faces [list of idx], base idx)."""
    c = np.asarray(o.centre, float)
    Rz = _rotz(math.radians(o.yaw))
    if o.kind in ("box", "slab"):
        sx, sy, sz = o.size
        xy = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * [sx / 2, sy / 2]
        bot = np.c_[xy, np.zeros(4)]
        top = np.c_[xy, np.full(4, sz)]
        V = np.vstack([bot, top]) @ Rz.T + c
        faces = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
        return V, faces, [0, 1, 2, 3]
    if o.kind in ("prism", "cylinder"):
        if o.kind == "prism":
            r, h, n = o.size
        else:
            (r, h), n = o.size, 32
        n = int(n)
        a = 2 * np.pi * np.arange(n) / n
        ring = np.c_[r * np.cos(a), r * np.sin(a)]
        V = np.vstack([np.c_[ring, np.zeros(n)], np.c_[ring, np.full(n, h)]]) @ Rz.T + c
        faces = [list(range(n - 1, -1, -1)), list(range(n, 2 * n))]
        faces += [[i, (i + 1) % n, n + (i + 1) % n, n + i] for i in range(n)]
        return V, faces, list(range(n))
    if o.kind == "sphere":
        (r,) = o.size
        nlon, nlat = 16, 10
        V = [[0, 0, -r]]
        for i in range(1, nlat):
            ph = -np.pi / 2 + np.pi * i / nlat
            for j in range(nlon):
                th = 2 * np.pi * j / nlon
                V.append([r * np.cos(ph) * np.cos(th), r * np.cos(ph) * np.sin(th), r * np.sin(ph)])
        V.append([0, 0, r])
        V = np.asarray(V) + c + [0, 0, r]
        ring = lambda i, j: 1 + (i - 1) * nlon + (j % nlon)
        faces = [[0, ring(1, j + 1), ring(1, j)] for j in range(nlon)]
        for i in range(1, nlat - 1):
            faces += [[ring(i, j), ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)] for j in range(nlon)]
        top = len(V) - 1
        faces += [[top, ring(nlat - 1, j), ring(nlat - 1, j + 1)] for j in range(nlon)]
        return V, faces, [0]
    raise ValueError(o.kind)


# ----------------------------------------------------------------------------
# The scenes
# ----------------------------------------------------------------------------

def _ground(texture="gravel", markers=(), x0=-6.0, y0=-6.0, lx=12.0, ly=12.0, z=0.0, pid="ground", tpm=400.0,
            far=24.0):
    return Plane(pid, (x0, y0, z), (1, 0, 0), (0, 1, 0), lx, ly, texture, tpm, list(markers), far)


def _m(aid, x, y, size, plane_origin=(-6.0, -6.0)):
    """Marker given by its world (x, y) centre on a ground-like plane."""
    return (aid, x - plane_origin[0], y - plane_origin[1], size)


SPECS: dict[str, Spec] = {}


def _reg(spec: Spec):
    SPECS[spec.name] = spec
    return spec


_reg(Spec(
    "box_markers", 101, cam_a=(-0.65, -2.45, 1.95), cam_b=(0.6, -2.5, 2.0), target=(0.0, 0.15, 0.25),
    planes=[_ground("gravel", [_m(0, -0.85, -0.75, 0.2), _m(1, 0.8, -0.8, 0.2), _m(2, -0.95, 0.55, 0.2),
                               _m(3, 0.95, 0.5, 0.2), _m(4, 0.05, -1.1, 0.2)])],
    objects=[Obj("box", "box", "ground", (0.0, 0.15, 0.0), (0.55, 0.45, 0.75), 18.0, (0.55, 0.12, 0.08))],
))

_reg(Spec(
    "multi_objects", 202, cam_a=(-0.7, -2.7, 2.2), cam_b=(0.5, -2.8, 2.1), target=(0.0, 0.2, 0.15),
    planes=[_ground("gravel", [_m(5, -1.15, -0.8, 0.2), _m(6, 1.1, -0.85, 0.2), _m(7, -1.2, 0.9, 0.2),
                               _m(8, 1.25, 0.85, 0.2), _m(9, 0.0, -1.35, 0.2)])],
    objects=[Obj("box_big", "box", "ground", (-0.45, 0.2, 0.0), (0.45, 0.35, 0.5), -12.0, (0.12, 0.25, 0.55)),
             Obj("box_tall", "box", "ground", (0.45, 0.45, 0.0), (0.22, 0.22, 0.75), 30.0, (0.6, 0.55, 0.12)),
             Obj("tri_prism", "prism", "ground", (0.35, -0.3, 0.0), (0.17, 0.3, 3), 10.0, (0.15, 0.45, 0.15)),
             Obj("hex_prism", "prism", "ground", (-0.2, -0.45, 0.0), (0.12, 0.22, 6), 0.0, (0.6, 0.6, 0.6))],
))

_reg(Spec(
    "no_markers", 303, cam_a=(-0.6, -2.4, 1.9), cam_b=(0.5, -2.5, 1.95), target=(0.0, 0.1, 0.2),
    planes=[_ground("grass")],
    objects=[Obj("box", "box", "ground", (-0.15, 0.15, 0.0), (0.45, 0.45, 0.45), 35.0, (0.5, 0.42, 0.3)),
             Obj("prism", "prism", "ground", (0.45, -0.1, 0.0), (0.15, 0.55, 5), 0.0, (0.45, 0.1, 0.35))],
))

_reg(Spec(
    "room_corner", 404, cam_a=(0.75, -2.3, 1.8), cam_b=(1.95, -1.45, 1.85), target=(-0.5, 0.5, 0.5),
    planes=[
        Plane("ground", (-1.2, -4.8, 0.0), (1, 0, 0), (0, 1, 0), 6.0, 6.0, "gravel", 400.0,
              [(10, 0.7, 4.2, 0.2), (11, 2.0, 4.9, 0.2), (12, 1.8, 3.2, 0.2), (13, 0.35, 3.0, 0.2)]),
        Plane("wall_left", (-1.2, -4.8, 0.0), (0, 1, 0), (0, 0, 1), 6.0, 2.5, "brick", 400.0,
              [(14, 4.6, 1.35, 0.2), (15, 3.6, 1.0, 0.2), (16, 5.3, 0.75, 0.2)]),
        Plane("wall_back", (-1.2, 1.2, 0.0), (1, 0, 0), (0, 0, 1), 6.0, 2.5, "brick", 400.0,
              [(17, 0.45, 1.35, 0.2), (18, 1.5, 1.05, 0.2), (19, 2.4, 0.7, 0.2)]),
    ],
    objects=[Obj("box", "box", "ground", (-0.45, 0.45, 0.0), (0.5, 0.45, 0.85), 8.0, (0.2, 0.3, 0.5))],
))

_reg(Spec(
    "slab", 505, cam_a=(-0.5, -2.6, 2.1), cam_b=(0.55, -2.6, 2.1), target=(0.05, 0.25, 0.25),
    planes=[
        _ground("gravel", [_m(20, -1.2, -0.7, 0.2), _m(21, 1.2, -0.75, 0.2), _m(22, -1.3, 0.9, 0.2),
                           _m(23, 1.35, 0.9, 0.2), _m(24, 0.0, -1.3, 0.2)]),
        Plane("slab", (-0.6, -0.15, 0.2), (1, 0, 0), (0, 1, 0), 1.2, 0.9, "brick", 400.0,
              [(25, 0.2, 0.18, 0.16), (26, 1.0, 0.18, 0.16), (27, 0.2, 0.72, 0.16)]),
    ],
    objects=[Obj("slab", "slab", "ground", (0.0, 0.3, 0.0), (1.2, 0.9, 0.2), 0.0, (0.5, 0.48, 0.45), "diffuse"),
             Obj("box", "box", "slab", (0.25, 0.4, 0.2), (0.3, 0.3, 0.4), 15.0, (0.55, 0.35, 0.1))],
))

_reg(Spec(
    "unequal_heights", 606, cam_a=(-0.45, -2.6, 2.5), cam_b=(0.55, -2.3, 1.5), target=(0.0, 0.1, 0.2),
    planes=[_ground("gravel", [_m(30, -0.9, -0.75, 0.2), _m(31, 0.85, -0.8, 0.2), _m(32, -1.0, 0.55, 0.2),
                               _m(33, 1.0, 0.5, 0.2)])],
    objects=[Obj("box", "box", "ground", (0.0, 0.1, 0.0), (0.45, 0.45, 0.55), -25.0, (0.2, 0.45, 0.25))],
))

_reg(Spec(
    "curved", 707, cam_a=(-0.6, -2.5, 1.9), cam_b=(0.5, -2.55, 1.95), target=(0.0, 0.1, 0.2),
    planes=[_ground("gravel", [_m(34, -1.0, -0.75, 0.2), _m(35, 0.95, -0.8, 0.2), _m(36, -1.05, 0.7, 0.2),
                               _m(37, 1.05, 0.7, 0.2)])],
    objects=[Obj("sphere", "sphere", "ground", (-0.3, 0.05, 0.0), (0.25,), 0.0, (0.7, 0.7, 0.72), "glossy"),
             Obj("cylinder", "cylinder", "ground", (0.4, 0.3, 0.0), (0.17, 0.6), 0.0, (0.15, 0.3, 0.6))],
))

_reg(Spec(
    "hard", 808, cam_a=(-1.1, -2.4, 2.1), cam_b=(1.0, -2.3, 1.9), target=(0.0, 0.1, 0.2), fx=560.0,
    planes=[_ground("gravel", [_m(38, -0.95, -0.7, 0.2), _m(39, 0.95, -0.75, 0.2), _m(40, -1.1, 0.65, 0.2),
                               _m(41, 1.1, 0.6, 0.2), _m(42, 0.0, -1.2, 0.2)])],
    objects=[Obj("box", "box", "ground", (0.0, 0.15, 0.0), (0.45, 0.35, 0.65), 25.0, (0.5, 0.5, 0.15))],
    degrade={"blur_sigma": 1.2, "noise_sigma": 4.0, "jpeg_quality": 35},
))

# ---- textured scenes (printed / photo-like textures on the objects, procedural floors;
# for dense planar parallax).  Object textures come from object_texture(), with a
# generator of their own per object, so the other random streams are as before.

_reg(Spec(
    "textured_objects", 909, cam_a=(-0.45, -1.95, 1.5), cam_b=(0.45, -2.0, 1.55), target=(0.0, 0.25, 0.2),
    planes=[_ground("tiles")],
    objects=[Obj("printed_box", "box", "ground", (-0.33, 0.15, 0.0), (0.5, 0.38, 0.42), 20.0, (0.5, 0.3, 0.3),
                 texture="printed"),
             Obj("wood_box", "box", "ground", (0.42, 0.4, 0.0), (0.32, 0.32, 0.62), -15.0, (0.4, 0.25, 0.12),
                 "diffuse", texture="wood")],
    spp=64,
))

_reg(Spec(
    "curved_textured", 1010, cam_a=(-0.7, -2.0, 2.2), cam_b=(0.6, -2.1, 2.15), target=(0.0, 0.05, 0.15),
    planes=[_ground("concrete", [_m(43, -0.9, -0.7, 0.2), _m(44, 0.9, -0.75, 0.2), _m(45, -1.0, 0.7, 0.2),
                                 _m(46, 1.0, 0.7, 0.2)])],
    objects=[Obj("ball", "sphere", "ground", (-0.35, 0.1, 0.0), (0.26,), 0.0, (0.6, 0.4, 0.3), "glossy",
                 texture="ball"),
             Obj("can", "cylinder", "ground", (0.42, 0.38, 0.0), (0.17, 0.62), 0.0, (0.4, 0.3, 0.5), texture="label"),
             Obj("small_box", "box", "ground", (0.1, -0.38, 0.0), (0.22, 0.16, 0.14), 30.0, (0.48, 0.31, 0.16),
                 "diffuse", texture="cardboard")],
    spp=64,
))

_reg(Spec(
    "clutter", 1111, cam_a=(-0.85, -2.15, 1.9), cam_b=(0.8, -2.05, 1.75), target=(0.0, 0.2, 0.2),
    planes=[_ground("planks")],
    objects=[Obj("printed_box", "box", "ground", (-0.45, 0.0, 0.0), (0.5, 0.4, 0.45), 10.0, (0.5, 0.3, 0.3),
                 texture="printed"),
             Obj("brick_box", "box", "ground", (0.38, 0.58, 0.0), (0.3, 0.3, 0.8), -20.0, (0.42, 0.16, 0.09),
                 "diffuse", texture="bricks"),
             Obj("striped_can", "cylinder", "ground", (0.48, -0.18, 0.0), (0.13, 0.45), 0.0, (0.5, 0.5, 0.5),
                 texture="stripes"),
             Obj("crate", "box", "ground", (-0.22, 0.68, 0.0), (0.35, 0.3, 0.3), 35.0, (0.4, 0.25, 0.12), "diffuse",
                 texture="wood"),
             Obj("carton", "box", "ground", (0.02, 0.2, 0.0), (0.25, 0.2, 0.2), -40.0, (0.48, 0.31, 0.16),
                 "diffuse", texture="cardboard"),
             Obj("small_cube", "box", "ground", (0.12, -0.42, 0.0), (0.07, 0.07, 0.07), 40.0, (0.5, 0.3, 0.3),
                 texture="printed"),
             Obj("puck", "cylinder", "ground", (-0.08, -0.12, 0.0), (0.05, 0.045), 0.0, (0.5, 0.3, 0.3),
                 texture="label")],
    spp=64,
))

_reg(Spec(
    "low_texture_floor", 1212, cam_a=(-0.4, -2.2, 2.7), cam_b=(0.4, -2.3, 2.6), target=(0.0, 0.15, 0.1),
    # DICT_4X4_50 has ids 0-49: 47-49 are new, 0 and 1 are also box_markers' (another scene)
    planes=[_ground("plain", [_m(47, -0.95, -0.8, 0.2), _m(48, 0.9, -0.85, 0.2), _m(49, -1.0, 0.75, 0.2),
                              _m(0, 1.0, 0.75, 0.2), _m(1, 0.0, -1.0, 0.2)])],
    objects=[Obj("carton", "box", "ground", (-0.28, 0.2, 0.0), (0.45, 0.35, 0.5), -10.0, (0.48, 0.31, 0.16),
                 "diffuse", texture="cardboard"),
             Obj("striped_box", "box", "ground", (0.4, -0.1, 0.0), (0.3, 0.25, 0.35), 25.0, (0.5, 0.5, 0.5),
                 texture="stripes")],
    spp=64,
))


_reg(Spec(
    "low_wall", 1313, cam_a=(-0.7, -2.4, 2.1), cam_b=(0.65, -2.5, 1.7), target=(0.0, 0.45, 0.2),
    # A free-standing wall lower than the cameras: the floor behind it shows over its top, and the wall
    # shades it (B, lower, sees less of it than A). Markers on both planes; ids 28 and 29 are new.
    planes=[_ground("gravel", [_m(10, -0.95, -0.75, 0.2), _m(11, 0.9, -0.8, 0.2), _m(12, -1.0, 0.35, 0.2),
                               _m(13, 1.0, 0.3, 0.2), _m(5, -0.3, 1.9, 0.2)]),
            Plane("wall", (-1.1, 0.75, 0.0), (1, 0, 0), (0, 0, 1), 2.2, 0.5, "brick", 400.0,
                  [(28, 0.45, 0.26, 0.18), (29, 1.75, 0.26, 0.18)])],
    objects=[Obj("box", "box", "ground", (0.15, 0.05, 0.0), (0.4, 0.35, 0.5), 15.0, (0.5, 0.3, 0.3),
                 texture="printed")],
    spp=64,
))

# ----------------------------------------------------------------------------
# Building the Mitsuba scene
# ----------------------------------------------------------------------------

def plane_texture(p: Plane, rng):
    """Texture (rows along v, columns along u) with markers composited in.

    Returns (texture, markers) where markers = list of (aruco id, corners_3d)."""
    import cv2
    nu, nv = int(round(p.lu * p.tpm)), int(round(p.lv * p.tpm))
    if p.texture in ("gravel", "grass", "brick"):
        tex = photo_texture(p.texture, (nv, nu), rng)
    else:
        tex = floor_texture(p.texture, (nv, nu), rng, p.tpm)
    dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICT))
    out = []
    for aid, sc, tc, size in p.markers:
        cells = 6  # 4x4 bits + 1-cell black border each side
        per = max(4, int(round(size * p.tpm / cells)))
        S = per * cells
        img = cv2.aruco.generateImageMarker(dic, int(aid), S, borderBits=1)
        c0 = int(round(sc * p.tpm - S / 2))
        r0 = int(round(tc * p.tpm - S / 2))
        q = per + per // 2  # white quiet zone (paper)
        paper = np.array([0.80, 0.80, 0.78], np.float32)
        tex[r0 - q:r0 + S + q, c0 - q:c0 + S + q] = paper
        m = np.where(img[..., None] > 127, paper, np.array([0.035, 0.035, 0.04], np.float32))
        # Seen from the front (normal = u x v towards the viewer) texture rows run
        # UP the image, so an unflipped marker would appear mirrored: store it
        # flipped vertically.  Marker-image row 0 is then texel row r0 + S - 1.
        tex[r0:r0 + S, c0:c0 + S] = m[::-1]
        # aruco corner order: top-left, top-right, bottom-right, bottom-left of the
        # marker image = texel edges (c0, r0+S), (c0+S, r0+S), (c0+S, r0), (c0, r0)
        cs = np.array([c0, c0 + S, c0 + S, c0], float) / nu * p.lu
        ts = np.array([r0 + S, r0 + S, r0, r0], float) / nv * p.lv
        out.append((int(aid), p.point(cs, ts)))
    return tex, out


def _material(o: Obj, tex: np.ndarray | None = None, wrap: str = "clamp"):
    """The object's BSDF: its plain colour, or a bitmap (linear reflectances) when `tex` is given."""
    if tex is None:
        refl = {"type": "rgb", "value": [float(c) for c in o.colour]}
    else:
        refl = {"type": "bitmap", "bitmap": _MI.Bitmap(np.ascontiguousarray(tex, np.float32)),
                "filter_type": "bilinear", "raw": True, "wrap_mode": wrap}
    if o.material == "diffuse":
        return {"type": "diffuse", "reflectance": refl}
    if o.material == "glossy":
        return {"type": "roughplastic", "distribution": "ggx", "alpha": 0.08, "diffuse_reflectance": refl}
    return {"type": "roughplastic", "distribution": "ggx", "alpha": 0.3, "diffuse_reflectance": refl}


def _rect_transform(centre, a, b, n):
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = a, b, n, centre
    return _MI.ScalarTransform4f(M.tolist())


def build_scene(spec: Spec, textures: dict, env: np.ndarray):
    """Mitsuba scene dict + a map key -> ('plane', idx) | ('object', idx)."""
    mi = _MI
    d = {"type": "scene", "integrator": {"type": "path", "max_depth": 8},
         "sky": {"type": "envmap", "bitmap": mi.Bitmap(env),
                 "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], 90.0)}}
    keys = {}
    for i, p in enumerate(spec.planes):
        u, v, n = np.asarray(p.u, float), np.asarray(p.v, float), p.normal
        centre = np.asarray(p.origin, float) + 0.5 * p.lu * u + 0.5 * p.lv * v
        key = f"plane_{i}"
        d[key] = {"type": "rectangle", "to_world": _rect_transform(centre, 0.5 * p.lu * u, 0.5 * p.lv * v, n),
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "bitmap", "bitmap": mi.Bitmap(textures[p.id]),
                                                             "filter_type": "nearest", "raw": True,
                                                             "wrap_mode": "clamp"}}}
        keys[key] = ("plane", i)
        if p.far > 0:
            # the far extension: a large, coarse rectangle 1 mm below the plane (so the
            # detailed one covers it), labelled as the same receiving plane
            key = f"far_{i}"
            L1, L2 = p.lu + 2 * p.far, p.lv + 2 * p.far
            d[key] = {"type": "rectangle",
                      "to_world": _rect_transform(centre - 1e-3 * n, 0.5 * L1 * u, 0.5 * L2 * v, n),
                      "bsdf": {"type": "diffuse", "reflectance": {"type": "bitmap",
                                                                 "bitmap": mi.Bitmap(textures["far:" + p.id]),
                                                                 "filter_type": "bilinear", "raw": True,
                                                                 "wrap_mode": "clamp"}}}
            keys[key] = ("plane", i)
    for j, o in enumerate(spec.objects):
        c = np.asarray(o.centre, float)
        if o.texture is not None:
            _textured_object(d, keys, o, j, textures)
            continue
        bsdf = _material(o)
        if o.kind == "box":
            sx, sy, sz = o.size
            M = np.eye(4)
            M[:3, :3] = _rotz(math.radians(o.yaw)) @ np.diag([sx / 2, sy / 2, sz / 2])
            M[:3, 3] = c + [0, 0, sz / 2]
            d[f"obj_{j}"] = {"type": "cube", "to_world": mi.ScalarTransform4f(M.tolist()), "bsdf": bsdf}
            keys[f"obj_{j}"] = ("object", j)
        elif o.kind == "slab":
            # four side faces only (the top face is the receiving plane 'slab';
            # the bottom rests on the ground and is never seen)
            # one mesh of the four side faces (the top face is the receiving plane
            # 'slab'; the bottom rests on the ground).  Separate rectangles sharing a
            # BSDF would be merged by Mitsuba into one shape with an empty id.
            V, faces, _ = object_model(o)
            tris = []
            for f in faces[2:]:
                tris += [[f[0], f[1], f[2]], [f[0], f[2], f[3]]]
            VV = V[np.asarray(tris).ravel()]
            d[f"obj_{j}"] = _mesh_dict(f"obj_{j}", VV, np.arange(len(VV)).reshape(-1, 3), bsdf)
            keys[f"obj_{j}"] = ("object", j)
        elif o.kind == "prism":
            V, faces, _ = object_model(o)
            tris = []
            for f in faces:
                tris += [[f[0], f[k], f[k + 1]] for k in range(1, len(f) - 1)]
            # separate vertices per triangle for flat shading
            VV = V[np.asarray(tris).ravel()]
            T = np.arange(len(VV)).reshape(-1, 3)
            d[f"obj_{j}"] = _mesh_dict(f"obj_{j}", VV, T, bsdf)
            keys[f"obj_{j}"] = ("object", j)
        elif o.kind == "cylinder":
            r, h = o.size
            d[f"obj_{j}"] = {"type": "cylinder", "p0": c.tolist(), "p1": (c + [0, 0, h]).tolist(), "radius": r,
                             "bsdf": bsdf}
            keys[f"obj_{j}"] = ("object", j)
            M = np.eye(4)
            M[:3, :3] = np.diag([r, r, 1.0])
            M[:3, 3] = c + [0, 0, h]
            d[f"obj_{j}_cap"] = {"type": "disk", "to_world": mi.ScalarTransform4f(M.tolist()), "bsdf": bsdf}
            keys[f"obj_{j}_cap"] = ("object", j)
        elif o.kind == "sphere":
            (r,) = o.size
            d[f"obj_{j}"] = {"type": "sphere", "center": (c + [0, 0, r]).tolist(), "radius": r, "bsdf": bsdf}
            keys[f"obj_{j}"] = ("object", j)
        else:
            raise ValueError(o.kind)
    return d, keys


def _textured_object(d, keys, o: Obj, j: int, textures: dict):
    """A textured box (a mesh with a UV atlas), cylinder or sphere (Mitsuba's exact
    shapes and their own UVs) into the scene dict `d`."""
    mi = _MI
    c = np.asarray(o.centre, float)
    if o.kind == "box":
        atlas, rects = textures[f"obj:{j}"]
        AH, AW = atlas.shape[:2]
        V, faces, _ = object_model(o)
        P, UV = [], []
        for f, (c0, r0, w, h) in zip(faces, rects):
            # face = (bottom-left, bottom-right, top-right, top-left) seen from outside;
            # texel row r <-> v = r / AH (row 0 = v 0), so the image's top row is r0
            uv = [(c0, r0 + h), (c0 + w, r0 + h), (c0 + w, r0), (c0, r0)]
            for tri in ((0, 1, 2), (0, 2, 3)):
                for k in tri:
                    P.append(V[f[k]])
                    UV.append((uv[k][0] / AW, uv[k][1] / AH))
        P = np.asarray(P)
        d[f"obj_{j}"] = _mesh_dict(f"obj_{j}", P, np.arange(len(P)).reshape(-1, 3), _material(o, atlas),
                                   uv=np.asarray(UV))
        keys[f"obj_{j}"] = ("object", j)
    elif o.kind == "cylinder":
        r, h = o.size
        d[f"obj_{j}"] = {"type": "cylinder", "p0": c.tolist(), "p1": (c + [0, 0, h]).tolist(), "radius": r,
                         "bsdf": _material(o, textures[f"obj:{j}"], wrap="repeat")}
        keys[f"obj_{j}"] = ("object", j)
        M = np.eye(4)
        M[:3, :3] = np.diag([r, r, 1.0])
        M[:3, 3] = c + [0, 0, h]
        d[f"obj_{j}_cap"] = {"type": "disk", "to_world": mi.ScalarTransform4f(M.tolist()),
                             "bsdf": _material(o, textures[f"objcap:{j}"], wrap="repeat")}
        keys[f"obj_{j}_cap"] = ("object", j)
    elif o.kind == "sphere":
        (r,) = o.size
        d[f"obj_{j}"] = {"type": "sphere", "center": (c + [0, 0, r]).tolist(), "radius": r,
                         "bsdf": _material(o, textures[f"obj:{j}"], wrap="repeat")}
        keys[f"obj_{j}"] = ("object", j)
    else:
        raise ValueError(o.kind)


def _mesh_dict(name, V, T, bsdf, uv=None):
    """A triangle mesh object for load_dict (flat-shaded: no vertex normals)."""
    mi = _MI
    m = mi.Mesh(name, vertex_count=len(V), face_count=len(T), has_vertex_normals=False,
                has_vertex_texcoords=uv is not None, props=mi.Properties())
    params = mi.traverse(m)
    params["vertex_positions"] = np.asarray(V, np.float32).ravel()
    params["faces"] = np.asarray(T, np.uint32).ravel()
    if uv is not None:
        params["vertex_texcoords"] = np.asarray(uv, np.float32).ravel()
    params.update()
    m.set_bsdf(mi.load_dict(bsdf))
    return m


# ----------------------------------------------------------------------------
# Ray casting (vectorised in llvm mode, a loop in scalar mode)
# ----------------------------------------------------------------------------

class Tracer:
    def __init__(self, scene, keys):
        mi, dr = _MI, _DR
        self.scene = scene
        self.keys = keys
        self.lut = {}
        unknown = [sh.id() for sh in scene.shapes() if sh.id() not in keys]
        if unknown:  # e.g. Mitsuba merged meshes sharing a BSDF into one anonymous shape
            raise RuntimeError(f"shapes without a truth label: {unknown!r}")
        if is_vectorised():
            for sh in scene.shapes():
                if sh.id() in keys:
                    rid = int(np.array(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(sh)))[0])
                    self.lut[rid] = keys[sh.id()]

    def intersect(self, o, d):
        """First hits of rays o + s d: (kind (N,) 0 none/1 plane/2 object, index, t)."""
        mi, dr = _MI, _DR
        N = len(d)
        kind = np.zeros(N, np.int8)
        idx = np.full(N, -1, np.int16)
        tt = np.full(N, np.inf)
        if is_vectorised():
            for s in range(0, N, 1 << 20):
                e = min(N, s + (1 << 20))
                oo = np.broadcast_to(o, (N, 3))[s:e]
                ray = mi.Ray3f(mi.Point3f(*[mi.Float(np.ascontiguousarray(oo[:, k], np.float32)) for k in range(3)]),
                               mi.Vector3f(*[mi.Float(np.ascontiguousarray(d[s:e, k], np.float32)) for k in range(3)]))
                si = self.scene.ray_intersect(ray)
                valid = np.array(si.is_valid())
                rid = np.array(dr.reinterpret_array(mi.UInt32, si.shape))
                t = np.array(si.t)
                for r_, (k, i) in self.lut.items():
                    m = valid & (rid == r_)
                    kind[s:e][m] = 1 if k == "plane" else 2
                    idx[s:e][m] = i
                tt[s:e] = np.where(valid, t, np.inf)
        else:
            oo = np.broadcast_to(o, (N, 3))
            for n_ in range(N):
                ray = mi.Ray3f(mi.Point3f(*map(float, oo[n_])), mi.Vector3f(*map(float, d[n_])))
                si = self.scene.ray_intersect(ray)
                if si.is_valid():
                    k, i = self.keys[si.shape.id()]
                    kind[n_] = 1 if k == "plane" else 2
                    idx[n_] = i
                    tt[n_] = si.t
        return kind, idx, tt

    def occluded(self, o, d, maxt):
        """Shadow rays o + s d, s in (0, maxt) with |d| = 1: True where blocked."""
        mi = _MI
        N = len(d)
        out = np.zeros(N, bool)
        if is_vectorised():
            for s in range(0, N, 1 << 21):
                e = min(N, s + (1 << 21))
                ray = mi.Ray3f(mi.Point3f(*[mi.Float(np.ascontiguousarray(o[s:e, k], np.float32)) for k in range(3)]),
                               mi.Vector3f(*[mi.Float(np.ascontiguousarray(d[s:e, k], np.float32)) for k in range(3)]))
                ray.maxt = mi.Float(np.ascontiguousarray(maxt[s:e], np.float32))
                out[s:e] = np.array(self.scene.ray_test(ray))
        else:
            for n_ in range(N):
                ray = mi.Ray3f(mi.Point3f(*map(float, o[n_])), mi.Vector3f(*map(float, d[n_])))
                ray.maxt = float(maxt[n_])
                out[n_] = bool(self.scene.ray_test(ray))
        return out


def segment_visibility(tracer, P, n, C_a, C_b, n_light=N_LIGHT, eps=1e-3):
    """Fraction of the n_light midpoint samples of C_a->C_b visible from P (normals n).

    Shadow rays start `eps` metres ALONG the ray (not along the normal: lifting the
    origin off the plane would tilt the ray and shift penumbra edges by up to a light
    sample near an occluder's edge).  A light point on the back side of the plane
    counts as not visible."""
    mu = (np.arange(n_light) + 0.5) / n_light
    L = C_a[None] + mu[:, None] * (C_b - C_a)[None]
    vis = np.zeros(len(P))
    batch = max(1, (1 << 21) // max(1, len(P)))
    for j0 in range(0, n_light, batch):
        Lj = L[j0:j0 + batch]
        D = Lj[:, None, :] - P[None, :, :]
        dist = np.linalg.norm(D, axis=-1)
        front = np.einsum("jnk,nk->jn", D, n) > 0
        Du = D / dist[..., None]
        origins = P[None, :, :] + eps * Du
        occ = tracer.occluded(origins.reshape(-1, 3), Du.reshape(-1, 3),
                              ((dist - eps) * (1 - 1e-6)).reshape(-1)).reshape(dist.shape)
        vis += ((~occ) & front).sum(0)
    return vis / n_light


# ----------------------------------------------------------------------------
# Geometry helpers for points.json
# ----------------------------------------------------------------------------

def homography_ab(Ka, Ra, ta, Kb, Rb, tb, n, d):
    """H mapping view-A pixels of plane n.X = d to view-B pixels (H[2,2] = 1)."""
    Rrel = Rb @ Ra.T
    trel = tb - Rrel @ ta
    na = Ra @ n
    da = d + n @ (Ra.T @ ta)   # n . R_a^T (x_a - t_a) = d  ->  n_a . x_a = d + n . R_a^T t_a
    H = Kb @ (Rrel + np.outer(trel, na) / da) @ np.linalg.inv(Ka)
    return H / H[2, 2]


def _clip_poly(poly, inside, intersect):
    out = []
    for i in range(len(poly)):
        cur, prev = poly[i], poly[i - 1]
        if inside(cur):
            if not inside(prev):
                out.append(intersect(prev, cur))
            out.append(cur)
        elif inside(prev):
            out.append(intersect(prev, cur))
    return out


def project_region(K, R, t, corners3d, width, height, znear=1e-3):
    """Project a 3D convex polygon, clipped to z_cam > znear and the image rectangle."""
    xc = [R @ c + t for c in corners3d]

    def isect_z(p, q):
        a = (znear - p[2]) / (q[2] - p[2])
        return p + a * (q - p)
    xc = _clip_poly(xc, lambda p: p[2] > znear, isect_z)
    if len(xc) < 3:
        return []
    pts = [(K @ p)[:2] / (K @ p)[2] for p in xc]
    lo_x, lo_y, hi_x, hi_y = -0.5, -0.5, width - 0.5, height - 0.5
    for axis, bound, keep_ge in ((0, lo_x, True), (0, hi_x, False), (1, lo_y, True), (1, hi_y, False)):
        def inside(p, axis=axis, bound=bound, keep_ge=keep_ge):
            return p[axis] >= bound if keep_ge else p[axis] <= bound

        def isect(p, q, axis=axis, bound=bound):
            a = (bound - p[axis]) / (q[axis] - p[axis])
            return p + a * (q - p)
        pts = _clip_poly(pts, inside, isect)
        if len(pts) < 3:
            return []
    return [[float(p[0]), float(p[1])] for p in pts]


def point_visible(tracer, X, n, C, eps=1e-3):
    """Is C seen from the plane points X (normals n)?  Same ray set-up as
    segment_visibility."""
    D = C[None] - X
    dist = np.linalg.norm(D, axis=1)
    Du = D / dist[:, None]
    front = np.einsum("nk,nk->n", D, n) > 0
    return front & ~tracer.occluded(X + eps * Du, Du, (dist - eps) * (1 - 1e-6))


def farthest_points(xy, k, rng):
    if len(xy) <= k:
        return np.arange(len(xy))
    sel = [int(np.argmin(np.linalg.norm(xy - xy.mean(0), axis=1)))]
    dmin = np.linalg.norm(xy - xy[sel[0]], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(dmin))
        sel.append(i)
        dmin = np.minimum(dmin, np.linalg.norm(xy - xy[i], axis=1))
    return np.array(sel)


# ----------------------------------------------------------------------------
# Generation
# ----------------------------------------------------------------------------

def to_srgb8(lin: np.ndarray) -> np.ndarray:
    x = np.clip(lin, 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.clip(np.round(s * 255.0), 0, 255).astype(np.uint8)


def degrade(img8: np.ndarray, cfg: dict, rng) -> np.ndarray:
    import cv2
    x = img8.astype(np.float32)
    if cfg.get("blur_sigma"):
        x = cv2.GaussianBlur(x, (0, 0), cfg["blur_sigma"])
    if cfg.get("noise_sigma"):
        x = x + rng.normal(0.0, cfg["noise_sigma"], x.shape).astype(np.float32)
    x = np.clip(np.round(x), 0, 255).astype(np.uint8)
    if cfg.get("jpeg_quality"):
        ok, buf = cv2.imencode(".jpg", x[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(cfg["jpeg_quality"])])
        assert ok
        x = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
    return np.ascontiguousarray(x)


def generate(name: str, out_root: Path = SCENES_DIR, scale: float = 1.0, spp: int | None = None,
             n_light: int = N_LIGHT, verbose: bool = True) -> Path:
    """Render scene `name` into out_root/name; returns the scene directory.

    `scale` < 1 renders a smaller image (for the tiny render test); the cameras'
    K are scaled consistently."""
    import cv2
    mi = _MI
    if mi is None:
        init_mitsuba()
        mi = _MI
    spec = SPECS[name]
    t0 = time.time()
    rng = np.random.default_rng(spec.seed)
    W, H = int(round(spec.width * scale)), int(round(spec.height * scale))
    spp = int(spp or spec.spp)
    K = intrinsics(spec.fx, spec.cx, spec.cy, W / spec.width)
    cams = {}
    for v, C, tg in (("a", spec.cam_a, spec.target), ("b", spec.cam_b, spec.target_b or spec.target)):
        R, t = look_at(C, tg)
        cams[v] = {"K": K, "R": R, "t": t, "centre": np.asarray(C, float)}

    textures, markers = {}, []
    for p in spec.planes:
        tex, mk = plane_texture(p, rng)
        textures[p.id] = tex
        if p.far > 0:
            amps = FAR_AMPLITUDES.get(p.texture)
            kw = {} if amps is None else dict(zip(("lo_base", "lo_amp", "fine_amp"), amps))
            textures["far:" + p.id] = far_texture(tex, p.lu + 2 * p.far, p.lv + 2 * p.far, rng, **kw)
        markers += [{"dictionary": ARUCO_DICT, "id": aid, "plane": p.id, "corners_3d": c3.tolist()} for aid, c3 in mk]
    env = sky_envmap(rng)
    for j, o in enumerate(spec.objects):
        if o.texture is not None:
            textures.update(object_textures(o, j, spec.seed))
    sdict, keys = build_scene(spec, textures, env)
    scene = mi.load_dict(sdict)
    del textures
    tracer = Tracer(scene, keys)
    t_build = time.time() - t0

    out = Path(out_root) / name
    out.mkdir(parents=True, exist_ok=True)
    render_times = {}
    for vi, v in enumerate("ab"):
        c = cams[v]
        sensor = mitsuba_sensor(c["K"], c["R"], c["t"], W, H, spp, spec.seed * 10 + vi)
        err = check_sensor(sensor, c["K"], c["R"], c["t"], W, H)
        if err > 1e-2:
            raise RuntimeError(f"Mitsuba sensor disagrees with K,R,t by {err:.4f} px")
        t1 = time.time()
        img = mi.render(scene, sensor=sensor, spp=spp, seed=spec.seed * 10 + vi)
        img8 = to_srgb8(np.array(img)[..., :3])
        if spec.degrade:
            img8 = degrade(img8, spec.degrade, rng)
        cv2.imwrite(str(out / f"{v}.png"), img8[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
        render_times[v] = round(time.time() - t1, 2)

    # ---- truth
    t2 = time.time()
    truth = {}
    normals = np.array([p.normal for p in spec.planes])
    Ca, Cb = cams["a"]["centre"], cams["b"]["centre"]
    stats = {}
    for v in "ab":
        c = cams[v]
        ys, xs = np.mgrid[0:H, 0:W]
        pix = np.stack([xs.ravel(), ys.ravel(), np.ones(W * H)], 1).astype(float)
        dcam = pix @ np.linalg.inv(c["K"]).T
        dw = dcam @ c["R"]  # R^T dcam
        dw /= np.linalg.norm(dw, axis=1, keepdims=True)
        kind, idx, tt = tracer.intersect(c["centre"][None], dw)
        plane_id = np.where(kind == 1, idx, -1).astype(np.int8)
        object_id = np.where(kind == 2, idx, -1).astype(np.int8)
        on = plane_id >= 0
        # hit point: intersect the ray with the analytic plane (exact, float64)
        n_hit = normals[plane_id[on]]
        d_hit = np.array([q.d for q in spec.planes])[plane_id[on]]
        s_hit = (d_hit - n_hit @ c["centre"]) / np.einsum("nk,nk->n", n_hit, dw[on])
        P = c["centre"][None] + s_hit[:, None] * dw[on]
        vis = np.full(W * H, np.nan, np.float32)
        vis[on] = segment_visibility(tracer, P, n_hit, Ca, Cb, n_light)
        vpb = np.full(W * H, np.nan, np.float32)
        vpb[on] = segment_visibility(tracer, P, n_hit, Cb, Cb, 1)
        truth[f"vis_{v}"] = vis.reshape(H, W)
        truth[f"plane_id_{v}"] = plane_id.reshape(H, W)
        truth[f"object_id_{v}"] = object_id.reshape(H, W)
        truth[f"vis_point_b_{v}"] = vpb.reshape(H, W)
        stats[v] = {"plane_px": int(on.sum()), "object_px": int((object_id >= 0).sum()),
                    "shadow_px(<0.98)": int((vis[on] < 0.98).sum()), "umbra_px(<0.5)": int((vis[on] < 0.5).sum()),
                    "shadow_frac_of_image": round(float((vis[on] < 0.98).sum()) / (W * H), 4)}
    np.savez_compressed(out / "truth.npz", **truth)
    t_truth = time.time() - t2

    # ---- scene.json
    planes_json = []
    for _i, p in enumerate(spec.planes):
        n = p.normal
        Hab = homography_ab(cams["a"]["K"], cams["a"]["R"], cams["a"]["t"], cams["b"]["K"], cams["b"]["R"],
                            cams["b"]["t"], n, p.d)
        planes_json.append({"id": p.id, "normal": n.tolist(), "d": p.d, "homography_ab": Hab.tolist(),
                            "height_a": float(n @ Ca - p.d), "height_b": float(n @ Cb - p.d),
                            "corners_3d": p.extent_corners().tolist(), "texture": p.texture})
    objects_json = []
    for o in spec.objects:
        objects_json.append({"id": o.id, "kind": o.kind, "plane": o.plane, "centre": list(map(float, o.centre)),
                             "size": list(map(float, o.size)), "yaw_deg": o.yaw, "material": o.material,
                             "colour": list(o.colour)})
        if o.texture is not None:  # (only then: the older scenes' scene.json stay as they were)
            objects_json[-1]["texture"] = o.texture
    sj = {
        "name": name, "seed": spec.seed, "width": W, "height": H,
        "cameras": {v: {"K": cams[v]["K"].tolist(), "R": cams[v]["R"].tolist(), "t": cams[v]["t"].tolist(),
                        "centre": cams[v]["centre"].tolist()} for v in "ab"},
        "planes": planes_json,
        "height_ratio": planes_json[0]["height_b"] / planes_json[0]["height_a"],
        "objects": objects_json,
        "markers": markers,
        "render": {"renderer": f"mitsuba {mi.__version__}", "variant": mi.variant(), "integrator": "path",
                   "max_depth": 8, "spp": spp, "rfilter": "box", "texture_filter": "nearest", "sampler": "independent",
                   "light_samples_truth": n_light, "degrade": spec.degrade,
                   "render_seconds": render_times, "truth_seconds": round(t_truth, 2),
                   "build_seconds": round(t_build, 2), "stats": stats},
    }
    (out / "scene.json").write_text(json.dumps(sj, indent=1))

    # ---- points.json (oracle annotation)
    pj = {"schema": "shadowpair.points/1", "planes": [], "objects": []}
    for i, p in enumerate(spec.planes):
        n = p.normal
        pts3 = {}
        pm = [m for m in markers if m["plane"] == p.id]
        for m in pm:
            for k, X in enumerate(m["corners_3d"]):
                pts3[f"m{m['id']}_{k}"] = np.asarray(X)
        ok3 = {}
        if pts3:
            keys3 = list(pts3)
            good = _usable(tracer, np.array([pts3[k] for k in keys3]), n, cams, W, H)
            ok3 = {k: pts3[k] for k, g_ in zip(keys3, good) if g_}
        n_markers_ok = len({k.split("_")[0] for k in ok3})
        if n_markers_ok < 3:  # too few / too clustered marker corners: add plane points
            ss, ts = np.meshgrid(np.linspace(0.02, 0.98, 41) * p.lu, np.linspace(0.02, 0.98, 41) * p.lv)
            cand = p.point(ss.ravel(), ts.ravel())
            good = cand[_usable(tracer, cand, n, cams, W, H, margin=max(2, int(12 * W / 640)))]
            if len(good):
                xy, _ = project(cams["a"]["K"], cams["a"]["R"], cams["a"]["t"], good)
                sel = farthest_points(xy, 12, rng)
                for k, s_ in enumerate(sel):
                    ok3[f"p{k}"] = good[s_]
        # keep points whose 3x3 pixel neighbourhood is this plane in both views
        # (unoccluded AND not grazing an object's silhouette)
        for pid in list(ok3):
            for v in "ab":
                c = cams[v]
                xy = np.round(project(c["K"], c["R"], c["t"], ok3[pid])[0][0]).astype(int)
                win = truth[f"plane_id_{v}"][max(0, xy[1] - 1):xy[1] + 2, max(0, xy[0] - 1):xy[0] + 2]
                if win.size < 9 or np.any(win != i):
                    ok3.pop(pid)
                    break
        entry = {"id": p.id, "points": {}, "region": {}}
        for v in "ab":
            c = cams[v]
            entry["points"][v] = {pid: [float(x) for x in project(c["K"], c["R"], c["t"], X)[0][0]]
                                  for pid, X in ok3.items()}
            entry["region"][v] = project_region(c["K"], c["R"], c["t"], p.extent_corners(), W, H)
        pj["planes"].append(entry)
    for o in spec.objects:
        V, faces, base = object_model(o)
        verts = {}
        for v in "ab":
            c = cams[v]
            xy, _ = project(c["K"], c["R"], c["t"], V)
            verts[v] = {f"v{k}": [float(a), float(b)] for k, (a, b) in enumerate(xy)}
        pj["objects"].append({"id": o.id, "plane": o.plane, "vertices": verts,
                              "base": [f"v{k}" for k in base], "faces": [[f"v{k}" for k in f] for f in faces],
                              "model": {"kind": o.kind, "vertices_3d": V.tolist()}})
    (out / "points.json").write_text(json.dumps(pj, indent=1))
    if verbose:
        print(f"[generate] {name}: {W}x{H} spp={spp} build {t_build:.1f}s render {render_times} "
              f"truth {t_truth:.1f}s  stats {stats}", flush=True)
    return out


def _usable(tracer, X, n, cams, W, H, plane_idx=None, margin=4):
    """Which plane points (N, 3) are usable as references: inside both images (with
    margin), in front of both cameras and seen unoccluded by both (vectorised)."""
    X = np.atleast_2d(np.asarray(X, float))
    ok = np.ones(len(X), bool)
    nn = np.broadcast_to(np.asarray(n, float), X.shape)
    for v in "ab":
        c = cams[v]
        xy, z = project(c["K"], c["R"], c["t"], X)
        ok &= (z > 0) & (xy[:, 0] >= margin) & (xy[:, 0] <= W - 1 - margin)
        ok &= (xy[:, 1] >= margin) & (xy[:, 1] <= H - 1 - margin)
        ok &= point_visible(tracer, X, nn, c["centre"])
    return ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--scene", action="append", choices=sorted(SPECS))
    g.add_argument("--all", action="store_true")
    ap.add_argument("--out", type=Path, default=SCENES_DIR)
    ap.add_argument("--variant", default=None, help="mitsuba variant (default llvm_ad_rgb, fallback scalar_rgb)")
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--spp", type=int, default=None)
    ap.add_argument("--light-samples", type=int, default=N_LIGHT)
    a = ap.parse_args(argv)
    variant = init_mitsuba(a.variant)
    print(f"[generate] mitsuba variant {variant}", flush=True)
    names = list(SPECS) if a.all else a.scene
    for nm in names:
        generate(nm, a.out, a.scale, a.spp, a.light_samples)


if __name__ == "__main__":
    main()
