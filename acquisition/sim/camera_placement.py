"""Where the simulated camera stands and what it frames, per configuration.

The camera: a pinhole (focal length 800 px at 960 × 540, scaled with the image size, square
pixels, principal point at the centre) 0.25 m from the tissue centre, looking down at 50° from
the robot's side (−x in the stage frame, where the RCM is), 20° off the robot's plane so that
the shaft crosses the view instead of hiding the contact. From there the whole area the
operator touches (the tissue but its outer 18 × 11 mm) fits the 300 × 300 crop, centred on it
(in L3, where the camera is closest, to within 2 px). The camera moves with the robot base: in
L1-L3 / R1-R3 by ``BASE_SHIFT_X_M`` in x, turning to keep the tissue centred; in Z1-Z3 the stage
drops by ``STAGE_DROP_M`` under a fixed camera (so the camera is that much higher in the stage
frame, looks the same way, and sees the tissue smaller and lower in the image).
"""

from __future__ import annotations

import math

import numpy as np

from acquisition.sim.render_view import PinholeView, look_at, rectangle_corners
from acquisition.sim.rig import TISSUE_LENGTH_M, TISSUE_WIDTH_M
from schemas.conditions import BASE_SHIFT_X_M, STAGE_DROP_M, Configuration
from schemas.session import CropBox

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


def tissue_crop_box(view: PinholeView) -> CropBox:
    """The square crop around the tissue: 300 px at 960 × 540 (scaled), centred on the box of
    the projected area the operator works in (``CROP_AREA_HALF_M``), moved inside the image
    where it would leave it."""
    side = max(1, min(round(REFERENCE_CROP_PX * image_scale(view.width, view.height)),
                      view.width, view.height))  # fmt: skip
    px = view.project(rectangle_corners(*CROP_AREA_HALF_M))
    cx = 0.5 * (float(px[:, 0].min()) + float(px[:, 0].max()))
    cy = 0.5 * (float(px[:, 1].min()) + float(px[:, 1].max()))
    x = min(max(0, round(cx - side / 2)), view.width - side)
    y = min(max(0, round(cy - side / 2)), view.height - side)
    return CropBox(x=x, y=y, width=side, height=side)
