"""What the instrument and its shadow put in each frame, worked out for many frames at once.

``plan_tool`` takes the poses of ``n`` frames (``render_tool.tool_poses``) and computes, with a
few numpy operations over all of them, every polygon that drawing a frame needs: the shaft's,
collar's and wrist's strips (fixed-point vertices and lit colours), the jaw pieces and their
colours, the painter's order of the parts, the fenestrae, and the shadow's polygons cast on the
plane z = 0. Drawing a frame (``render_tool_draw``) is then only OpenCV's fill calls, so a clip's
frames cost a few hundred microseconds of Python each instead of milliseconds.

Stage frame (m); pixel coordinates as ``render_view`` (fixed point with ``DRAW_SHIFT`` bits).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from acquisition.sim.render_tool import (
    COLLAR_LENGTH_M,
    FILL,
    LAMP_SIZE_M,
    SHAFT_LENGTH_M,
    ToolPose,
    dot_rows,
    unit_rows,
)
from acquisition.sim.render_view import DRAW_ONE, LAMP_POSITION_M, NEAR_M, PinholeView

F64 = npt.NDArray[np.float64]
I32 = npt.NDArray[np.int32]
Bools = npt.NDArray[np.bool_]

#: Colours (BGR, 0-255): a black anodised shaft, a steel wrist and steel jaws.
SHAFT_BGR = np.array([52.0, 50.0, 48.0])
STEEL_BGR = np.array([172.0, 170.0, 165.0])
JAW_BGR = np.array([176.0, 174.0, 170.0])
#: Codes of the non-jaw parts in ``ToolPlan.order`` (jaw pieces are 0 .. pieces - 1).
WRIST = -1
SHAFT = -2


def lit(
    colour: F64,
    normals: F64,
    point: F64,
    eye: F64,
    specular: float,
    shininess: float,
    ambient: float,
    axis: F64 | None = None,
) -> F64:
    """Colours (n, k, 3) of facets with unit ``normals`` (n, k, 3) near ``point`` (n, 3):
    Lambert + Blinn.

    Besides the lamp, the room's light comes from about where the camera is (a fill light of
    ``FILL`` strength), so the instrument's side that faces the camera is never black. For a
    cylinder along ``axis`` (n, 3) a highlight uses its half vector's part across the axis, so
    that a shaft shows its highlight as a line along its length, as a real one does.
    """
    to_lamp = unit_rows(LAMP_POSITION_M - point)
    to_eye = unit_rows(eye - point)
    directions, gains = [to_lamp, to_eye], []
    for light in (to_lamp, to_eye):
        half = unit_rows(light + to_eye)
        gain = np.ones(point.shape[0])
        if axis is not None:
            across = half - dot_rows(half, axis)[:, None] * axis
            gain = dot_rows(across, across)
            half = unit_rows(across)
        directions.append(half)
        gains.append(gain)
    # One product for the four directions: lamp, eye, and the two half vectors.
    dots = np.clip(normals @ np.stack(directions, axis=2), 0.0, 1.0)  # (n, k, 4)
    diffuse = ambient + 0.78 * dots[..., 0] + FILL * dots[..., 1]
    lobes = dots[..., 2:] ** shininess
    spec = specular * (gains[0][:, None] * lobes[..., 0] + FILL * gains[1][:, None] * lobes[..., 1])
    out: F64 = np.clip(colour * diffuse[..., None] + 255.0 * spec[..., None], 0, 255)
    return out


def fixed(px: F64) -> I32:
    """Pixel coordinates (..., 2) as fixed-point ints (..., 2)."""
    return np.round(px * DRAW_ONE).astype(np.int32)


@lru_cache(maxsize=16)
def _strip_angles(strips: int) -> tuple[F64, F64, F64]:
    """(sin, cos) of each strip's two edges (padded by 15 % of a strip so neighbours overlap)
    and of its middle, as (strips, 2) arrays, for a half cylinder from −90° to 90°."""
    edges = np.linspace(-np.pi / 2, np.pi / 2, strips + 1)
    pad = 0.15 * (edges[1] - edges[0])
    t0 = np.maximum(edges[:-1] - pad, -np.pi / 2)
    t1 = np.minimum(edges[1:] + pad, np.pi / 2)
    tm = 0.5 * (edges[:-1] + edges[1:])
    out = tuple(np.stack([np.sin(t), np.cos(t)], axis=1) for t in (t0, t1, tm))
    for arr in out:
        arr.setflags(write=False)
    return out[0], out[1], out[2]


@dataclass(frozen=True)
class Cylinder:
    """One shaded cylinder in ``n`` frames: strips facing the camera, and two rims."""

    drawn: Bools
    """(n,) whether any of it is in front of the camera."""
    strips: I32
    """(n, strips, 4, 1, 2) each strip's quad, fixed point."""
    colours: F64
    """(n, strips, 3) each strip's colour (BGR, 0-255)."""
    rims: I32
    """(n, 4, 2) the silhouette's two edges (start, end, start, end), fixed point."""


def plan_cylinder(
    view: PinholeView,
    a: F64,
    b: F64,
    radius_m: float,
    colour: F64,
    specular: float,
    strips: int,
    ambient: float,
) -> Cylinder:
    """The cylinder from ``a`` to ``b`` (n, 3), cut where it comes nearer the camera than
    ``NEAR_M`` plus its radius."""
    forward = view.rotation[:, 2]
    za, zb = (a - view.position_m) @ forward, (b - view.position_m) @ forward
    near = NEAR_M + radius_m
    a_in, b_in = za >= near, zb >= near
    with np.errstate(divide="ignore", invalid="ignore"):
        a_cut = a + (b - a) * ((near - za) / (zb - za))[:, None]
        b_cut = b + (a - b) * ((near - zb) / (za - zb))[:, None]
    a = np.where((~a_in & b_in)[:, None], a_cut, a)
    b = np.where((a_in & ~b_in)[:, None], b_cut, b)
    drawn = a_in | b_in
    a = np.where(drawn[:, None], a, 0.0)  # frames not drawn: any finite geometry
    b = np.where(drawn[:, None], b, forward + a)
    axis = unit_rows(b - a)
    eye = view.position_m
    mid = 0.5 * (a + b)
    side = unit_rows(np.cross(axis, eye - mid))
    toward = unit_rows(np.cross(side, axis))
    s0, s1, sm = _strip_angles(strips)
    basis = np.stack([side, toward], axis=1)  # (n, 2, 3)
    o0, o1 = radius_m * (s0 @ basis), radius_m * (s1 @ basis)  # (n, strips, 3)
    n = a.shape[0]
    points = np.empty((n, strips * 4 + 4, 3))
    quads = points[:, : strips * 4].reshape(n, strips, 4, 3)
    quads[:, :, 0] = a[:, None] + o0
    quads[:, :, 1] = a[:, None] + o1
    quads[:, :, 2] = b[:, None] + o1
    quads[:, :, 3] = b[:, None] + o0
    rim = radius_m * side
    points[:, strips * 4 :] = np.stack([a - rim, b - rim, a + rim, b + rim], axis=1)
    fx = fixed(view.project(points))
    colours = lit(colour, sm @ basis, mid, eye, specular, 24.0, ambient, axis)
    return Cylinder(
        drawn=drawn,
        strips=fx[:, : strips * 4].reshape(n, strips, 4, 1, 2),
        colours=colours,
        rims=fx[:, strips * 4 :],
    )


@dataclass(frozen=True)
class ShadowPlan:
    """The instrument's shadow on the plane z = 0 in ``n`` frames, in the coordinates of a
    mask ``scale`` times smaller than the image."""

    scale: int
    quads: I32
    """(n, 7, 4, 1, 2) the shaft's six pieces (each wider and fainter than the one below) and
    the wrist, fixed point."""
    quad_darkness: npt.NDArray[np.int64]
    """(n, 7) each quad's darkness (0-255)."""
    quad_seen: Bools
    boxes: I32
    """(n, pieces, 8, 1, 2) each jaw piece's shadow (darkness 255), fixed point."""
    box_seen: Bools


def on_plane(points: F64) -> F64:
    """Points (..., 3) cast from the lamp onto the plane z = 0 (points below it stay put)."""
    lamp = LAMP_POSITION_M
    z = np.clip(points[..., 2], 0.0, lamp[2] * 0.8)
    scale = lamp[2] / (lamp[2] - z)
    out: F64 = lamp + (points - lamp) * scale[..., None]
    out[..., 2] = 0.0
    return out


def _shaft_shadow(pose: ToolPose) -> tuple[F64, npt.NDArray[np.int64]]:
    """The shaft's shadow pieces (n, 6, 4, 3) and their darkness (n, 6)."""
    lamp_z = float(LAMP_POSITION_M[2])
    top = 0.6 * lamp_z
    up = pose.shaft_dir[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        rise = np.maximum(0.0, (top - pose.wrist[:, 2]) / up)
    length = np.where(up > 1e-6, np.minimum(SHAFT_LENGTH_M, rise), SHAFT_LENGTH_M)
    steps = np.linspace(0.0, 1.0, 7)[None, :, None] * length[:, None, None]
    stations = pose.wrist[:, None, :] + steps * pose.shaft_dir[:, None, :]  # (n, 7, 3)
    cast = on_plane(stations)
    along = cast[:, -1] - cast[:, 0]
    perp = np.stack([-along[:, 1], along[:, 0], np.zeros_like(along[:, 0])], axis=1)
    flat = dot_rows(perp, perp) <= 1e-12
    perp = np.where(flat[:, None], np.array([1.0, 0.0, 0.0]), unit_rows(perp))
    heights = np.clip(stations[:, :, 2], 0.0, None)
    penumbra = LAMP_SIZE_M * heights / (lamp_z - heights)
    half_w = pose.shape.shaft_radius_m + 0.5 * penumbra  # (n, 7)
    darkness = pose.shape.shaft_radius_m / half_w
    w0 = perp[:, None, :] * half_w[:, :-1, None]
    w1 = perp[:, None, :] * half_w[:, 1:, None]
    quads = np.stack(
        [cast[:, :-1] - w0, cast[:, 1:] - w1, cast[:, 1:] + w1, cast[:, :-1] + w0], axis=2
    )
    dark = np.rint(255 * 0.5 * (darkness[:, :-1] + darkness[:, 1:])).astype(np.int64)
    return quads, dark


def _to_mask(view: PinholeView, points: F64, scale: int) -> tuple[I32, Bools]:
    """Polygons (n, p, k, 3) on the plane as fixed-point mask vertices (n, p, k, 1, 2), and
    whether each is wholly in front of the camera and near the image."""
    cam = view.to_camera(points)
    pixels = (view.project_camera(cam) + 0.5) / scale - 0.5
    seen = (cam[..., 2].min(axis=2) >= NEAR_M) & (np.abs(pixels).max(axis=(2, 3)) < 1e5)
    shape = (*points.shape[:3], 1, 2)
    return fixed(np.where(seen[:, :, None, None], pixels, 0.0)).reshape(shape), seen


def plan_shadow(view: PinholeView, pose: ToolPose) -> ShadowPlan:
    """The shadow of ``pose``'s frames: the shaft's pieces, the wrist and each jaw piece."""
    scale = 4 if view.width >= 480 else (2 if view.width >= 240 else 1)
    shaft, dark = _shaft_shadow(pose)
    wrist_dir = unit_rows(pose.wrist - pose.pivot)
    wrist_perp = unit_rows(np.cross(wrist_dir, LAMP_POSITION_M - pose.pivot))
    r = pose.shape.clevis_radius_m
    wrist_box = np.stack(
        [pose.pivot + wrist_perp * r, pose.pivot - wrist_perp * r,
         pose.wrist + wrist_perp * r, pose.wrist - wrist_perp * r], axis=1
    )  # fmt: skip
    quads = np.concatenate([shaft, on_plane(wrist_box)[:, None]], axis=1)
    quad_fx, quad_seen = _to_mask(view, quads, scale)
    box_fx, box_seen = _to_mask(view, on_plane(pose.jaw_corners), scale)
    full = np.full((len(pose), 1), 255, np.int64)
    return ShadowPlan(
        scale=scale,
        quads=quad_fx,
        quad_darkness=np.concatenate([dark, full], axis=1),
        quad_seen=quad_seen,
        boxes=box_fx,
        box_seen=box_seen,
    )


@dataclass(frozen=True)
class ToolPlan:
    """Everything drawing the instrument and its shadow needs, for ``n`` frames."""

    pose: ToolPose
    shaft: Cylinder
    collar: Cylinder
    clevis: Cylinder
    jaws: I32
    """(n, pieces, 8, 1, 2) each jaw piece's corners, fixed point."""
    jaw_colours: F64
    """(n, pieces, 3)."""
    jaw_near: Bools
    """(n, pieces) pieces reaching nearer the camera than ``NEAR_M`` (not drawn)."""
    order: npt.NDArray[np.intp]
    """(n, pieces + 2) the parts far to near: a jaw piece's index, ``WRIST`` or ``SHAFT``."""
    windows: F64
    """(n, 2, 4, 2) each fenestra's corners in pixels, or (n, 0, 4, 2)."""
    shadow: ShadowPlan


def plan_tool(view: PinholeView, pose: ToolPose) -> ToolPlan:
    """The plan of drawing ``pose``'s frames in ``view``."""
    shape = pose.shape
    eye = view.position_m
    far = pose.wrist + SHAFT_LENGTH_M * pose.shaft_dir
    collar = pose.wrist + COLLAR_LENGTH_M * pose.shaft_dir
    centres = pose.jaw_corners.mean(axis=2)  # (n, pieces, 3)
    dist = np.sqrt(dot_rows(centres - eye, centres - eye))
    # Painter's order: the parts farther from the camera first (ties in the order listed).
    pivot_d = np.sqrt(dot_rows(pose.pivot - eye, pose.pivot - eye)) - 1e-4
    shaft_ref = pose.wrist + 0.01 * pose.shaft_dir - eye
    shaft_d = np.sqrt(dot_rows(shaft_ref, shaft_ref))
    pieces = dist.shape[1]
    codes = np.array([*range(pieces), WRIST, SHAFT], np.intp)
    ranks = np.argsort(-np.concatenate([dist, pivot_d[:, None], shaft_d[:, None]], axis=1),
                       axis=1, kind="stable")  # fmt: skip
    cam = view.to_camera(pose.jaw_corners)
    towards = dot_rows(pose.jaw_normals, eye - centres) > 0
    facing = np.where(towards[..., None], pose.jaw_normals, -pose.jaw_normals)
    return ToolPlan(
        pose=pose,
        shaft=plan_cylinder(view, pose.wrist, far, shape.shaft_radius_m, SHAFT_BGR, 0.30, 11, 0.3),
        collar=plan_cylinder(
            view, pose.wrist, collar, shape.shaft_radius_m, STEEL_BGR, 0.5, 7, 0.35
        ),
        clevis=plan_cylinder(
            view, pose.pivot, pose.wrist, shape.clevis_radius_m, STEEL_BGR, 0.5, 6, 0.35
        ),
        jaws=fixed(view.project_camera(cam)).reshape(*cam.shape[:3], 1, 2),
        jaw_colours=lit(JAW_BGR, facing, pose.pivot, eye, 0.45, 6.0, 0.4),
        jaw_near=cam[..., 2].min(axis=2) < NEAR_M,
        order=codes[ranks],
        windows=view.project(pose.windows),
        shadow=plan_shadow(view, pose),
    )
