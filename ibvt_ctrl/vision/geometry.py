"""Image geometry of the spherical target and of radial lens distortion (numpy only).

Image points are in pixels relative to the principal point, x right, y down; ``lam_px`` is
λ in pixels. A sphere of radius R whose centre is seen at angle θ from the optical axis
and at distance d is, in the image, the section of its tangent cone (half-angle α,
``sin α = R/d``) by the image plane: an ellipse whose major axis is radial, with

* centre at radius ``ρ_c = λ sin 2θ / (cos 2θ + cos 2α)`` (outward of ``λ tan θ``, the
  image of the sphere's centre, by about ``λ tan θ · α²/cos²θ``);
* semi-axes ``a = λ sin α cos α / (cos²θ − sin²α)`` (radial) and
  ``b = λ sin α / √(cos²θ − sin²α)``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["distort", "undistort", "distortion_area_factor", "sphere_image",
           "sphere_centre_from_centroid"]


def distort(s_px, k1: float, lam_px: float) -> np.ndarray:
    """Distorted image points ``x_d = x_u (1 + k1 r²)``, ``r = |x_u|/λ`` [px] (…, 2)."""
    s = np.asarray(s_px, dtype=float)
    if k1 == 0.0:
        return s.copy()
    r2 = np.sum(s * s, axis=-1, keepdims=True) / lam_px**2
    return s * (1.0 + k1 * r2)


def undistort(s_px, k1: float, lam_px: float, iterations: int = 6) -> np.ndarray:
    """Inverse of :func:`distort` [px] (…, 2): Newton's method on the normalised radius,
    ``r + k1 r³ = r_d`` from ``r = r_d`` (for ``|k1| <= 0.5`` over a 512-px image, 6
    iterations leave < 1e-9 px)."""
    d = np.asarray(s_px, dtype=float)
    if k1 == 0.0:
        return d.copy()
    rd = np.sqrt(np.sum(d * d, axis=-1, keepdims=True)) / lam_px
    r = rd.copy()
    for _ in range(iterations):
        r = r - (r + k1 * r**3 - rd) / (1.0 + 3.0 * k1 * r * r)
    return d / (1.0 + k1 * r * r)


def distortion_area_factor(s_px, k1: float, lam_px: float) -> float:
    """Local area magnification of the distortion at the undistorted point ``s_px``:
    ``(1 + k1 r²)(1 + 3 k1 r²)``."""
    s = np.asarray(s_px, dtype=float)
    r2 = float(s @ s) / lam_px**2
    return (1.0 + k1 * r2) * (1.0 + 3.0 * k1 * r2)


def _sphere_angles(s_px, Z, radius_m, lam_px):
    s = np.asarray(s_px, dtype=float)
    u = float(np.hypot(s[0], s[1])) / lam_px            # tan θ
    d = Z * np.sqrt(1.0 + u * u)
    sin_a = radius_m / d
    return u, sin_a


def sphere_image(s_px, Z: float, radius_m: float, lam_px: float) -> dict:
    """The ellipse that is the image of a sphere of radius ``radius_m`` [m] whose centre
    projects to ``s_px`` [px] at depth ``Z`` [m] (undistorted).

    Returns
    -------
    dict
        ``centre`` (2,) [px] the ellipse centre (= the centroid of the sphere's image);
        ``offset`` (2,) [px] centre minus ``s_px``; ``a``, ``b`` the radial and
        tangential semi-axes [px]; ``area`` [px²].
    """
    s = np.asarray(s_px, dtype=float)
    u, sin_a = _sphere_angles(s, Z, radius_m, lam_px)
    cos2t = 1.0 / (1.0 + u * u)
    sin2_a = sin_a * sin_a
    den = cos2t - sin2_a
    if not (0.0 < sin_a < 1.0) or den <= 0.0:
        raise ValueError(f"sphere of radius {radius_m} m at depth {Z} m and image point "
                         f"{s.tolist()} px has no bounded image")
    cos_a = np.sqrt(1.0 - sin2_a)
    a = lam_px * sin_a * cos_a / den
    b = lam_px * sin_a / np.sqrt(den)
    # ρ_c = λ sin2θ/(cos2θ + cos2α) = λ u / (cos²α − u² sin²α) · … written with tanθ = u:
    rho_c = lam_px * 2.0 * u / ((1.0 - u * u) + (1.0 - 2.0 * sin2_a) * (1.0 + u * u))
    rho = np.hypot(s[0], s[1])
    centre = s * (rho_c / rho) if rho > 0.0 else s.copy()
    return {"centre": centre, "offset": centre - s, "a": float(a), "b": float(b),
            "area": float(np.pi * a * b)}


def sphere_centre_from_centroid(c_px, radius_m: float, lam_px: float, height_m: float,
                                iterations: int = 4) -> np.ndarray:
    """The image of the sphere's centre [px] from the centre of its image ``c_px`` [px]
    (undistorted), the depth taken from the row (``Z = λh/y``): inverts
    :func:`sphere_image`'s centre, ``tan θ = 2q cos²α / (1 + √(1 + 4q² sin²α cos²α))``
    with ``q = ρ_c/λ``, iterated with α from the current depth. Needs ``c_px[1] > 0``."""
    c = np.asarray(c_px, dtype=float)
    rho_c = float(np.hypot(c[0], c[1]))
    if rho_c == 0.0 or c[1] <= 0.0:
        return c.copy()
    q = rho_c / lam_px
    u = q
    for _ in range(iterations):
        y = c[1] * u / q
        Z = lam_px * height_m / y
        d = Z * np.sqrt(1.0 + u * u)
        sin2_a = min((radius_m / d) ** 2, 0.99)
        cos2_a = 1.0 - sin2_a
        u = 2.0 * q * cos2_a / (1.0 + np.sqrt(1.0 + 4.0 * q * q * sin2_a * cos2_a))
    return c * (u / q)
