"""The still part of the simulated camera's picture: the rig as it stands without the tool.

The scene, in the stage frame (m): a dark drape; the grey 3D-printed platform on the force
sensor; the 125 × 72 mm silicone sheet (3 mm) on its sponge (10 mm), its short ends held by two
dark clamp bars with screws, and four coloured marker pins at the platform's corners. The flat
tissue top is lit in texture space with the same formula as the deformed patch
(``render_view.shade``), so the two join without a seam.

``static_scene`` builds it once per view (configuration, material, image size) and caches it
read-only, for every camera of that view to copy.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
import numpy.typing as npt

from acquisition.sim.camera_placement import camera_view
from acquisition.sim.render_solids import Painter, blend, flat_colour, warp_plane
from acquisition.sim.render_tissue import TissueLook
from acquisition.sim.render_view import PinholeView, rectangle_corners, shade
from acquisition.sim.rig import (
    PLATFORM_THICKNESS_M,
    SHEET_THICKNESS_M,
    SPONGE_THICKNESS_M,
    TISSUE_LENGTH_M,
    TISSUE_WIDTH_M,
)
from acquisition.sim.texture import (
    MASTER_TEXELS_PER_M,
    drape,
    platform_texture,
    tissue_albedo,
)
from schemas.conditions import Configuration, Material

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

#: The rig's static parts (stage frame, m). The sponge and sheet share the tissue's footprint.
PLATFORM_HALF_M = (0.082, 0.054)
PLATFORM_TOP_Z_M = -(SHEET_THICKNESS_M + SPONGE_THICKNESS_M)
CLAMP_X_M = (0.0565, 0.0685)
"""Inner and outer x of each clamp bar (mirrored about x = 0); the bar covers the sheet's end."""
CLAMP_HALF_Y_M = 0.046
CLAMP_TOP_Z_M = 0.003
SCREW_Y_M = 0.030
SCREW_RADIUS_M = 0.0024
PIN_XY_M = (0.073, 0.046)
PIN_HEAD_RADIUS_M = 0.0026
PIN_HEIGHT_M = 0.009

#: Surface colours (BGR albedo in [0, 1]).
_PLATFORM_SIDE_BGR = (0.50, 0.50, 0.49)
_SPONGE_BGR = (0.55, 0.78, 0.86)
_CLAMP_BGR = (0.34, 0.32, 0.30)
_SCREW_BGR = (0.72, 0.72, 0.70)
_SCREW_SLOT_BGR = (0.25, 0.25, 0.25)
_PIN_STEM_BGR = (0.75, 0.75, 0.75)
_PIN_BGR = ((0.10, 0.80, 0.90), (0.85, 0.45, 0.10), (0.15, 0.70, 0.20), (0.10, 0.15, 0.85))
#: Specular strength and exponent of the tissue's sheen, per material (M2 is glossier).
_SHEEN: dict[Material, tuple[float, float]] = {
    Material.M1: (0.20, 12.0),
    Material.M2: (0.28, 22.0),
}


def _static_albedo(material: Material, view: PinholeView) -> tuple[float, U8, F32]:
    """The tissue's albedo for this view: texels per metre, 8-bit albedo and its float copy.

    Texture scale: about 1.5 texels per image pixel where the tissue is nearest. 8-bit albedo:
    the deformed patch resamples it (4× less memory traffic than floats), and the static tissue
    is lit from the same quantised values so the two match.
    """
    corners = rectangle_corners(TISSUE_LENGTH_M / 2, TISSUE_WIDTH_M / 2)
    nearest = float(np.min(np.linalg.norm(corners - view.position_m, axis=1)))
    texels_per_m = float(np.clip(1.5 * view.focal_px / nearest, 800.0, MASTER_TEXELS_PER_M))
    blurred = cv2.GaussianBlur(tissue_albedo(material, texels_per_m), (0, 0), 0.5)
    albedo_u8 = np.clip(np.asarray(blurred) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    albedo = albedo_u8.astype(np.float32) * np.float32(1.0 / 255.0)
    return texels_per_m, albedo_u8, albedo


def _paint_platform(view: PinholeView, texels_per_m: float) -> U8:
    """The drape and the platform (plain sides, printed top) under the tissue."""
    img = (drape(view.height, view.width) * 255.0).astype(np.uint8)
    paint = Painter(img, view)
    px_half, py_half = PLATFORM_HALF_M
    lo = np.array([-px_half, -py_half, PLATFORM_TOP_Z_M - PLATFORM_THICKNESS_M])
    hi = np.array([px_half, py_half, PLATFORM_TOP_Z_M])
    paint.box(lo, hi, _PLATFORM_SIDE_BGR, top=False)
    plat_tpm = texels_per_m / 2.0
    plat_tex = platform_texture(
        max(8, round(2 * py_half * plat_tpm)), max(8, round(2 * px_half * plat_tpm)), plat_tpm
    )
    plat_lit = plat_tex * (
        255.0 * flat_colour((1.0, 1.0, 1.0), np.array([0, 0, 1.0]), np.zeros(3)) / 255.0
    ).astype(np.float32)
    warped, cover = warp_plane(plat_lit, view, PLATFORM_TOP_Z_M, -px_half, -py_half, plat_tpm)
    return blend(img, warped, cover)


def _paint_sheet_sides(img: U8, view: PinholeView, albedo: F32) -> None:
    """The sponge and the sheet's edges, and each clamp's legs down to the platform beyond the
    sheet's end and beside its long edges (the tissue top, drawn next, hides them where they lie
    behind the sheet); drawn into ``img``."""
    paint = Painter(img, view)
    hx, hy = TISSUE_LENGTH_M / 2, TISSUE_WIDTH_M / 2
    paint.box(
        np.array([-hx, -hy, PLATFORM_TOP_Z_M]),
        np.array([hx, hy, -SHEET_THICKNESS_M]),
        _SPONGE_BGR,
        top=False,
    )
    edge_albedo = tuple(float(v) * 0.85 for v in albedo.reshape(-1, 3).mean(axis=0))
    paint.box(
        np.array([-hx, -hy, -SHEET_THICKNESS_M]),
        np.array([hx, hy, 0.0]),
        (edge_albedo[0], edge_albedo[1], edge_albedo[2]),
        top=False,
    )
    for sign in (-1.0, 1.0):
        xs = sorted((sign * hx, sign * CLAMP_X_M[1]))
        bar = sorted((sign * CLAMP_X_M[0], sign * CLAMP_X_M[1]))
        legs = [(xs, (-CLAMP_HALF_Y_M, CLAMP_HALF_Y_M))] + [
            (bar, tuple(sorted((sy * hy, sy * CLAMP_HALF_Y_M)))) for sy in (-1.0, 1.0)
        ]
        for (lx0, lx1), (ly0, ly1) in legs:
            paint.box(
                np.array([lx0, ly0, PLATFORM_TOP_Z_M]),
                np.array([lx1, ly1, 0.0]),
                _CLAMP_BGR,
                top=False,
            )


def _lit_tissue_top(
    view: PinholeView, albedo: F32, texels_per_m: float, specular: float, shininess: float
) -> tuple[F32, F32]:
    """The flat tissue top, lit in texture space then warped into the image: its colour
    (float BGR, 0-255) and its coverage (0-1)."""
    hx, hy = TISSUE_LENGTH_M / 2, TISSUE_WIDTH_M / 2
    rows, cols = albedo.shape[:2]
    tx = (np.arange(cols) + 0.5) / texels_per_m - hx
    ty = (np.arange(rows) + 0.5) / texels_per_m - hy
    gx, gy = np.meshgrid(tx, ty)
    points = np.stack([gx, gy, np.zeros_like(gx)], axis=-1)
    normals = np.zeros_like(points)
    normals[..., 2] = 1.0
    diffuse, spec = shade(points, normals, view.position_m, specular, shininess)
    lit = albedo * (255.0 * diffuse)[..., None].astype(np.float32)
    lit += (255.0 * spec)[..., None].astype(np.float32)
    return warp_plane(lit.astype(np.float32), view, 0.0, -hx, -hy, texels_per_m)


def _paint_clamps_and_pins(img: U8, view: PinholeView) -> U8:
    """The clamps' bars on the sheet's ends, their screws, and the pins, over everything, drawn
    into ``img``; returns their coverage (uint8, 255 = covered), which hides the tissue."""
    occluded = np.zeros((view.height, view.width), np.uint8)
    paint = Painter(img, view, occluded)
    for sign in (-1.0, 1.0):
        xs = sorted((sign * CLAMP_X_M[0], sign * CLAMP_X_M[1]))
        paint.box(
            np.array([xs[0], -CLAMP_HALF_Y_M, 0.0]),
            np.array([xs[1], CLAMP_HALF_Y_M, CLAMP_TOP_Z_M]),
            _CLAMP_BGR,
        )
        for sy in (-SCREW_Y_M, SCREW_Y_M):
            centre = np.array([sign * 0.5 * sum(CLAMP_X_M), sy, CLAMP_TOP_Z_M + 1e-4])
            paint.disc(centre, SCREW_RADIUS_M, _SCREW_BGR)
            slot = np.array([SCREW_RADIUS_M * 0.8, SCREW_RADIUS_M * 0.3, 0.0])
            paint.line(centre - slot, centre + slot, 0.0005, _SCREW_SLOT_BGR)
    pin_order = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    pins = sorted(
        enumerate(pin_order),
        key=lambda p: (
            -float(
                np.linalg.norm(
                    np.array([p[1][0] * PIN_XY_M[0], p[1][1] * PIN_XY_M[1], 0]) - view.position_m
                )
            )
        ),
    )
    for k, (sx, sy) in pins:
        foot = np.array([sx * PIN_XY_M[0], sy * PIN_XY_M[1], PLATFORM_TOP_Z_M])
        head = foot + np.array([0.0, 0.0, PIN_HEIGHT_M])
        paint.line(foot, head, 0.0007, _PIN_STEM_BGR)
        paint.sphere(head, PIN_HEAD_RADIUS_M, _PIN_BGR[k])
    return occluded


class StaticScene:
    """The parts of a view that never change: background, lit tissue, its visibility."""

    def __init__(self, configuration: Configuration, material: Material, width: int, height: int):
        view = camera_view(configuration, width, height)
        self.view = view
        texels_per_m, albedo_u8, albedo = _static_albedo(material, view)
        self.texels_per_m = texels_per_m
        specular, shininess = _SHEEN[material]
        img = _paint_platform(view, texels_per_m)
        _paint_sheet_sides(img, view, albedo)
        top, top_cover = _lit_tissue_top(view, albedo, texels_per_m, specular, shininess)
        img = blend(img, top, top_cover)
        occluded = _paint_clamps_and_pins(img, view)
        self.bgr: U8 = img
        """The picture without the tool: (height, width, 3) uint8 BGR, read-only."""
        visible = top_cover * (1.0 - occluded.astype(np.float32) / 255.0)
        self.look = TissueLook(
            albedo=albedo_u8,
            texels_per_m=texels_per_m,
            top=top,
            visible=visible.astype(np.float32),
            specular=specular,
            shininess=shininess,
        )
        for arr in (self.bgr, albedo_u8, top, visible):
            arr.setflags(write=False)


@lru_cache(maxsize=4)
def static_scene(
    configuration: Configuration, material: Material, width: int, height: int
) -> StaticScene:
    """The static scene of one view, built on first use and shared (cached, read-only)."""
    return StaticScene(configuration, material, width, height)
