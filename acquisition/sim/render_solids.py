"""Flat-shaded solids and textured planes drawn into an 8-bit camera image.

The rig's static parts (platform, sponge, clamps, screws, pins) are boxes, discs, spheres and
lines lit once by the lamp (``render_view.LAMP_POSITION_M``) with no sheen; textured surfaces
(the platform's print, the tissue) are planes warped into the image through their homography.
Points are in the stage frame (m); colours are BGR, albedo in [0, 1], pixels 0-255.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from acquisition.sim.render_view import (
    AMBIENT,
    DIFFUSE,
    DRAW_ONE,
    DRAW_SHIFT,
    LAMP_POSITION_M,
    PinholeView,
    fixed_point,
)

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
BGR = tuple[float, float, float]

#: The normal of level parts (stage +z); read-only, shared by every call.
_UP = np.array([0, 0, 1.0])
_UP.setflags(write=False)


def box_faces(lo: F64, hi: F64) -> list[tuple[F64, F64]]:
    """The faces of an axis-aligned box but its bottom, as (4 corners, outward normal)."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    quads = [
        ([[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], [0.0, 0.0, 1.0]),
        ([[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]], [0.0, -1.0, 0.0]),
        ([[x0, y1, z0], [x1, y1, z0], [x1, y1, z1], [x0, y1, z1]], [0.0, 1.0, 0.0]),
        ([[x0, y0, z0], [x0, y1, z0], [x0, y1, z1], [x0, y0, z1]], [-1.0, 0.0, 0.0]),
        ([[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]], [1.0, 0.0, 0.0]),
    ]
    return [(np.array(c, np.float64), np.array(n, np.float64)) for c, n in quads]


def flat_colour(albedo: BGR | F64, normal: F64, point: F64) -> F64:
    """The colour (BGR, 0-255) of a matte facet with unit ``normal`` at ``point``: ambient plus
    Lambert from the lamp."""
    to_lamp = LAMP_POSITION_M - point
    to_lamp = to_lamp / np.linalg.norm(to_lamp)
    lit = AMBIENT + DIFFUSE * max(float(np.dot(normal, to_lamp)), 0.0)
    out: F64 = np.clip(np.asarray(albedo, np.float64) * 255.0 * lit, 0.0, 255.0)
    return out


def _fixed_xy(p: F64) -> tuple[int, int]:
    return (round(p[0] * DRAW_ONE), round(p[1] * DRAW_ONE))


class Painter:
    """Draws shaded solids into an 8-bit image, and optionally their coverage into a mask."""

    def __init__(self, img: U8, view: PinholeView, mask: U8 | None = None) -> None:
        self.img = img
        self.view = view
        self.mask = mask

    def polygon(self, corners: F64, colour: F64) -> None:
        """The convex hull of ``corners`` (n, 3) filled with ``colour``, if wholly in front."""
        if float(self.view.to_camera(corners)[:, 2].min()) <= 0.0:
            return
        pts = cv2.convexHull(fixed_point(self.view.project(corners)))
        c = (float(colour[0]), float(colour[1]), float(colour[2]))
        cv2.fillConvexPoly(self.img, pts, c, cv2.LINE_AA, DRAW_SHIFT)
        if self.mask is not None:
            cv2.fillConvexPoly(self.mask, pts, 255, cv2.LINE_AA, DRAW_SHIFT)

    def box(self, lo: F64, hi: F64, albedo: BGR, top: bool = True) -> None:
        """The faces of the box ``lo``-``hi`` that face the camera (its top only if ``top``)."""
        eye = self.view.position_m
        faces = box_faces(lo, hi)
        visible = [
            (corners, normal)
            for corners, normal in faces
            if float(np.dot(normal, eye - corners.mean(axis=0))) > 0.0
        ]
        # Sides first, the top (if drawn) last: from above, the top is never behind a side.
        visible.sort(key=lambda f: float(f[1][2]))
        for corners, normal in visible:
            if normal[2] > 0 and not top:
                continue
            self.polygon(corners, flat_colour(albedo, normal, corners.mean(axis=0)))

    def disc(self, centre: F64, radius_m: float, albedo: BGR) -> None:
        """A flat, upward-facing disc (a 20-gon) of ``radius_m`` at ``centre``."""
        angles = np.linspace(0.0, 2 * np.pi, 20, endpoint=False)
        ring = centre + radius_m * np.stack(
            [np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1
        )
        self.polygon(ring, flat_colour(albedo, _UP, centre))

    def sphere(self, centre: F64, radius_m: float, albedo: BGR) -> None:
        """A ball of ``radius_m``: a shaded disc with a highlight toward the lamp."""
        cam = self.view.to_camera(centre[None, :])[0]
        if cam[2] <= 0.0:
            return
        c = self.view.project(centre[None, :])[0]
        r_px = self.view.focal_px * radius_m / float(cam[2])
        base = flat_colour(albedo, _UP, centre) * 0.8
        centre_fx = _fixed_xy(c)
        radius_fx = max(1, round(r_px * DRAW_ONE))
        cv2.circle(self.img, centre_fx, radius_fx, tuple(float(v) for v in base), -1, cv2.LINE_AA,
                   DRAW_SHIFT)  # fmt: skip
        to_lamp = LAMP_POSITION_M - centre
        hl = self.view.project((centre + radius_m * 0.5 * to_lamp / np.linalg.norm(to_lamp))[None])
        lighter = tuple(float(min(255.0, v * 1.35 + 40)) for v in base)
        cv2.circle(self.img, _fixed_xy(hl[0]), max(1, round(r_px * 0.45 * DRAW_ONE)), lighter, -1,
                   cv2.LINE_AA, DRAW_SHIFT)  # fmt: skip
        if self.mask is not None:
            cv2.circle(self.mask, centre_fx, radius_fx, 255, -1, cv2.LINE_AA, DRAW_SHIFT)

    def line(self, a: F64, b: F64, width_m: float, albedo: BGR) -> None:
        """A segment ``a``-``b`` of ``width_m`` (its width in pixels taken at ``a``)."""
        pa, pb = self.view.project(np.stack([a, b]))
        depth = float(self.view.to_camera(a[None, :])[0, 2])
        thickness = max(1, round(self.view.focal_px * width_m / max(depth, 1e-3)))
        colour = tuple(float(v) for v in flat_colour(albedo, _UP, a) * 0.9)
        cv2.line(self.img, _fixed_xy(pa), _fixed_xy(pb), colour, thickness, cv2.LINE_AA,
                 DRAW_SHIFT)  # fmt: skip


def warp_plane(
    texture: F32, view: PinholeView, z_m: float, x0_m: float, y0_m: float, texels_per_m: float
) -> tuple[F32, F32]:
    """Warp a texture lying on the plane z = ``z_m`` (texel (0, 0) at stage (x0, y0)) into the
    image; returns the warped texture and its coverage in [0, 1]."""
    to_stage = np.array(
        [
            [1.0 / texels_per_m, 0.0, x0_m + 0.5 / texels_per_m],
            [0.0, 1.0 / texels_per_m, y0_m + 0.5 / texels_per_m],
            [0.0, 0.0, 1.0],
        ]
    )
    homography = view.plane_homography(z_m) @ to_stage
    size = (view.width, view.height)
    warped = cv2.warpPerspective(
        texture, homography, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    ones = np.ones(texture.shape[:2], np.float32)
    coverage = cv2.warpPerspective(
        ones, homography, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
    )
    return warped.astype(np.float32), coverage.astype(np.float32)


def blend(img: U8, layer: F32, cover: F32) -> U8:
    """``layer`` over ``img`` where ``cover`` (0-1 per pixel) says it lies, rounded to 8 bits."""
    base = img.astype(np.float32)
    base += cover[..., None] * (layer - base)
    out: U8 = np.clip(base + 0.5, 0, 255).astype(np.uint8)
    return out
