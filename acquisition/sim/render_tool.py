"""The instrument as the camera sees it: shaft, wrist, jaws and the shadow they cast.

This module holds the instrument's shapes and its pose (``tool_poses``: every frame of a clip
at once, as arrays with a leading frame axis); ``render_tool_plan`` turns poses into what is
drawn, ``render_tool_draw`` draws one frame of it.

The shaft runs from the wrist through the remote centre of motion and out of the frame; the
jaws open symmetrically by the jaw angle about the tip frame's x axis. T1 (Cadiere forceps) has
broad, straight, fenestrated jaws; T2 (Maryland bipolar forceps) narrow jaws that curve to one
side. The shadow is cast by the lamp onto the tissue plane; it widens and fades along the shaft
as the shaft rises (the lamp is not a point), and is sharp where the jaws touch.

Stage frame (m) throughout; ``SceneState.tip_position_m`` is the centre of the jaws, and the
tip frame's column 2 points along the jaws, from the wrist to their tips.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from acquisition.sim.clip import SceneState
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


def unit_rows(v: F64) -> F64:
    """``v`` (..., 3) with each row scaled to unit length (rows shorter than 1e-12 kept)."""
    n = np.sqrt(np.einsum("...k,...k->...", v, v))[..., None]
    out: F64 = np.where(n > 1e-12, v / np.where(n > 1e-12, n, 1.0), v)
    return out


def dot_rows(a: F64, b: F64) -> F64:
    """Row-wise dot products of (..., 3) arrays."""
    out: F64 = np.einsum("...k,...k->...", a, b)
    return out


@dataclass(frozen=True)
class ToolPose:
    """The instrument's geometry in ``n`` frames (stage frame, m): a leading frame axis."""

    shape: ToolShape
    pivot: F64
    """(n, 3) the jaws' pivot."""
    wrist: F64
    """(n, 3) the shaft's distal end."""
    shaft_dir: F64
    """(n, 3) unit vector from the wrist toward the RCM and beyond."""
    jaw_corners: F64
    """(n, 2 · segments, 8, 3) each jaw piece as a box; the first ``segments`` are one jaw."""
    jaw_normals: F64
    """(n, 2 · segments, 3) each piece's blade normal."""
    windows: F64
    """(n, 2, 4, 3) the fenestra of each jaw, or (n, 0, 4, 3)."""

    def __len__(self) -> int:
        return int(self.pivot.shape[0])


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


def tool_poses(
    tool: Tool, tip_m: F64, tip_rotation: F64, rcm_m: F64, jaw_angle_rad: F64
) -> ToolPose:
    """The instrument's geometry in ``n`` frames: tip (n, 3), tip frame axes as columns
    (n, 3, 3), the RCM (3,) and the jaw angle (n,), stage frame."""
    shape = TOOL_SHAPES[tool]
    tip = np.asarray(tip_m, np.float64).reshape(-1, 3)
    rot = np.asarray(tip_rotation, np.float64).reshape(-1, 3, 3)
    n = tip.shape[0]
    x_axis = unit_rows(rot[:, :, 0])
    y_axis = unit_rows(rot[:, :, 1])
    z_axis = unit_rows(rot[:, :, 2])
    pivot = tip - 0.5 * shape.jaw_length_m * z_axis
    to_rcm = np.asarray(rcm_m, np.float64).reshape(3) - pivot
    far = dot_rows(to_rcm, to_rcm) > 1e-12
    shaft_dir = np.where(far[:, None], unit_rows(to_rcm), -z_axis)
    wrist = pivot + shape.wrist_length_m * shaft_dir
    half = 0.5 * np.clip(np.asarray(jaw_angle_rad, np.float64).reshape(n), 0.0, np.pi / 2)

    along, half_width, curve = _jaw_profile(shape)
    th = 0.5 * shape.jaw_thickness_m
    across = half_width[None, :, None] * x_axis[:, None, :]  # (n, s + 1, 3)
    bend = curve[None, :, None] * x_axis[:, None, :]
    cos_h, sin_h = np.cos(half)[:, None], np.sin(half)[:, None]
    corners, normals, windows = [], [], []
    for side in (-1.0, 1.0):
        direction = cos_h * z_axis + (side * sin_h) * y_axis
        normal = unit_rows(np.cross(direction, x_axis))
        normal = np.where((dot_rows(normal, y_axis) * side < 0)[:, None], -normal, normal)
        base = pivot + normal * th
        centre = base[:, None, :] + along[None, :, None] * direction[:, None, :] + bend
        # (n, s + 1, 4, 3): the four edges of the cross-section at each station.
        ring = (
            centre[:, :, None, :]
            + _EDGE_X * across[:, :, None, :]
            + _EDGE_N * (th * normal)[:, None, None, :]
        )
        corners.append(np.concatenate([ring[:, :-1], ring[:, 1:]], axis=2))
        normals.append(np.broadcast_to(normal[:, None, :], (n, shape.segments, 3)))
        if shape.fenestrated:
            hw = (0.24 * shape.jaw_width_base_m) * x_axis
            p0 = base + direction * (0.28 * shape.jaw_length_m)
            p1 = base + direction * (0.76 * shape.jaw_length_m)
            windows.append(np.stack([p0 - hw, p1 - hw * 0.8, p1 + hw * 0.8, p0 + hw], axis=1))
    return ToolPose(
        shape=shape,
        pivot=pivot,
        wrist=wrist,
        shaft_dir=shaft_dir,
        jaw_corners=np.concatenate(corners, axis=1),
        jaw_normals=np.concatenate(normals, axis=1),
        windows=np.stack(windows, axis=1) if windows else np.zeros((n, 0, 4, 3)),
    )


def tool_pose(scene: SceneState) -> ToolPose:
    """The instrument's geometry in ``scene`` (one frame)."""
    return tool_poses(
        scene.tool,
        scene.tip_position_m,
        scene.tip_rotation,
        scene.rcm_position_m,
        np.array([scene.jaw_angle_rad]),
    )


def buried_pieces(
    jaw_corners: F64, shape: ToolShape, surface_height_m: Callable[[F64, F64], F64]
) -> npt.NDArray[np.bool_]:
    """Which jaw pieces (one frame's ``jaw_corners``, (pieces, 8, 3)) lie wholly below the
    surface, whose height (m) at stage (x, y) is ``surface_height_m(x, y)``; a margin of a
    fifth of the jaw's thickness keeps pieces that only touch it."""
    h = surface_height_m(jaw_corners[..., 0], jaw_corners[..., 1])
    margin = 0.2 * shape.jaw_thickness_m
    below: npt.NDArray[np.bool_] = np.all(jaw_corners[..., 2] < h - margin, axis=1)
    return below
