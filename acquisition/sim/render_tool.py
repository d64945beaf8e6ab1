"""The instrument as the camera sees it: shaft, wrist, jaws and the shadow they cast.

The shaft runs from the wrist through the remote centre of motion and out of the frame; the
jaws open symmetrically by the jaw angle about the tip frame's x axis. T1 (Cadiere forceps) has
broad, straight, fenestrated jaws; T2 (Maryland bipolar forceps) narrow jaws that curve to one
side. The shadow is cast by the lamp onto the tissue plane; it widens and fades along the shaft
as the shaft rises (the lamp is not a point), and is sharp where the jaws touch.

Stage frame (m) throughout; ``SceneState.tip_position_m`` is the centre of the jaws, and the
tip frame's column 2 points along the jaws, from the wrist to their tips. The geometry is built
once per frame (``tool_pose``) and shared by the shadow and the tool.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import numpy.typing as npt

from acquisition.sim.clip import SceneState
from acquisition.sim.render_view import (
    DRAW_ONE,
    DRAW_SHIFT,
    LAMP_POSITION_M,
    NEAR_M,
    PinholeView,
    fixed_point,
)
from schemas.conditions import Tool

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

#: How much the shadow darkens the surface under it (the lamp's share of the light there).
SHADOW_STRENGTH = 0.55
#: The lamp's apparent size (m): the shadow's penumbra grows by this times height / lamp height.
LAMP_SIZE_M = 0.03
#: Strength of the room's fill light on the instrument, which comes from about the camera.
FILL = 0.45
#: Length (m) of the steel collar at the shaft's distal end.
COLLAR_LENGTH_M = 0.004
#: Length (m) of shaft drawn beyond the wrist: far enough to leave any view of the rig.
SHAFT_LENGTH_M = 0.40


@dataclass(frozen=True)
class ToolShape:
    """Dimensions (m) of one instrument's distal end."""

    shaft_radius_m: float
    clevis_radius_m: float
    wrist_length_m: float
    """From the shaft's end (wrist pitch axis) to the jaws' pivot (the PSM's joint-6 ``a``)."""
    jaw_length_m: float
    jaw_width_base_m: float
    jaw_width_tip_m: float
    jaw_thickness_m: float
    jaw_curve_m: float
    """Sideways deflection of the jaw tips along the tip frame's x axis (Maryland's curve)."""
    fenestrated: bool
    segments: int
    """Pieces each jaw is drawn in (more for a curved jaw)."""


TOOL_SHAPES: dict[Tool, ToolShape] = {
    Tool.T1: ToolShape(
        shaft_radius_m=0.0042,
        clevis_radius_m=0.0030,
        wrist_length_m=0.0091,
        jaw_length_m=0.0140,
        jaw_width_base_m=0.0044,
        jaw_width_tip_m=0.0034,
        jaw_thickness_m=0.0015,
        jaw_curve_m=0.0,
        fenestrated=True,
        segments=4,
    ),
    Tool.T2: ToolShape(
        shaft_radius_m=0.0042,
        clevis_radius_m=0.0027,
        wrist_length_m=0.0107,
        jaw_length_m=0.0125,
        jaw_width_base_m=0.0022,
        jaw_width_tip_m=0.0008,
        jaw_thickness_m=0.0014,
        jaw_curve_m=0.0030,
        fenestrated=False,
        segments=6,
    ),
}

#: Colours (BGR, 0-255): a black anodised shaft, a steel wrist and steel jaws.
_SHAFT_BGR = np.array([52.0, 50.0, 48.0])
_STEEL_BGR = np.array([172.0, 170.0, 165.0])
_JAW_BGR = np.array([176.0, 174.0, 170.0])


def _cross(a: F64, b: F64) -> F64:
    """Cross product of two 3-vectors (``np.cross`` costs more than the product here)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _unit(v: F64) -> F64:
    n = math.sqrt(float(v @ v))
    return v / n if n > 1e-12 else v


@dataclass(frozen=True)
class ToolPose:
    """The instrument's geometry for one scene (stage frame, m)."""

    shape: ToolShape
    pivot: F64
    """(3,) the jaws' pivot."""
    wrist: F64
    """(3,) the shaft's distal end."""
    shaft_dir: F64
    """(3,) unit vector from the wrist toward the RCM and beyond."""
    jaw_corners: F64
    """(2 · segments, 8, 3) each jaw piece as a box; the first ``segments`` are one jaw."""
    jaw_normals: F64
    """(2 · segments, 3) each piece's blade normal."""
    windows: F64
    """(2, 4, 3) the fenestra of each jaw, or (0, 4, 3)."""


@lru_cache(maxsize=4)
def _jaw_profile(shape: ToolShape) -> tuple[F64, F64, F64]:
    """Along each jaw's ``segments + 1`` stations: distance from the pivot (m), half width (m)
    and sideways curve (m); read-only."""
    ts = np.linspace(0.0, 1.0, shape.segments + 1)
    width = shape.jaw_width_base_m + (shape.jaw_width_tip_m - shape.jaw_width_base_m) * ts
    tip_round = np.clip((ts - 0.8) / 0.2, 0.0, 1.0)
    width = width * (1.0 - 0.55 * tip_round**2)
    out = (ts * shape.jaw_length_m, 0.5 * width, shape.jaw_curve_m * ts**2)
    for arr in out:
        arr.setflags(write=False)
    return out


#: Signs of a jaw station's four edges along the tip frame's x axis and the blade normal.
_EDGE_X = np.array([-1.0, -1.0, 1.0, 1.0])[:, None]
_EDGE_N = np.array([-1.0, 1.0, -1.0, 1.0])[:, None]


def tool_pose(scene: SceneState) -> ToolPose:
    """The instrument's geometry in ``scene``."""
    shape = TOOL_SHAPES[scene.tool]
    rot = np.asarray(scene.tip_rotation, np.float64).reshape(3, 3)
    tip = np.asarray(scene.tip_position_m, np.float64).reshape(3)
    x_axis, y_axis, z_axis = _unit(rot[:, 0]), _unit(rot[:, 1]), _unit(rot[:, 2])
    pivot = tip - 0.5 * shape.jaw_length_m * z_axis
    rcm = np.asarray(scene.rcm_position_m, np.float64).reshape(3)
    to_rcm = rcm - pivot
    shaft_dir = _unit(to_rcm) if float(to_rcm @ to_rcm) > 1e-12 else -z_axis
    wrist = pivot + shape.wrist_length_m * shaft_dir
    half = 0.5 * min(max(float(scene.jaw_angle_rad), 0.0), math.pi / 2)

    n = shape.segments
    along, half_width, curve = _jaw_profile(shape)
    corners = []
    normals = []
    windows = []
    th = 0.5 * shape.jaw_thickness_m
    across = half_width[:, None] * x_axis  # (n + 1, 3)
    bend = curve[:, None] * x_axis
    cos_h, sin_h = math.cos(half), math.sin(half)
    for side in (-1.0, 1.0):
        direction = cos_h * z_axis + (side * sin_h) * y_axis
        normal = _unit(_cross(direction, x_axis))
        if float(normal @ y_axis) * side < 0:
            normal = -normal
        base = pivot + normal * th
        centre = base + along[:, None] * direction + bend
        # (n + 1, 4, 3): the four edges of the cross-section at each station.
        ring = centre[:, None, :] + _EDGE_X * across[:, None, :] + _EDGE_N * (th * normal)
        corners.append(np.concatenate([ring[:-1], ring[1:]], axis=1))
        normals.append(np.broadcast_to(normal, (n, 3)))
        if shape.fenestrated:
            hw = 0.24 * shape.jaw_width_base_m * x_axis
            p0 = base + direction * (0.28 * shape.jaw_length_m)
            p1 = base + direction * (0.76 * shape.jaw_length_m)
            windows.append(np.stack([p0 - hw, p1 - hw * 0.8, p1 + hw * 0.8, p0 + hw]))
    return ToolPose(
        shape=shape,
        pivot=pivot,
        wrist=wrist,
        shaft_dir=shaft_dir,
        jaw_corners=np.concatenate(corners, axis=0),
        jaw_normals=np.concatenate(normals, axis=0),
        windows=np.array(windows).reshape(-1, 4, 3),
    )


def _clip_segment(view: PinholeView, a: F64, b: F64, margin_m: float) -> tuple[F64, F64] | None:
    """The part of segment a→b at least ``NEAR_M + margin_m`` in front of the camera."""
    za, zb = view.to_camera(np.stack([a, b]))[:, 2]
    near = NEAR_M + margin_m
    if za < near and zb < near:
        return None
    if za < near:
        a = a + (b - a) * ((near - za) / (zb - za))
    elif zb < near:
        b = b + (a - b) * ((near - zb) / (za - zb))
    return a, b


def _lit(
    colour: F64,
    normals: F64,
    point: F64,
    eye: F64,
    specular: float,
    shininess: float,
    ambient: float = 0.32,
    axis: F64 | None = None,
) -> F64:
    """Colours (n, 3) of facets with unit ``normals`` (n, 3) near ``point``: Lambert + Blinn.

    Besides the lamp, the room's light comes from about where the camera is (a fill light of
    ``FILL`` strength), so the instrument's side that faces the camera is never black. For a
    cylinder along ``axis`` a highlight uses its half vector's part across the axis, so that a
    shaft shows its highlight as a line along its length, as a real one does.
    """
    to_lamp = _unit(LAMP_POSITION_M - point)
    to_eye = _unit(eye - point)
    directions = [to_lamp, to_eye]
    gains = []
    for light in (to_lamp, to_eye):
        half = _unit(light + to_eye)
        gain = 1.0
        if axis is not None:
            across = half - float(half @ axis) * axis
            gain = float(across @ across)
            half = _unit(across)
        directions.append(half)
        gains.append(gain)
    # One product for the four directions: lamp, eye, and the two half vectors.
    dots = np.clip(normals @ np.stack(directions, axis=1), 0.0, 1.0)
    diffuse = ambient + 0.78 * dots[:, 0] + FILL * dots[:, 1]
    lobes = dots[:, 2:] ** shininess
    spec = specular * gains[0] * lobes[:, 0] + FILL * specular * gains[1] * lobes[:, 1]
    out: F64 = np.clip(colour[None, :] * diffuse[:, None] + 255.0 * spec[:, None], 0, 255)
    return out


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


def _draw_cylinder(
    img: U8,
    view: PinholeView,
    a: F64,
    b: F64,
    radius_m: float,
    colour: F64,
    specular: float,
    strips: int,
    ambient: float,
) -> None:
    """A shaded cylinder a→b as strips facing the camera, with anti-aliased silhouette edges."""
    seg = _clip_segment(view, a, b, radius_m)
    if seg is None:
        return
    a, b = seg
    axis = _unit(b - a)
    eye = view.position_m
    mid = 0.5 * (a + b)
    side = _unit(_cross(axis, eye - mid))
    toward = _unit(_cross(side, axis))
    s0, s1, sm = _strip_angles(strips)
    basis = np.stack([side, toward]) * radius_m  # (2, 3)
    o0, o1 = s0 @ basis, s1 @ basis
    # Every strip's quad (a + o0, a + o1, b + o1, b + o0), then the two rims (a, b at ±side).
    points = np.empty((strips * 4 + 4, 3))
    quads = points[: strips * 4].reshape(strips, 4, 3)
    np.add(a, o0, out=quads[:, 0])
    np.add(a, o1, out=quads[:, 1])
    np.add(b, o1, out=quads[:, 2])
    np.add(b, o0, out=quads[:, 3])
    rim = radius_m * side
    points[strips * 4 :] = (a - rim, b - rim, a + rim, b + rim)
    fixed = np.round(view.project(points) * DRAW_ONE).astype(np.int32)
    colours = _lit(colour, sm @ basis / radius_m, mid, eye, specular, 24.0, ambient, axis)
    strips_fx = fixed[: strips * 4].reshape(strips, 4, 1, 2)
    for k, c in enumerate(colours.tolist()):
        cv2.fillConvexPoly(img, strips_fx[k], c, cv2.LINE_8, DRAW_SHIFT)
    p = fixed[strips * 4 :].tolist()
    for i, c in ((0, colours[0]), (2, colours[-1])):
        cv2.line(img, p[i], p[i + 1], (c[0], c[1], c[2]), 1, cv2.LINE_AA, DRAW_SHIFT)


def draw_tool(
    img: U8, view: PinholeView, pose: ToolPose, buried: npt.NDArray[np.bool_] | None = None
) -> None:
    """Draw the instrument over ``img`` (H, W, 3 BGR, in place).

    ``buried`` (one flag per jaw piece) marks pieces sunk below the pressed surface, which the
    tissue hides: a deeper press buries more of the jaws, as on the rig.
    """
    shape = pose.shape
    eye = view.position_m
    under: tuple[U8, int, int] | None = None
    if pose.windows.shape[0]:
        # What the fenestrae will show: a copy of the image under them, taken before drawing.
        wpx = view.project(pose.windows.reshape(-1, 3))
        x0 = max(0, math.floor(float(wpx[:, 0].min())))
        y0 = max(0, math.floor(float(wpx[:, 1].min())))
        x1 = min(img.shape[1], math.ceil(float(wpx[:, 0].max())) + 1)
        y1 = min(img.shape[0], math.ceil(float(wpx[:, 1].max())) + 1)
        if x1 > x0 and y1 > y0:
            under = (img[y0:y1, x0:x1].copy(), x0, y0)
    centres = pose.jaw_corners.mean(axis=1)
    dist = np.sqrt(((centres - eye) ** 2).sum(axis=1))
    # Painter's order: the parts farther from the camera first.
    parts: list[tuple[float, int]] = [(float(d), i) for i, d in enumerate(dist)]
    pivot_d = math.sqrt(float((pose.pivot - eye) @ (pose.pivot - eye)))
    parts.append((pivot_d - 1e-4, -1))  # the wrist
    shaft_ref = pose.wrist + 0.01 * pose.shaft_dir - eye
    parts.append((math.sqrt(float(shaft_ref @ shaft_ref)), -2))  # the shaft
    parts.sort(key=lambda p: -p[0])

    cam_z = view.to_camera(pose.jaw_corners.reshape(-1, 3))[:, 2].reshape(-1, 8)
    jaw_px = view.project(pose.jaw_corners.reshape(-1, 3)).reshape(-1, 8, 2)
    facing = np.where(
        (np.sum(pose.jaw_normals * (eye - centres), axis=1) > 0)[:, None],
        pose.jaw_normals,
        -pose.jaw_normals,
    )
    jaw_colours = _lit(_JAW_BGR, facing, pose.pivot, eye, 0.45, 6.0, ambient=0.4).tolist()
    jaw_fixed = fixed_point(jaw_px).reshape(-1, 8, 1, 2)
    jaw_near = (cam_z.min(axis=1) < NEAR_M).tolist()
    n = shape.segments
    for _, i in parts:
        if i == -2:
            far = pose.wrist + SHAFT_LENGTH_M * pose.shaft_dir
            _draw_cylinder(
                img, view, pose.wrist, far, shape.shaft_radius_m, _SHAFT_BGR, 0.30, 11, 0.3
            )
            # The steel collar at the shaft's distal end, where the wrist's cables enter.
            collar = pose.wrist + COLLAR_LENGTH_M * pose.shaft_dir
            _draw_cylinder(
                img, view, pose.wrist, collar, shape.shaft_radius_m, _STEEL_BGR, 0.5, 7, 0.35
            )
        elif i == -1:
            _draw_cylinder(
                img, view, pose.pivot, pose.wrist, shape.clevis_radius_m, _STEEL_BGR, 0.5, 6, 0.35
            )
        else:
            if jaw_near[i] or (buried is not None and buried[i]):
                continue
            hull = cv2.convexHull(jaw_fixed[i])
            cv2.fillConvexPoly(img, hull, jaw_colours[i], cv2.LINE_AA, DRAW_SHIFT)
            if under is not None and i % n == n - 1:
                _cut_window(img, under, view, pose.windows[i // n])


def _cut_window(img: U8, under: tuple[U8, int, int], view: PinholeView, window: F64) -> None:
    """Show what lies behind a jaw's fenestra (darkened by the window's walls); ``under`` is a
    patch of the image before the tool was drawn and its top-left corner."""
    patch, ux, uy = under
    px = view.project(window)
    x0 = max(ux, math.floor(float(px[:, 0].min())))
    y0 = max(uy, math.floor(float(px[:, 1].min())))
    x1 = min(ux + patch.shape[1], math.ceil(float(px[:, 0].max())) + 1)
    y1 = min(uy + patch.shape[0], math.ceil(float(px[:, 1].max())) + 1)
    if x1 - x0 < 1 or y1 - y0 < 1:
        return
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(mask, fixed_point(px - np.array([x0, y0])), 255, cv2.LINE_AA, DRAW_SHIFT)
    alpha = (mask.astype(np.float32) * (0.85 / 255.0))[..., None]
    roi = img[y0:y1, x0:x1].astype(np.float32)
    behind = patch[y0 - uy : y1 - uy, x0 - ux : x1 - ux].astype(np.float32) * 0.7
    img[y0:y1, x0:x1] = (roi + alpha * (behind - roi) + 0.5).astype(np.uint8)


def _on_plane(points: F64) -> F64:
    """Points (..., 3) cast from the lamp onto the plane z = 0 (points below it stay put)."""
    lamp = LAMP_POSITION_M
    z = np.clip(points[..., 2], 0.0, lamp[2] * 0.8)
    scale = lamp[2] / (lamp[2] - z)
    out: F64 = lamp + (points - lamp) * scale[..., None]
    out[..., 2] = 0.0
    return out


def buried_pieces(
    pose: ToolPose, surface_height_m: Callable[[F64, F64], F64]
) -> npt.NDArray[np.bool_]:
    """Which jaw pieces lie wholly below the surface, whose height (m) at stage (x, y) is
    ``surface_height_m(x, y)``; a margin of a fifth of the jaw's thickness keeps pieces that
    only touch it."""
    corners = pose.jaw_corners
    h = surface_height_m(corners[..., 0], corners[..., 1])
    margin = 0.2 * pose.shape.jaw_thickness_m
    below: npt.NDArray[np.bool_] = np.all(corners[..., 2] < h - margin, axis=1)
    return below


def _shaft_shadow(pose: ToolPose) -> list[tuple[F64, int]]:
    """The shaft's shadow on the plane z = 0: pieces along it, each wider (penumbra) and
    fainter than the one below; (corners (4, 3), darkness 0-255) per piece."""
    shape = pose.shape
    lamp_z = float(LAMP_POSITION_M[2])
    top = 0.6 * lamp_z
    length = SHAFT_LENGTH_M
    if pose.shaft_dir[2] > 1e-6:
        length = min(length, max(0.0, (top - pose.wrist[2]) / pose.shaft_dir[2]))
    stations = pose.wrist + np.outer(np.linspace(0.0, length, 7), pose.shaft_dir)
    cast = _on_plane(stations)
    along = cast[-1] - cast[0]
    perp = np.array([-along[1], along[0], 0.0])
    perp = _unit(perp) if float(perp @ perp) > 1e-12 else np.array([1.0, 0.0, 0.0])
    heights = np.clip(stations[:, 2], 0.0, None)
    penumbra = LAMP_SIZE_M * heights / (lamp_z - heights)
    half_w = shape.shaft_radius_m + 0.5 * penumbra
    darkness = shape.shaft_radius_m / half_w
    # (pieces, 4, 3) all shaft pieces at once: the same element-wise operations per corner.
    w0, w1 = perp * half_w[:-1, None], perp * half_w[1:, None]
    quads = np.stack([cast[:-1] - w0, cast[1:] - w1, cast[1:] + w1, cast[:-1] + w0], axis=1)
    dark = darkness.tolist()
    return [
        (quads[k], round(255 * 0.5 * (dark[k] + dark[k + 1]))) for k in range(len(stations) - 1)
    ]


def _shadow_polygons(pose: ToolPose) -> list[tuple[F64, int]]:
    """The whole instrument's shadow on the plane z = 0 as polygons (corners (k, 3), darkness
    0-255): the shaft's pieces, the wrist and each jaw piece."""
    polys = _shaft_shadow(pose)
    wrist_dir = _unit(pose.wrist - pose.pivot)
    wrist_perp = _unit(_cross(wrist_dir, LAMP_POSITION_M - pose.pivot))
    r = pose.shape.clevis_radius_m
    wrist_box = np.stack(
        [pose.pivot + wrist_perp * r, pose.pivot - wrist_perp * r,
         pose.wrist + wrist_perp * r, pose.wrist - wrist_perp * r]
    )  # fmt: skip
    polys.append((_on_plane(wrist_box), 255))
    for box in _on_plane(pose.jaw_corners):
        polys.append((box, 255))
    return polys


def _shadow_mask(view: PinholeView, polys: list[tuple[F64, int]], scale: int) -> U8 | None:
    """The polygons filled into a mask ``scale`` times smaller than the image (darkness
    0-255), or None when none of them is in view."""
    sw, sh = -(-view.width // scale), -(-view.height // scale)
    mask = np.zeros((sh, sw), np.uint8)
    drawn = False
    # Project every polygon's points at once; then fill them one by one.
    points = np.concatenate([poly for poly, _ in polys], axis=0)
    depth = view.to_camera(points)[:, 2]
    pixels = (view.project(points) + 0.5) / scale - 0.5
    sizes = [poly.shape[0] for poly, _ in polys]
    bounds = np.cumsum([0, *sizes])
    starts = bounds[:-1]
    visible = (np.minimum.reduceat(depth, starts) >= NEAR_M) & (
        np.maximum.reduceat(np.abs(pixels).max(axis=1), starts) < 1e5
    )
    fixed = fixed_point(pixels)
    for (_, value), start, end, seen in zip(
        polys, starts.tolist(), bounds[1:].tolist(), visible.tolist(), strict=True
    ):
        if not seen:
            continue
        hull = cv2.convexHull(fixed[start:end])
        cv2.fillConvexPoly(mask, hull, value, cv2.LINE_AA, DRAW_SHIFT)
        drawn = True
    return mask if drawn else None


def draw_shadow(img: U8, view: PinholeView, pose: ToolPose) -> None:
    """Darken ``img`` (in place) where the instrument shadows the tissue and platform."""
    scale = 4 if view.width >= 480 else (2 if view.width >= 240 else 1)
    mask = _shadow_mask(view, _shadow_polygons(pose), scale)
    if mask is None:
        return
    px_per_m = view.focal_px / math.sqrt(float(view.position_m @ view.position_m)) / scale
    soft = np.asarray(cv2.GaussianBlur(mask, (0, 0), max(0.4, 0.0012 * px_per_m)), np.uint8)
    ys, xs = np.nonzero(soft > 2)
    if ys.size == 0:
        return
    y0, y1 = int(ys.min()), int(ys.max()) + 1
    x0, x1 = int(xs.min()), int(xs.max()) + 1
    fy0, fy1 = y0 * scale, min(view.height, y1 * scale)
    fx0, fx1 = x0 * scale, min(view.width, x1 * scale)
    if fy1 <= fy0 or fx1 <= fx0:
        return
    # Upsample the shadow's box, mapped pixel-centre to pixel-centre.
    up = cv2.resize(
        soft[y0:y1, x0:x1], ((x1 - x0) * scale, (y1 - y0) * scale), interpolation=cv2.INTER_LINEAR
    )[: fy1 - fy0, : fx1 - fx0]
    factor = (255 - ((up.astype(np.uint16) * round(SHADOW_STRENGTH * 256)) >> 8)).astype(np.uint8)
    roi = img[fy0:fy1, fx0:fx1]
    img[fy0:fy1, fx0:fx1] = cv2.multiply(
        roi, cv2.cvtColor(factor, cv2.COLOR_GRAY2BGR), scale=1.0 / 255.0
    )
