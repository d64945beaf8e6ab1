"""The simulated camera's geometry and light: a pinhole view of the stage, and one lamp.

Frames: points are in the stage frame (m; origin at the undeformed tissue's top-surface centre,
x along the long side, y along the short side, z up). The camera's optical frame follows OpenCV:
x right, y down, z forward. Pixel coordinates put pixel centres at whole numbers (OpenCV's
drawing convention), so the principal point of a W×H image is ((W − 1)/2, (H − 1)/2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
FloatArray = npt.NDArray[np.floating[Any]]

#: The lamp over the rig (stage frame, m): 40° up, to the +y side and a little beyond the tissue,
#: so that a dimple's two walls light unevenly (one bright, one dark: it reads as a hollow) and
#: the tool casts its shadow sideways, where the camera sees it touch the tip on contact.
LAMP_POSITION_M = np.array([0.15, 0.30, 0.30])
#: Lighting: ambient and diffuse weights (sum about 1 on a flat, lit surface).
AMBIENT = 0.38
DIFFUSE = 0.70
#: Closest distance (m) in front of the camera that is drawn; the tool's shaft is clipped there.
NEAR_M = 0.02
#: Fixed-point bits of the vertices handed to OpenCV's drawing calls (sub-pixel edges), and the
#: scale of one pixel in those units.
DRAW_SHIFT = 4
DRAW_ONE = float(1 << DRAW_SHIFT)


def fixed_point(px: F64) -> npt.NDArray[np.int32]:
    """Pixel coordinates (..., 2) as OpenCV's fixed-point polygon vertices (n, 1, 2), with
    ``DRAW_SHIFT`` fractional bits."""
    return np.round(px * DRAW_ONE).astype(np.int32).reshape(-1, 1, 2)


def rectangle_corners(half_x_m: float, half_y_m: float, z_m: float = 0.0) -> F64:
    """The corners (4, 3) of the rectangle ±``half_x_m`` × ±``half_y_m`` centred on the z axis
    at height ``z_m`` (stage frame, m), counter-clockwise from (−x, −y)."""
    return np.array(
        [
            [-half_x_m, -half_y_m, z_m],
            [half_x_m, -half_y_m, z_m],
            [half_x_m, half_y_m, z_m],
            [-half_x_m, half_y_m, z_m],
        ]
    )


def look_at(eye_m: F64, target_m: F64) -> F64:
    """Camera axes (columns x, y, z of the optical frame) in the stage frame, for a camera at
    ``eye_m`` looking at ``target_m`` with the image's up toward stage +z (no roll)."""
    z = target_m - eye_m
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


@dataclass(frozen=True)
class PinholeView:
    """A pinhole camera at ``position_m`` with optical axes ``rotation`` (columns, stage frame)."""

    width: int
    height: int
    focal_px: float
    position_m: F64
    rotation: F64

    @property
    def principal_px(self) -> tuple[float, float]:
        return ((self.width - 1) / 2.0, (self.height - 1) / 2.0)

    @property
    def intrinsics(self) -> F64:
        """The 3×3 camera matrix K."""
        cx, cy = self.principal_px
        f = self.focal_px
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])

    def to_camera(self, points_m: F64) -> F64:
        """Stage-frame points (..., 3) in the optical frame (..., 3)."""
        return (points_m - self.position_m) @ self.rotation

    def project(self, points_m: F64) -> F64:
        """Pixel coordinates (..., 2) of stage-frame points (..., 3) in front of the camera."""
        return self.project_camera(self.to_camera(points_m))

    def project_camera(self, cam: F64) -> F64:
        """Pixel coordinates (..., 2) of optical-frame points (..., 3) (``to_camera``'s)."""
        z = np.maximum(cam[..., 2:], NEAR_M)
        out: F64 = self.focal_px * cam[..., :2] / z
        out += self.principal_px
        return out

    def plane_homography(self, z_m: float = 0.0) -> F64:
        """The 3×3 homography from stage (x, y, 1) on the plane z = ``z_m`` to pixels."""
        m = self.rotation.T
        t = -m @ self.position_m + m[:, 2] * z_m
        return self.intrinsics @ np.stack([m[:, 0], m[:, 1], t], axis=1)

    def rays(self, u_px: F64, v_px: F64) -> F64:
        """Unit ray directions (..., 3) in the stage frame through pixels (u, v)."""
        cx, cy = self.principal_px
        d_cam = np.stack(
            [(u_px - cx) / self.focal_px, (v_px - cy) / self.focal_px, np.ones_like(u_px)],
            axis=-1,
        )
        d = d_cam @ self.rotation.T
        norm: F64 = np.linalg.norm(d, axis=-1, keepdims=True)
        return d / norm


def shade(
    points_m: FloatArray, normals: FloatArray, view_pos_m: F64, specular: float, shininess: float
) -> tuple[FloatArray, FloatArray]:
    """Diffuse factor and specular term at surface points (..., 3) with unit ``normals``.

    Lambert plus a Blinn-Phong lobe from ``LAMP_POSITION_M``; the same formula lights the flat
    tissue in the static image and the deformed patch, so the two join without a seam.
    """
    return shade_xyz(
        (points_m[..., 0], points_m[..., 1], points_m[..., 2]),
        (normals[..., 0], normals[..., 1], normals[..., 2]),
        view_pos_m,
        specular,
        shininess,
    )


def shade_xyz(
    points_m: tuple[FloatArray, FloatArray, FloatArray],
    normals: tuple[FloatArray, FloatArray, FloatArray],
    view_pos_m: F64,
    specular: float,
    shininess: float,
) -> tuple[FloatArray, FloatArray]:
    """``shade`` on points and unit normals given as separate x, y, z arrays (fewer
    temporaries); computes in the arrays' precision."""
    x, y, z = points_m
    nx, ny, nz = normals
    lx = float(LAMP_POSITION_M[0]) - x
    ly = float(LAMP_POSITION_M[1]) - y
    lz = float(LAMP_POSITION_M[2]) - z
    inv = 1.0 / np.sqrt(lx * lx + ly * ly + lz * lz)
    lx *= inv
    ly *= inv
    lz *= inv
    ex = float(view_pos_m[0]) - x
    ey = float(view_pos_m[1]) - y
    ez = float(view_pos_m[2]) - z
    inv = 1.0 / np.sqrt(ex * ex + ey * ey + ez * ez)
    hx = lx + ex * inv
    hy = ly + ey * inv
    hz = lz + ez * inv
    n_dot_l = np.clip(nx * lx + ny * ly + nz * lz, 0.0, 1.0)
    n_dot_h = np.clip(
        (nx * hx + ny * hy + nz * hz) / np.sqrt(hx * hx + hy * hy + hz * hz), 0.0, 1.0
    )
    diffuse: FloatArray = n_dot_l * DIFFUSE + AMBIENT
    spec: FloatArray = n_dot_h**shininess * specular
    return diffuse, spec
