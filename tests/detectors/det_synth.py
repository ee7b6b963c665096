"""Physical synthetic data for the detector tests: cameras, planes, textures, markers."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

SCENES = Path(__file__).resolve().parents[2] / "data" / "scenes"


def look_at(centre: np.ndarray, target: np.ndarray, f: float, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, R, t) of a camera at ``centre`` looking at ``target`` with world z up; x ~ K (R X + t)."""
    w, h = size
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return K, R, -R @ centre


def project(K: np.ndarray, R: np.ndarray, t: np.ndarray, X: np.ndarray) -> np.ndarray:
    """(N, 2) pixels of (N, 3) world points."""
    x = (K @ (R @ X.T + t[:, None])).T
    return x[:, :2] / x[:, 2:3]


@dataclass(frozen=True)
class Rig:
    cam_a: tuple
    cam_b: tuple
    size: tuple[int, int]

    def centre(self, view: str) -> np.ndarray:
        K, R, t = self.cam_a if view == "a" else self.cam_b
        return -R.T @ t


def rig(size: tuple[int, int] = (320, 240), rectified: bool = False) -> Rig:
    """Two cameras about 3 m from the ground plane z = 0, ~25 degrees apart (or a rectified pair)."""
    f = 0.9 * size[0]
    target = np.array([0.0, 0.0, 0.0])
    if rectified:
        c_a, c_b = np.array([-0.4, -3.0, 2.0]), np.array([0.4, -3.0, 2.0])
        a = look_at(c_a, c_a + np.array([0.0, 3.0, -2.0]), f, size)   # optical axis normal to the baseline
        K, R, _ = a
        return Rig(a, (K, R, -R @ c_b), size)
    return Rig(look_at(np.array([-0.6, -2.8, 2.2]), target, f, size),
               look_at(np.array([0.6, -2.6, 1.9]), target, f, size), size)


def texture(size: tuple[int, int], seed: int, contrast: float = 1.0) -> np.ndarray:
    """(H, W) uint8 multi-scale random texture (blobs at 1-16 px), mean 128."""
    w, h = size
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), np.float64)
    for sigma, amp in ((1.0, 0.6), (2.5, 1.0), (6.0, 1.0), (16.0, 0.8)):
        layer = cv2.GaussianBlur(rng.standard_normal((h, w)), (0, 0), sigma)
        img += amp * layer / layer.std()
    img = 128 + contrast * 32 * img
    return np.clip(img, 0, 255).astype(np.uint8)


def warped_pair(size: tuple[int, int] = (320, 240), seed: int = 0, contrast: float = 1.0):
    """(image A, image B, H_ab): B is A's plane seen from the second camera of :func:`rig`."""
    r = rig(size)
    H = ground_homography(r)
    a = texture(size, seed, contrast)
    big = texture((size[0] * 2, size[1] * 2), seed + 1, contrast)
    # A shows a window into a larger texture so that B (which sees other parts of the plane) is textured too.
    ox, oy = size[0] // 2, size[1] // 2
    big[oy:oy + size[1], ox:ox + size[0]] = a
    T = np.array([[1, 0, ox], [0, 1, oy], [0, 0, 1.0]])   # A pixel -> big pixel
    b = cv2.warpPerspective(big, H @ np.linalg.inv(T), size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return a, b, H


def ground_homography(r: Rig) -> np.ndarray:
    """H_ab of the ground plane z = 0 from the plane-to-image maps G = K [r1 r2 t]."""
    def G(cam):
        K, R, t = cam
        return K @ np.column_stack([R[:, 0], R[:, 1], t])
    H = G(r.cam_b) @ np.linalg.inv(G(r.cam_a))
    return H / H[2, 2]


def apply_h(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    x = np.c_[xy, np.ones(len(xy))] @ H.T
    return x[:, :2] / x[:, 2:3]


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    x = np.clip(linear, 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.clip(np.round(s * 255.0), 0, 255).astype(np.uint8)


def marker_image(H: np.ndarray, marker_id: int = 3, dictionary: str = "DICT_4X4_50", size=(320, 240),
                 supersample: int = 8, noise: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An sRGB uint8 image of one printed marker mapped by ``H`` and its exact (4, 2) corners.

    The marker texture (black 0.035, paper 0.8, linear) has its black square's corners at
    texel-edge coordinates (30, 30)...(90, 30)... of a 120-texel sheet; ``H`` maps texel-edge
    coordinates to image pixel-centre coordinates. Pixels are box-filtered (area averages)
    in linear light, then sRGB-encoded, like the Mitsuba renders.
    """
    dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    bits = dic.markerSize + 2
    side = 60 // bits * bits
    sheet = np.full((120, 120), 255, np.uint8)
    lo = (120 - side) // 2
    sheet[lo:lo + side, lo:lo + side] = cv2.aruco.generateImageMarker(dic, marker_id, side, borderBits=1)
    lin = np.where(sheet > 127, 0.8, 0.035).astype(np.float32)
    S = supersample
    # texel index i covers texel-edge coords [i, i+1): centre i + 0.5; hires pixel index j has
    # image pixel-centre coordinate (j + 0.5) / S - 0.5.
    to_edge = np.array([[1, 0, 0.5], [0, 1, 0.5], [0, 0, 1.0]])
    to_hires = np.array([[S, 0, S / 2 - 0.5], [0, S, S / 2 - 0.5], [0, 0, 1.0]])
    w, h = size
    hi = cv2.warpPerspective(lin, to_hires @ H @ to_edge, (w * S, h * S), flags=cv2.INTER_NEAREST, borderValue=0.8)
    img = hi.reshape(h, S, w, S).mean(axis=(1, 3))
    if noise:
        img = img + noise * np.sqrt(img) * np.random.default_rng(seed).standard_normal(img.shape)
    corners = apply_h(H, np.array([[lo, lo], [lo + side, lo], [lo + side, lo + side], [lo, lo + side]], float))
    return to_srgb8(img), corners


def marker_homography(seed: int, size=(320, 240)) -> np.ndarray:
    """A perspective map of the 120-texel sheet into the image: rotated, foreshortened, ~40-70 px marker."""
    rng = np.random.default_rng(seed)
    w, h = size
    src = np.array([[0, 0], [120, 0], [120, 120], [0, 120]], float)
    ang = rng.uniform(0, 2 * np.pi)
    R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    scale = rng.uniform(0.7, 1.1)
    dst = (src - 60) @ R.T * scale * np.array([1.0, rng.uniform(0.6, 0.9)]) + [w / 2, h / 2]
    dst = dst + rng.uniform(-8, 8, (4, 2))
    return cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32)).astype(np.float64)


def scene_or_skip(name: str) -> Path:
    path = SCENES / name
    for f in ("a.png", "b.png", "scene.json"):
        if not (path / f).is_file():
            pytest.skip(f"bundled scene {name}: {path / f} is absent")
    return path


def scene_json(name: str) -> dict:
    return json.loads((scene_or_skip(name) / "scene.json").read_text())


def scene_camera(scene: dict, view: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c = scene["cameras"][view]
    return np.array(c["K"]), np.array(c["R"]), np.array(c["t"])
