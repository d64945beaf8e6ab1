"""The tissue's deformation as the camera sees it: a dimple under a press, a drag under a pull.

This is the visual cue a vision network learns force from, so it is drawn to be clearly visible
and to grow monotonically with the indentation δ and the drag: the surface sinks in a Gaussian
dimple (which also draws the texture in toward the indenter), and a grasped patch is dragged
with the jaws, stretching the texture behind and bunching it into wrinkles ahead. Only the
patch of the image the field touches is recomputed, on a coarse grid that is then upsampled.

Stage frame throughout (m): x, y on the undeformed top surface, z up; a height h < 0 is below
the undeformed surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from acquisition.sim.clip import SceneState
from acquisition.sim.render_view import PinholeView, shade_xyz
from acquisition.sim.rig import TISSUE_LENGTH_M, TISSUE_WIDTH_M

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

#: Dimple width: σ = DIMPLE_SIGMA0_M + DIMPLE_SIGMA_PER_DEPTH · δ (a deeper press is wider).
DIMPLE_SIGMA0_M = 0.0045
DIMPLE_SIGMA_PER_DEPTH = 0.5
#: How far a press draws the surface in toward the indenter, as a fraction of δ.
DIMPLE_INWARD = 0.35
#: Width of the dragged patch of a pull: σ = GRASP_SIGMA0_M + GRASP_SIGMA_PER_DRAG · |d|; the
#: second term keeps the drag's displacement gradient below one (the warp stays invertible).
GRASP_SIGMA0_M = 0.007
GRASP_SIGMA_PER_DRAG = 0.45
#: Wrinkles ahead of a drag: wavelength, amplitude per unit of compressive strain, and bulge.
#: A 3 mm sheet on soft sponge buckles at a wavelength of a few sheet thicknesses.
WRINKLE_WAVELENGTH_M = 0.008
WRINKLE_AMPLITUDE_M = 0.0014
BULGE_PER_STRAIN_M = 0.0022
#: Cavity darkening: 1 − AO_STRENGTH · depth / (depth + AO_DEPTH_M).
AO_STRENGTH = 0.35
AO_DEPTH_M = 0.006
#: Below these (m) a scene counts as undeformed.
MIN_DEPTH_M = 2e-5
MIN_DRAG_M = 2e-5


@dataclass(frozen=True)
class Deformation:
    """The surface's displacement field for one scene (stage frame, m)."""

    dimple_centre_m: tuple[float, float]
    dimple_depth_m: float
    dimple_sigma_m: float
    grasp_anchor_m: tuple[float, float]
    grasp_drag_m: tuple[float, float]
    grasp_sigma_m: float

    @classmethod
    def from_scene(cls, scene: SceneState) -> Deformation | None:
        """The field of ``scene``, or ``None`` when the tissue is at rest."""
        depth = max(0.0, float(scene.indentation_m))
        drag = np.asarray(scene.grasp_displacement_m, np.float64).reshape(2)
        if not scene.grasped:
            drag = np.zeros(2)
        drag_len = math.hypot(float(drag[0]), float(drag[1]))
        if depth < MIN_DEPTH_M and drag_len < MIN_DRAG_M:
            return None
        centre = np.asarray(scene.contact_point_m, np.float64).reshape(2)
        anchor = np.asarray(scene.grasp_anchor_m, np.float64).reshape(2)
        return cls(
            dimple_centre_m=(float(centre[0]), float(centre[1])),
            dimple_depth_m=depth,
            dimple_sigma_m=DIMPLE_SIGMA0_M + DIMPLE_SIGMA_PER_DEPTH * depth,
            grasp_anchor_m=(float(anchor[0]), float(anchor[1])),
            grasp_drag_m=(float(drag[0]), float(drag[1])),
            grasp_sigma_m=GRASP_SIGMA0_M + GRASP_SIGMA_PER_DRAG * drag_len,
        )

    @property
    def pressed(self) -> bool:
        return self.dimple_depth_m >= MIN_DEPTH_M

    @property
    def drag_len_m(self) -> float:
        return math.hypot(*self.grasp_drag_m)

    @property
    def dragged(self) -> bool:
        return self.drag_len_m >= MIN_DRAG_M

    def bounds_m(self) -> tuple[float, float, float, float]:
        """Stage-plane box (x0, x1, y0, y1) outside which the field is negligible."""
        boxes: list[tuple[float, float, float, float]] = []
        if self.pressed:
            r = 2.8 * self.dimple_sigma_m + self.dimple_depth_m + 0.001
            cx, cy = self.dimple_centre_m
            boxes.append((cx - r, cx + r, cy - r, cy + r))
        if self.dragged:
            r = 2.6 * self.grasp_sigma_m + 0.002
            ax, ay = self.grasp_anchor_m
            bx, by = ax + self.grasp_drag_m[0], ay + self.grasp_drag_m[1]
            boxes.append((min(ax, bx) - r, max(ax, bx) + r, min(ay, by) - r, max(ay, by) + r))
        x0 = max(min(b[0] for b in boxes), -TISSUE_LENGTH_M / 2)
        x1 = min(max(b[1] for b in boxes), TISSUE_LENGTH_M / 2)
        y0 = max(min(b[2] for b in boxes), -TISSUE_WIDTH_M / 2)
        y1 = min(max(b[3] for b in boxes), TISSUE_WIDTH_M / 2)
        return x0, x1, y0, y1

    def displacement(self, x: F32, y: F32) -> tuple[F32, F32]:
        """In-plane displacement (m) of the material point at rest position (x, y)."""
        ux = np.zeros_like(x)
        uy = np.zeros_like(x)
        if self.pressed:
            s = self.dimple_sigma_m
            dx = x - self.dimple_centre_m[0]
            dy = y - self.dimple_centre_m[1]
            k = np.exp((dx * dx + dy * dy) * (-0.5 / (s * s)))
            k *= -DIMPLE_INWARD * self.dimple_depth_m / s
            ux += k * dx
            uy += k * dy
        if self.dragged:
            s = self.grasp_sigma_m
            dx = x - self.grasp_anchor_m[0]
            dy = y - self.grasp_anchor_m[1]
            g = np.exp((dx * dx + dy * dy) * (-0.5 / (s * s)))
            ux += self.grasp_drag_m[0] * g
            uy += self.grasp_drag_m[1] * g
        return ux, uy

    def rest_position(
        self, x: F32, y: F32, guess: tuple[F32, F32] | None = None, steps: int = 3
    ) -> tuple[F32, F32]:
        """The rest position of the material now at (x, y): the inverse of the displacement,
        by fixed-point steps from ``guess`` (or from (x, y))."""
        rx, ry = (x, y) if guess is None else guess
        for _ in range(steps):
            ux, uy = self.displacement(rx, ry)
            rx, ry = x - ux, y - uy
        return rx, ry

    def surface_height(self, x: F64, y: F64) -> F64:
        """Surface height (m) at current stage positions (x, y) (any shape)."""
        xs = np.asarray(x, np.float32)
        ys = np.asarray(y, np.float32)
        rx, ry = self.rest_position(xs, ys, steps=2)
        h, _, _ = self.height(xs, ys, rx, ry)
        return h.astype(np.float64)

    def height(
        self, x: F32, y: F32, rx: F32, ry: F32, slopes: bool = False
    ) -> tuple[F32, F32, F32]:
        """Surface height h (m) at current position (x, y), whose material rests at (rx, ry),
        and (if ``slopes``) its gradient ∂h/∂x, ∂h/∂y (else zeros). The drag's wrinkles are
        differentiated in rest coordinates (the stretch's own effect on the slope is dropped)."""
        h = np.zeros_like(x)
        hx = np.zeros_like(x)
        hy = np.zeros_like(x)
        if self.pressed:
            s = self.dimple_sigma_m
            dx = x - self.dimple_centre_m[0]
            dy = y - self.dimple_centre_m[1]
            dimple = np.exp((dx * dx + dy * dy) * (-0.5 / (s * s)))
            dimple *= self.dimple_depth_m
            h -= dimple
            if slopes:
                dimple *= 1.0 / (s * s)
                hx += dimple * dx
                hy += dimple * dy
        if self.dragged:
            s = self.grasp_sigma_m
            drag_len = self.drag_len_m
            ex, ey = self.grasp_drag_m[0] / drag_len, self.grasp_drag_m[1] / drag_len
            dx = rx - self.grasp_anchor_m[0]
            dy = ry - self.grasp_anchor_m[1]
            along = dx * ex + dy * ey
            g = np.exp((dx * dx + dy * dy) * (-0.5 / (s * s)))
            # Compressive strain along the drag: positive ahead of the anchor, zero behind.
            k = drag_len / (s * s)
            ahead = along > 0.0
            compression = np.where(ahead, k * g * along, 0.0).astype(x.dtype)
            wave = 2 * math.pi / WRINKLE_WAVELENGTH_M
            phase = along * wave
            profile = np.cos(phase)
            profile *= WRINKLE_AMPLITUDE_M
            profile += BULGE_PER_STRAIN_M
            h += compression * profile
            if slopes:
                # ∇c = k (g e + along ∇g), ∇g = −g (r − a) / σ²; ∇cos = −wave sin e.
                inv = 1.0 / (s * s)
                cx = np.where(ahead, k * g * (ex - along * dx * inv), 0.0).astype(x.dtype)
                cy = np.where(ahead, k * g * (ey - along * dy * inv), 0.0).astype(x.dtype)
                ripple = compression * np.sin(phase)
                ripple *= WRINKLE_AMPLITUDE_M * wave
                hx += cx * profile - ripple * ex
                hy += cy * profile - ripple * ey
        return h, hx, hy


@dataclass(frozen=True)
class TissueLook:
    """What the deformed patch needs of the static scene, all at the image's size."""

    albedo: U8
    """(rows along y, columns along x, 3) BGR albedo, 0-255 (``texture.tissue_albedo``)."""
    texels_per_m: float
    top: F32
    """(H, W, 3) the undeformed, lit tissue top in grey levels (before it was composited)."""
    visible: F32
    """(H, W) how much of each pixel shows the tissue top (0 behind clamps, fractional at edges)."""
    specular: float
    shininess: float


def _patch_roi(view: PinholeView, deformation: Deformation) -> tuple[int, int, int, int] | None:
    """The image rows and columns ``(c0, c1, r0, r1)`` (end exclusive, a 2 px margin) that the
    deformation's bounds project to, or None when it changes no patch of at least 2 × 2."""
    x0, x1, y0, y1 = deformation.bounds_m()
    if x0 >= x1 or y0 >= y1:
        return None
    corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    px = view.project(corners)
    c0 = max(0, int(np.floor(px[:, 0].min())) - 2)
    c1 = min(view.width, int(np.ceil(px[:, 0].max())) + 3)
    r0 = max(0, int(np.floor(px[:, 1].min())) - 2)
    r1 = min(view.height, int(np.ceil(px[:, 1].max())) + 3)
    if c1 - c0 < 2 or r1 - r0 < 2:
        return None
    return c0, c1, r0, r1


def _grid_step(view: PinholeView, roi_w: int, roi_h: int) -> int:
    """Pixels per coarse-grid sample: about 1.3 mm on the tissue, a few samples per dimple σ
    and per wrinkle (1 for a patch under 8 samples across)."""
    step = max(1, int(1.3e-3 * view.focal_px / float(np.linalg.norm(view.position_m))))
    if min(roi_w, roi_h) < 8 * step:
        step = 1
    return step


def _shaded_fields(
    view: PinholeView, look: TissueLook, deformation: Deformation, u: F64, v: F64
) -> tuple[F32, F32, F32, F32]:
    """At pixels ``(u, v)``: where the deformed surface seen there rests in the albedo texture
    (map x, map y in texels), its diffuse gain and its specular term (grey levels)."""
    d = view.rays(u, v)
    cam = view.position_m
    t0 = -cam[2] / d[..., 2]
    px0 = (cam[0] + t0 * d[..., 0]).astype(np.float32)
    py0 = (cam[1] + t0 * d[..., 1]).astype(np.float32)
    slope_x = (d[..., 0] / d[..., 2]).astype(np.float32)
    slope_y = (d[..., 1] / d[..., 2]).astype(np.float32)
    # Follow each pixel's ray down to the deformed surface (fixed-point steps, the inversion of
    # the in-plane displacement warm-started from the step before).
    x, y = px0, py0
    rest: tuple[F32, F32] | None = None
    for _ in range(2):
        rest = deformation.rest_position(x, y, rest, steps=1)
        h, _, _ = deformation.height(x, y, rest[0], rest[1])
        x = px0 + slope_x * h
        y = py0 + slope_y * h
    rx, ry = deformation.rest_position(x, y, rest, steps=1)
    h, hx, hy = deformation.height(x, y, rx, ry, slopes=True)
    inv_norm = 1.0 / np.sqrt(hx * hx + hy * hy + 1.0)
    diffuse, spec = shade_xyz(
        (x, y, h), (-hx * inv_norm, -hy * inv_norm, inv_norm), cam, look.specular, look.shininess
    )
    depth = np.maximum(-h, 0.0)
    diffuse *= 1.0 - AO_STRENGTH * depth / (depth + AO_DEPTH_M)
    tpm = look.texels_per_m
    map_x = ((rx + TISSUE_LENGTH_M / 2) * tpm - 0.5).astype(np.float32)
    map_y = ((ry + TISSUE_WIDTH_M / 2) * tpm - 0.5).astype(np.float32)
    return map_x, map_y, diffuse.astype(np.float32), (255.0 * spec).astype(np.float32)


def _upsample_fields(
    fields: tuple[F32, F32, F32, F32], size: tuple[int, int], roi: tuple[int, int]
) -> tuple[F32, F32, F32, F32]:
    """The coarse fields resized (bilinear) to ``size`` (w, h), cut to ``roi`` (w, h)."""
    roi_w, roi_h = roi
    coarse = np.stack(fields, axis=-1)
    fine = cv2.resize(coarse, size, interpolation=cv2.INTER_LINEAR)
    up = np.asarray(fine, np.float32)[:roi_h, :roi_w]
    map_x = np.ascontiguousarray(up[..., 0])
    map_y = np.ascontiguousarray(up[..., 1])
    return map_x, map_y, up[..., 2], up[..., 3]


def render_deformation(
    frame: U8, view: PinholeView, look: TissueLook, deformation: Deformation
) -> None:
    """Redraw the patch of ``frame`` (H, W, 3 BGR, in place) that ``deformation`` changes."""
    roi = _patch_roi(view, deformation)
    if roi is None:
        return
    c0, c1, r0, r1 = roi
    roi_w, roi_h = c1 - c0, r1 - r0
    # A coarse grid for the smooth field (pixel centres as cv2.resize places them), upsampled.
    step = _grid_step(view, roi_w, roi_h)
    gw, gh = -(-roi_w // step), -(-roi_h // step)
    us = c0 + (np.arange(gw) + 0.5) * step - 0.5
    vs = r0 + (np.arange(gh) + 0.5) * step - 0.5
    u, v = np.meshgrid(us, vs)
    fields = _shaded_fields(view, look, deformation, u, v)
    if step > 1:
        fields = _upsample_fields(fields, (gw * step, gh * step), (roi_w, roi_h))
    map_x, map_y, gain, spec255 = fields
    colour = np.asarray(
        cv2.remap(look.albedo, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT),
        np.float32,
    )
    colour *= gain[..., None]
    colour += spec255[..., None]
    old = look.top[r0:r1, c0:c1]
    vis = look.visible[r0:r1, c0:c1, None]
    patch = frame[r0:r1, c0:c1].astype(np.float32)
    patch += vis * (colour - old)
    np.clip(patch, 0.0, 255.0, out=patch)
    frame[r0:r1, c0:c1] = (patch + 0.5).astype(np.uint8)
