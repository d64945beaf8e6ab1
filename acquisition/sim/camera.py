"""The simulated rig's camera: renders what a camera over the tissue stage would film.

The scene, in the stage frame (m): a dark drape; the grey 3D-printed platform on the force
sensor; the 125 × 72 mm silicone sheet (3 mm) on its sponge (10 mm), its short ends held by two
dark clamp bars with screws, and four coloured marker pins at the platform's corners; the
instrument (shaft, wrist, jaws) and its soft shadow. The tissue is a textured plane drawn
through its homography, warped where the tool presses or pulls it (``render_tissue``).

The camera: a pinhole (focal length 800 px at 960 × 540, scaled with the image size, square
pixels, principal point at the centre) 0.25 m from the tissue centre, looking down at 50° from
the robot's side (−x in the stage frame, where the RCM is), 20° off the robot's plane so that
the shaft crosses the view instead of hiding the contact. From there the whole area the
operator touches (the tissue but its outer 18 × 11 mm) fits the 300 × 300 crop, centred on it
(in L3, where the camera is closest, to within 2 px). The camera
moves with the robot base: in L1-L3 / R1-R3 by ``BASE_SHIFT_X_M`` in x, turning to keep the
tissue centred; in Z1-Z3 the stage drops by ``STAGE_DROP_M`` under a fixed camera (so the camera
is that much higher in the stage frame, looks the same way, and sees the tissue smaller and
lower in the image).

Lighting: one lamp 40° up on the +y side (``render_view.LAMP_POSITION_M``) plus ambient light,
so a dimple's walls light unevenly and the tool's shadow falls sideways, in view.

Everything static (the background, the lit tissue, the noise bank) is computed once, on the
first frame, and shared between cameras of the same view; ``render`` copies it, redraws the
deformed patch, the shadow and the tool, and adds blur (σ 0.7 px at 960 × 540), exposure
flicker (σ 1.2 %), vignetting and sensor noise (σ 2 grey levels, a window of a seeded noise
bank at an offset drawn per frame): a few milliseconds at 960 × 540.

The tissue texture is fixed per material (the same physical sample in every clip); ``seed``
only draws the sensor noise and flicker.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np
import numpy.typing as npt

from acquisition.sim.clip import SceneState
from acquisition.sim.errors import SimulationError
from acquisition.sim.render_tissue import Deformation, TissueLook, render_deformation
from acquisition.sim.render_tool import buried_pieces, draw_shadow, draw_tool, tool_pose
from acquisition.sim.render_view import (
    AMBIENT,
    DIFFUSE,
    LAMP_POSITION_M,
    PinholeView,
    look_at,
    rotation_to_quaternion_xyzw,
    shade,
)
from acquisition.sim.texture import (
    MASTER_TEXELS_PER_M,
    TISSUE_LENGTH_M,
    TISSUE_WIDTH_M,
    drape,
    platform_texture,
    tissue_albedo,
)
from schemas.conditions import BASE_SHIFT_X_M, STAGE_DROP_M, Configuration, Material, Tool
from schemas.session import CropBox, Pose

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

#: The reference image size the numbers below are given at.
REFERENCE_WIDTH = 960
REFERENCE_HEIGHT = 540
#: Focal length (px) at the reference size.
REFERENCE_FOCAL_PX = 800.0
#: Side (px) of the square tissue crop at the reference size (the study's 300 × 300).
REFERENCE_CROP_PX = 300
#: Half sides (m) of the tissue's central area the crop is centred on: where the operator
#: presses and pulls (the sheet less 18 mm at each end and 11 mm at each side, as the
#: simulated operator's reach); perspective makes it sit off the whole sheet's centre.
CROP_AREA_HALF_M = (TISSUE_LENGTH_M / 2 - 0.018, TISSUE_WIDTH_M / 2 - 0.011)
#: Camera placement in configuration C, about the tissue centre (m, rad). Azimuth is measured
#: in the stage's x-y plane from +x; π puts the camera on the robot's (−x) side.
CAMERA_DISTANCE_M = 0.25
CAMERA_ELEVATION_RAD = math.radians(50.0)
CAMERA_AZIMUTH_RAD = math.radians(180.0 + 20.0)

#: The rig's static parts (stage frame, m). The sponge and sheet share the tissue's footprint.
SHEET_THICKNESS_M = 0.003
SPONGE_THICKNESS_M = 0.010
PLATFORM_HALF_M = (0.082, 0.054)
PLATFORM_TOP_Z_M = -(SHEET_THICKNESS_M + SPONGE_THICKNESS_M)
PLATFORM_THICKNESS_M = 0.012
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
_SPONGE_BGR = (0.55, 0.78, 0.86)
_CLAMP_BGR = (0.34, 0.32, 0.30)
_SCREW_BGR = (0.72, 0.72, 0.70)
_PIN_BGR = ((0.10, 0.80, 0.90), (0.85, 0.45, 0.10), (0.15, 0.70, 0.20), (0.10, 0.15, 0.85))
#: Specular strength and exponent of the tissue's sheen, per material (M2 is glossier).
_SHEEN: dict[Material, tuple[float, float]] = {
    Material.M1: (0.20, 12.0),
    Material.M2: (0.28, 22.0),
}

#: Sensor model: noise σ (grey levels), blur σ at the reference size (px), flicker σ (gain),
#: and how much the corners darken (vignetting).
NOISE_SIGMA = 2.0
BLUR_SIGMA_PX = 0.7
FLICKER_SIGMA = 0.012
VIGNETTE = 0.22
#: Per clip: exposure and per-channel white balance (σ, relative).
EXPOSURE_SIGMA = 0.02
WHITE_BALANCE_SIGMA = 0.012
_NOISE_MARGIN = 32
#: The grade map's 255 stands for this gain, so exposure above 1 does not clip it.
_GRADE_HEADROOM = 1.15


def image_scale(width: int, height: int) -> float:
    """How the intrinsics scale from the reference 960 × 540 to ``width`` × ``height``."""
    return min(width / REFERENCE_WIDTH, height / REFERENCE_HEIGHT)


def camera_view(configuration: Configuration, width: int, height: int) -> PinholeView:
    """The pinhole view of ``configuration`` at ``width`` × ``height`` (stage frame)."""
    target = np.zeros(3)
    el, az = CAMERA_ELEVATION_RAD, CAMERA_AZIMUTH_RAD
    eye_c = CAMERA_DISTANCE_M * np.array(
        [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    )
    rotation_c = look_at(eye_c, target)
    shift = BASE_SHIFT_X_M[configuration]
    drop = STAGE_DROP_M[configuration]
    eye = eye_c + np.array([shift, 0.0, drop])
    # The base shift turns the camera to keep the tissue centred; a stage drop does not.
    rotation = look_at(eye, target) if shift != 0.0 else rotation_c
    return PinholeView(
        width=width,
        height=height,
        focal_px=REFERENCE_FOCAL_PX * image_scale(width, height),
        position_m=eye,
        rotation=rotation,
    )


def _tissue_corners(z_m: float = 0.0) -> F64:
    hx, hy = TISSUE_LENGTH_M / 2, TISSUE_WIDTH_M / 2
    return np.array([[-hx, -hy, z_m], [hx, -hy, z_m], [hx, hy, z_m], [-hx, hy, z_m]])


def tissue_crop_box(view: PinholeView) -> CropBox:
    """The square crop around the tissue: 300 px at 960 × 540 (scaled), centred on the box of
    the projected area the operator works in (``CROP_AREA_HALF_M``), moved inside the image
    where it would leave it."""
    side = max(1, min(round(REFERENCE_CROP_PX * image_scale(view.width, view.height)),
                      view.width, view.height))  # fmt: skip
    hx, hy = CROP_AREA_HALF_M
    area = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
    px = view.project(area)
    cx = 0.5 * (float(px[:, 0].min()) + float(px[:, 0].max()))
    cy = 0.5 * (float(px[:, 1].min()) + float(px[:, 1].max()))
    x = min(max(0, round(cx - side / 2)), view.width - side)
    y = min(max(0, round(cy - side / 2)), view.height - side)
    return CropBox(x=x, y=y, width=side, height=side)


def _box_faces(lo: F64, hi: F64) -> list[tuple[F64, F64]]:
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


def _fixed(px: F64) -> npt.NDArray[np.int32]:
    return np.round(px * 16.0).astype(np.int32).reshape(-1, 1, 2)


def _flat_colour(albedo: tuple[float, float, float] | F64, normal: F64, point: F64) -> F64:
    to_lamp = LAMP_POSITION_M - point
    to_lamp = to_lamp / np.linalg.norm(to_lamp)
    lit = AMBIENT + DIFFUSE * max(float(np.dot(normal, to_lamp)), 0.0)
    out: F64 = np.clip(np.asarray(albedo, np.float64) * 255.0 * lit, 0.0, 255.0)
    return out


class _Painter:
    """Draws shaded solids into an 8-bit image, and optionally their coverage into a mask."""

    def __init__(self, img: U8, view: PinholeView, mask: U8 | None = None) -> None:
        self.img = img
        self.view = view
        self.mask = mask

    def polygon(self, corners: F64, colour: F64) -> None:
        if float(self.view.to_camera(corners)[:, 2].min()) <= 0.0:
            return
        pts = cv2.convexHull(_fixed(self.view.project(corners)))
        c = (float(colour[0]), float(colour[1]), float(colour[2]))
        cv2.fillConvexPoly(self.img, pts, c, cv2.LINE_AA, 4)
        if self.mask is not None:
            cv2.fillConvexPoly(self.mask, pts, 255, cv2.LINE_AA, 4)

    def box(self, lo: F64, hi: F64, albedo: tuple[float, float, float], top: bool = True) -> None:
        eye = self.view.position_m
        faces = _box_faces(lo, hi)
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
            self.polygon(corners, _flat_colour(albedo, normal, corners.mean(axis=0)))

    def disc(self, centre: F64, radius_m: float, albedo: tuple[float, float, float]) -> None:
        angles = np.linspace(0.0, 2 * np.pi, 20, endpoint=False)
        ring = centre + radius_m * np.stack(
            [np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1
        )
        self.polygon(ring, _flat_colour(albedo, np.array([0, 0, 1.0]), centre))

    def sphere(self, centre: F64, radius_m: float, albedo: tuple[float, float, float]) -> None:
        cam = self.view.to_camera(centre[None, :])[0]
        if cam[2] <= 0.0:
            return
        c = self.view.project(centre[None, :])[0]
        r_px = self.view.focal_px * radius_m / float(cam[2])
        base = _flat_colour(albedo, np.array([0, 0, 1.0]), centre) * 0.8
        centre_fx = (round(c[0] * 16), round(c[1] * 16))
        cv2.circle(self.img, centre_fx, max(1, round(r_px * 16)), tuple(float(v) for v in base),
                   -1, cv2.LINE_AA, 4)  # fmt: skip
        to_lamp = LAMP_POSITION_M - centre
        hl = self.view.project((centre + radius_m * 0.5 * to_lamp / np.linalg.norm(to_lamp))[None])
        hl_fx = (round(hl[0, 0] * 16), round(hl[0, 1] * 16))
        lighter = tuple(float(min(255.0, v * 1.35 + 40)) for v in base)
        cv2.circle(self.img, hl_fx, max(1, round(r_px * 0.45 * 16)), lighter, -1, cv2.LINE_AA, 4)
        if self.mask is not None:
            cv2.circle(self.mask, centre_fx, max(1, round(r_px * 16)), 255, -1, cv2.LINE_AA, 4)

    def line(self, a: F64, b: F64, width_m: float, albedo: tuple[float, float, float]) -> None:
        pa, pb = self.view.project(np.stack([a, b]))
        depth = float(self.view.to_camera(a[None, :])[0, 2])
        thickness = max(1, round(self.view.focal_px * width_m / max(depth, 1e-3)))
        colour = tuple(float(v) for v in _flat_colour(albedo, np.array([0, 0, 1.0]), a) * 0.9)
        p0 = (round(pa[0] * 16), round(pa[1] * 16))
        p1 = (round(pb[0] * 16), round(pb[1] * 16))
        cv2.line(self.img, p0, p1, colour, thickness, cv2.LINE_AA, 4)


def _warp_plane(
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


def _static_albedo(material: Material, view: PinholeView) -> tuple[float, U8, F32]:
    """The tissue's albedo for this view: texels per metre, 8-bit albedo and its float copy.

    Texture scale: about 1.5 texels per image pixel where the tissue is nearest. 8-bit albedo:
    the deformed patch resamples it (4× less memory traffic than floats), and the static tissue
    is lit from the same quantised values so the two match.
    """
    nearest = float(np.min(np.linalg.norm(_tissue_corners() - view.position_m, axis=1)))
    texels_per_m = float(np.clip(1.5 * view.focal_px / nearest, 800.0, MASTER_TEXELS_PER_M))
    blurred = cv2.GaussianBlur(tissue_albedo(material, texels_per_m), (0, 0), 0.5)
    albedo_u8 = np.clip(np.asarray(blurred) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    albedo = albedo_u8.astype(np.float32) * np.float32(1.0 / 255.0)
    return texels_per_m, albedo_u8, albedo


def _blend(img: U8, layer: F32, cover: F32) -> U8:
    """``layer`` over ``img`` where ``cover`` (0-1 per pixel) says it lies, rounded to 8 bits."""
    base = img.astype(np.float32)
    base += cover[..., None] * (layer - base)
    out: U8 = np.clip(base + 0.5, 0, 255).astype(np.uint8)
    return out


def _paint_platform(view: PinholeView, texels_per_m: float) -> U8:
    """The drape and the platform (plain sides, printed top) under the tissue."""
    img = (drape(view.height, view.width) * 255.0).astype(np.uint8)
    paint = _Painter(img, view)
    px_half, py_half = PLATFORM_HALF_M
    lo = np.array([-px_half, -py_half, PLATFORM_TOP_Z_M - PLATFORM_THICKNESS_M])
    hi = np.array([px_half, py_half, PLATFORM_TOP_Z_M])
    paint.box(lo, hi, (0.50, 0.50, 0.49), top=False)
    plat_tpm = texels_per_m / 2.0
    plat_tex = platform_texture(
        max(8, round(2 * py_half * plat_tpm)), max(8, round(2 * px_half * plat_tpm)), plat_tpm
    )
    plat_lit = plat_tex * (
        255.0 * _flat_colour((1.0, 1.0, 1.0), np.array([0, 0, 1.0]), np.zeros(3)) / 255.0
    ).astype(np.float32)
    warped, cover = _warp_plane(plat_lit, view, PLATFORM_TOP_Z_M, -px_half, -py_half, plat_tpm)
    return _blend(img, warped, cover)


def _paint_sheet_sides(img: U8, view: PinholeView, albedo: F32) -> None:
    """The sponge and the sheet's edges, and each clamp's legs down to the platform beyond the
    sheet's end and beside its long edges (the tissue top, drawn next, hides them where they lie
    behind the sheet); drawn into ``img``."""
    paint = _Painter(img, view)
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
    return _warp_plane(lit.astype(np.float32), view, 0.0, -hx, -hy, texels_per_m)


def _paint_clamps_and_pins(img: U8, view: PinholeView) -> U8:
    """The clamps' bars on the sheet's ends, their screws, and the pins, over everything, drawn
    into ``img``; returns their coverage (uint8, 255 = covered), which hides the tissue."""
    occluded = np.zeros((view.height, view.width), np.uint8)
    paint = _Painter(img, view, occluded)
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
            paint.line(centre - slot, centre + slot, 0.0005, (0.25, 0.25, 0.25))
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
        paint.line(foot, head, 0.0007, (0.75, 0.75, 0.75))
        paint.sphere(head, PIN_HEAD_RADIUS_M, _PIN_BGR[k])
    return occluded


class _Static:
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
        img = _blend(img, top, top_cover)
        occluded = _paint_clamps_and_pins(img, view)
        self.bgr: U8 = img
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
def _static_scene(
    configuration: Configuration, material: Material, width: int, height: int
) -> _Static:
    return _Static(configuration, material, width, height)


@lru_cache(maxsize=8)
def _sensor(width: int, height: int, seed: int) -> tuple[U8, U8, U8]:
    """The sensor of one clip: its noise bank and its grade.

    Noise: larger than the image (positive and negative parts, uint8); each frame adds a window
    of it at an offset drawn from its seed, so noise costs no random draws per pixel. Grade:
    per-pixel gain (uint8, 255 = ``_GRADE_HEADROOM``) of the vignetting times this clip's
    exposure and white balance, which vary a little from session to session as on a real rig.
    """
    rng = np.random.default_rng([seed, 0x5E45])
    shape = (height + _NOISE_MARGIN, width + _NOISE_MARGIN, 3)
    noise = np.rint(rng.standard_normal(shape, dtype=np.float32) * NOISE_SIGMA)
    pos = np.clip(noise, 0, 255).astype(np.uint8)
    neg = np.clip(-noise, 0, 255).astype(np.uint8)
    exposure = 1.0 + float(np.clip(rng.normal(0.0, EXPOSURE_SIGMA), -0.06, 0.06))
    balance = 1.0 + np.clip(rng.normal(0.0, WHITE_BALANCE_SIGMA, 3), -0.04, 0.04)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = ((xx - (width - 1) / 2) ** 2 + (yy - (height - 1) / 2) ** 2) / (
        ((width - 1) / 2) ** 2 + ((height - 1) / 2) ** 2
    )
    vignette = 1.0 - VIGNETTE * r2
    gains = (255.0 * exposure / _GRADE_HEADROOM) * balance.astype(np.float32)
    grade = np.clip(vignette[..., None] * gains[None, None, :] + 0.5, 0, 255).astype(np.uint8)
    for arr in (pos, neg, grade):
        arr.setflags(write=False)
    return pos, neg, grade


class SimCamera:
    """The rig's camera for one clip's configuration, material and tool.

    ``render(scene, frame_index)`` is deterministic in (constructor arguments, scene,
    frame_index): its noise and flicker are drawn from ``seed`` and ``frame_index``.
    """

    focal_px: float
    """Pinhole focal length, pixels (800 at 960 × 540, scaled with the image size)."""
    pose: Pose
    """The camera's optical frame (x right, y down, z forward) in the stage frame."""
    crop_box: CropBox
    """The tissue's square box in the image (300 × 300 at 960 × 540, scaled)."""

    def __init__(
        self,
        configuration: Configuration,
        material: Material,
        tool: Tool,
        width: int,
        height: int,
        seed: int,
    ) -> None:
        if width < 16 or height < 16:
            raise SimulationError(f"camera image {width}x{height}: both sides must be ≥ 16 px")
        self.configuration = Configuration(configuration)
        self.material = Material(material)
        self.tool = Tool(tool)
        self.width = int(width)
        self.height = int(height)
        self.seed = int(seed) & 0xFFFF_FFFF_FFFF_FFFF
        self.view = camera_view(self.configuration, self.width, self.height)
        self.focal_px = float(self.view.focal_px)
        self.pose = Pose(
            position_m=[float(v) for v in self.view.position_m],
            orientation_xyzw=rotation_to_quaternion_xyzw(self.view.rotation),
        )
        self.crop_box = tissue_crop_box(self.view)
        scale = image_scale(self.width, self.height)
        self._blur_sigma = BLUR_SIGMA_PX * scale if BLUR_SIGMA_PX * scale >= 0.3 else 0.0

    @property
    def intrinsics(self) -> F64:
        """The 3×3 camera matrix K (pixel centres at whole numbers)."""
        return self.view.intrinsics

    def project(self, points_m: F64) -> F64:
        """Pixel coordinates (..., 2) of stage-frame points (..., 3)."""
        return self.view.project(np.asarray(points_m, np.float64))

    def render(self, scene: SceneState, frame_index: int) -> U8:
        """The camera frame of ``scene``: (height, width, 3) uint8, BGR."""
        if scene.tool != self.tool or scene.material != self.material:
            raise SimulationError(
                f"camera for {self.material}/{self.tool} asked to render a scene of "
                f"{scene.material}/{scene.tool}"
            )
        # The static scene and noise bank are built on the first frame (and shared, cached,
        # by cameras of the same view), so a camera asked only for its geometry costs nothing.
        static = _static_scene(self.configuration, self.material, self.width, self.height)
        noise_pos, noise_neg, grade = _sensor(self.width, self.height, self.seed)
        frame = static.bgr.copy()
        deformation = Deformation.from_scene(scene)
        if deformation is not None:
            render_deformation(frame, self.view, static.look, deformation)
        tool = tool_pose(scene)
        draw_shadow(frame, self.view, tool)
        buried = None
        if deformation is not None:
            buried = buried_pieces(tool, deformation.surface_height)
        draw_tool(frame, self.view, tool, buried)
        if self._blur_sigma > 0.0:
            frame = np.asarray(cv2.GaussianBlur(frame, (3, 3), self._blur_sigma), np.uint8)
        rng = np.random.default_rng([self.seed, int(frame_index) & 0xFFFF_FFFF_FFFF_FFFF])
        gain = 1.0 + float(np.clip(rng.normal(0.0, FLICKER_SIGMA), -3 * FLICKER_SIGMA,
                                   3 * FLICKER_SIGMA))  # fmt: skip
        lit = cv2.multiply(frame, grade, scale=gain * _GRADE_HEADROOM / 255.0)
        ox, oy = (int(v) for v in rng.integers(0, _NOISE_MARGIN + 1, 2))
        win = np.s_[oy : oy + self.height, ox : ox + self.width]
        noisy = cv2.subtract(cv2.add(lit, noise_pos[win]), noise_neg[win])
        out: U8 = np.asarray(noisy, np.uint8)
        return out
