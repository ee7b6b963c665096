"""The oriented projective frame of one view, in which planes, objects and the light live.

For a view ("own", with the other view "other") and the base plane 0 with
homography ``H`` (own -> other) and epipole ``e_other`` (image of the own camera
centre in the other view), every scene point is the 4-vector

    X = (x_own, y_own, 1, gamma),   x_other ~ H x_own + gamma e_other,

where ``gamma`` is the relative affine structure (docs/geometry.md §2, with ``c = -gamma``).
This is a projective reconstruction with ``P_own = [I | 0]`` and
``P_other = [H | e_other]``; nothing metric is recovered. In it:

- the own camera centre is ``(0, 0, 0, 1)``; the other camera centre is
  ``(e_own, 1)`` with ``e_own = -H^-1 e_other`` (the null vector of ``P_other``);
- plane 0 is ``gamma = 0``; plane k is ``gamma = v_k . x`` (docs/geometry.md §5's
  ``H_k ~ H + e v_k^T``), i.e. the 4-vector ``(-v_k, 1)``;
- the light point ``L(mu) = C_A + mu (C_B - C_A)`` is
  ``(1 - mu) C_own + mu rho C_other`` with ``rho = h_other / h_own`` measured from
  plane 0. ``rho`` is the one affine quantity two uncalibrated views cannot give;
  it only sets how light points are spaced along the segment.

Orientation: with ``H`` mapping visible plane points to positive ``w`` and
``e_other`` signed so that objects stand on the cameras' side of their planes,
these 4-vectors are positive multiples of the metric ones (``(X, 1) / Z_own``),
so signs of determinants are signs in 3D. That is what lets the visibility test
tell a real shadow from a projection through the plane or behind the light.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .projective import homogeneous

__all__ = ["ViewFrame", "lift_plane_points"]


@dataclass(frozen=True)
class ViewFrame:
    """One view's projective frame (see the module docstring).

    Attributes:
        H: (3, 3) base-plane homography own -> other, oriented.
        e_other: (3,) epipole in the other view (own camera centre), oriented.
        e_own: (3,) epipole in this view (other camera centre), ``-H^-1 e_other``.
        plane_v: (K, 3) ``v_k`` of each plane; row 0 is zero.
        rho: ``h_other / h_own`` for plane 0.
    """

    H: np.ndarray
    e_other: np.ndarray
    e_own: np.ndarray
    plane_v: np.ndarray
    rho: float

    @property
    def camera_own(self) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, 1.0])

    @property
    def camera_other(self) -> np.ndarray:
        return np.append(self.e_own, 1.0)

    def plane_vector(self, k: int) -> np.ndarray:
        """(4,) plane k as a covector: ``plane_vector(k) . X`` is its ``gamma_k``."""
        return np.append(-self.plane_v[k], 1.0)

    def light_endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` with ``L(mu) = (1 - mu) A + mu B``: A is the own camera, B the other, weighted by rho."""
        return self.camera_own, self.rho * self.camera_other

    def light(self, mu: np.ndarray | float) -> np.ndarray:
        """(..., 4) light points for parameters ``mu`` (0 at the own camera, 1 at the other)."""
        mu = np.asarray(mu, dtype=np.float64)[..., None]
        a, b = self.light_endpoints()
        return (1.0 - mu) * a + mu * b

    def plane_height_ratio(self, k: int) -> float:
        """``h_other / h_own`` measured from plane k: ``rho (1 - v_k . e_own)`` (docs/geometry.md §5)."""
        return float(self.rho * (self.plane_vector(k) @ self.camera_other))


def lift_plane_points(frame: ViewFrame, k: int, x_own: np.ndarray) -> np.ndarray:
    """Scene points of plane k seen at own-view pixels (N, 2): ``(x, y, 1, v_k . x)``, (N, 4)."""
    xh = homogeneous(x_own)
    return np.concatenate([xh, (xh @ frame.plane_v[k])[:, None]], axis=1)
