"""Drawing one frame's instrument and shadow from its plan (``render_tool_plan``).

Everything geometric was worked out beforehand for all frames at once; what is left per frame
is OpenCV's filling of the planned polygons (which releases the GIL) and a few small loops.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt

from acquisition.sim.render_tool import SHADOW_STRENGTH
from acquisition.sim.render_tool_plan import SHAFT, WRIST, Cylinder, ToolPlan
from acquisition.sim.render_view import DRAW_SHIFT, PinholeView, fixed_point

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
#: The shadow's darkening in 1/256 steps.
_SHADOW_256 = round(SHADOW_STRENGTH * 256)


def _draw_cylinder(img: U8, cylinder: Cylinder, i: int) -> None:
    """Frame ``i`` of ``cylinder``: its strips, then its anti-aliased silhouette edges."""
    if not cylinder.drawn[i]:
        return
    strips = cylinder.strips[i]
    colours = cylinder.colours[i].tolist()
    for k, c in enumerate(colours):
        cv2.fillConvexPoly(img, strips[k], c, cv2.LINE_8, DRAW_SHIFT)
    p = cylinder.rims[i].tolist()
    for j, c in ((0, colours[0]), (2, colours[-1])):
        cv2.line(img, p[j], p[j + 1], c, 1, cv2.LINE_AA, DRAW_SHIFT)


def draw_tool(img: U8, plan: ToolPlan, i: int, buried: npt.NDArray[np.bool_] | None = None) -> None:
    """Draw frame ``i`` of the instrument over ``img`` (H, W, 3 BGR, in place).

    ``buried`` (one flag per jaw piece) marks pieces sunk below the pressed surface, which the
    tissue hides: a deeper press buries more of the jaws, as on the rig.
    """
    n = plan.pose.shape.segments
    windows = plan.windows[i]
    under: tuple[U8, int, int] | None = None
    if windows.shape[0]:
        # What the fenestrae will show: a copy of the image under them, taken before drawing.
        x0 = max(0, math.floor(float(windows[..., 0].min())))
        y0 = max(0, math.floor(float(windows[..., 1].min())))
        x1 = min(img.shape[1], math.ceil(float(windows[..., 0].max())) + 1)
        y1 = min(img.shape[0], math.ceil(float(windows[..., 1].max())) + 1)
        if x1 > x0 and y1 > y0:
            under = (img[y0:y1, x0:x1].copy(), x0, y0)
    jaws = plan.jaws[i]
    colours = plan.jaw_colours[i].tolist()
    hidden = plan.jaw_near[i] if buried is None else plan.jaw_near[i] | buried
    skip = hidden.tolist()
    for part in plan.order[i].tolist():
        if part == SHAFT:
            _draw_cylinder(img, plan.shaft, i)
            # The steel collar at the shaft's distal end, where the wrist's cables enter.
            _draw_cylinder(img, plan.collar, i)
        elif part == WRIST:
            _draw_cylinder(img, plan.clevis, i)
        elif not skip[part]:
            cv2.fillConvexPoly(img, cv2.convexHull(jaws[part]), colours[part], cv2.LINE_AA,
                               DRAW_SHIFT)  # fmt: skip
            if under is not None and part % n == n - 1:
                _cut_window(img, under, windows[part // n])


def _cut_window(img: U8, under: tuple[U8, int, int], px: F64) -> None:
    """Show what lies behind a jaw's fenestra (corners ``px`` (4, 2), darkened by the window's
    walls); ``under`` is a patch of the image before the tool was drawn and its top-left."""
    patch, ux, uy = under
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


def _shadow_mask(view: PinholeView, plan: ToolPlan, i: int) -> U8 | None:
    """Frame ``i``'s shadow polygons filled into a mask ``scale`` times smaller than the image
    (darkness 0-255), or None when none of them is in view."""
    shadow = plan.shadow
    scale = shadow.scale
    mask = np.zeros((-(-view.height // scale), -(-view.width // scale)), np.uint8)
    drawn = False
    quads = shadow.quads[i]
    for k, (value, seen) in enumerate(
        zip(shadow.quad_darkness[i].tolist(), shadow.quad_seen[i].tolist(), strict=True)
    ):
        if seen:
            cv2.fillConvexPoly(mask, cv2.convexHull(quads[k]), value, cv2.LINE_AA, DRAW_SHIFT)
            drawn = True
    boxes = shadow.boxes[i]
    for k, seen in enumerate(shadow.box_seen[i].tolist()):
        if seen:
            cv2.fillConvexPoly(mask, cv2.convexHull(boxes[k]), 255, cv2.LINE_AA, DRAW_SHIFT)
            drawn = True
    return mask if drawn else None


def draw_shadow(img: U8, view: PinholeView, plan: ToolPlan, i: int) -> None:
    """Darken ``img`` (in place) where frame ``i``'s instrument shadows the tissue and
    platform."""
    mask = _shadow_mask(view, plan, i)
    if mask is None:
        return
    scale = plan.shadow.scale
    px_per_m = view.focal_px / math.sqrt(float(view.position_m @ view.position_m)) / scale
    soft = np.asarray(cv2.GaussianBlur(mask, (0, 0), max(0.4, 0.0012 * px_per_m)), np.uint8)
    x0, y0, w, h = cv2.boundingRect(np.asarray(soft > 2, np.uint8))
    if w == 0 or h == 0:
        return
    x1, y1 = x0 + w, y0 + h
    fy0, fy1 = y0 * scale, min(view.height, y1 * scale)
    fx0, fx1 = x0 * scale, min(view.width, x1 * scale)
    if fy1 <= fy0 or fx1 <= fx0:
        return
    # Upsample the shadow's box, mapped pixel-centre to pixel-centre.
    up = cv2.resize(
        soft[y0:y1, x0:x1], ((x1 - x0) * scale, (y1 - y0) * scale), interpolation=cv2.INTER_LINEAR
    )[: fy1 - fy0, : fx1 - fx0]
    factor = (255 - ((up.astype(np.uint16) * _SHADOW_256) >> 8)).astype(np.uint8)
    roi = img[fy0:fy1, fx0:fx1]
    img[fy0:fy1, fx0:fx1] = cv2.multiply(
        roi, cv2.cvtColor(factor, cv2.COLOR_GRAY2BGR), scale=1.0 / 255.0
    )
