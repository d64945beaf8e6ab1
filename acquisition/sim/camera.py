"""The simulated rig's camera: renders what a camera over the tissue stage would film.

Each frame is the view's static scene (``render_stage``: drape, platform, tissue, clamps and
pins, seen from where ``camera_placement`` puts the camera) with the tissue redrawn where the
tool presses or pulls it (``render_tissue``), the instrument's soft shadow and the instrument
itself (``render_tool``: planned for many frames at once by ``render_tool_plan``, drawn by
``render_tool_draw``), then passed through this module's sensor model.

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

from acquisition.sim.camera_placement import camera_view, image_scale, tissue_crop_box
from acquisition.sim.clip import SceneState
from acquisition.sim.errors import SimulationError
from acquisition.sim.render_stage import static_scene
from acquisition.sim.render_tissue import Deformation, render_deformation
from acquisition.sim.render_tool import buried_pieces, tool_pose, tool_poses
from acquisition.sim.render_tool_draw import draw_shadow, draw_tool
from acquisition.sim.render_tool_plan import ToolPlan, plan_tool
from schemas.conditions import Configuration, Material, Tool
from schemas.rotations import matrix_to_quaternion_one
from schemas.session import CropBox, Pose

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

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


_MASK64 = 0xFFFF_FFFF_FFFF_FFFF


def _mix64(x: int) -> int:
    """SplitMix64's finaliser: a 64-bit integer hashed to one with every bit well mixed."""
    x = ((x ^ (x >> 30)) * 0xBF58_476D_1CE4_E5B9) & _MASK64
    x = ((x ^ (x >> 27)) * 0x94D0_49BB_1331_11EB) & _MASK64
    return x ^ (x >> 31)


def frame_draws(seed: int, frame_index: int) -> tuple[float, int, int]:
    """Frame ``frame_index``'s own random draws: a standard normal (its flicker) and the noise
    window's offset (x, y), each in 0 .. ``_NOISE_MARGIN``.

    A hash of (seed, frame) rather than a generator seeded per frame: a few microseconds
    instead of a hundred, and any frame is drawn without the ones before it.
    """
    key = _mix64((seed & _MASK64) ^ 0x5E45_F11C)
    h1 = _mix64((key + (frame_index & _MASK64) * 0x9E37_79B9_7F4A_7C15) & _MASK64)
    h2 = _mix64((h1 + 0x9E37_79B9_7F4A_7C15) & _MASK64)
    u1 = ((h1 >> 11) + 1) / 2.0**53  # (0, 1]
    u2 = (h2 >> 11) / 2.0**53  # [0, 1)
    normal = math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
    span = _NOISE_MARGIN + 1
    return normal, (h2 & 0xFFFF) % span, ((h2 >> 16) & 0xFFFF) % span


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
            orientation_xyzw=matrix_to_quaternion_one(self.view.rotation.tolist()),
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

    def plan_tool(self, tip_m: F64, tip_rotation: F64, rcm_m: F64, jaw_angle_rad: F64) -> ToolPlan:
        """The instrument's drawing in ``n`` scenes at once (``render_tool_plan``), given as
        ``render_tool.tool_poses`` takes them; ``render`` draws one of them."""
        return plan_tool(self.view, tool_poses(self.tool, tip_m, tip_rotation, rcm_m,
                                               jaw_angle_rad))  # fmt: skip

    def render(
        self, scene: SceneState, frame_index: int, plan: ToolPlan | None = None, planned: int = 0
    ) -> U8:
        """The camera frame of ``scene``: (height, width, 3) uint8, BGR.

        ``plan`` (from ``plan_tool``), if given, holds the instrument of ``scene`` as its
        scene ``planned``: a clip plans all its frames at once, which costs far less than
        planning each (the picture is the same but for rounding in the last bits).
        """
        if scene.tool != self.tool or scene.material != self.material:
            raise SimulationError(
                f"camera for {self.material}/{self.tool} asked to render a scene of "
                f"{scene.material}/{scene.tool}"
            )
        # The static scene and noise bank are built on the first frame (and shared, cached,
        # by cameras of the same view), so a camera asked only for its geometry costs nothing.
        static = static_scene(self.configuration, self.material, self.width, self.height)
        noise_pos, noise_neg, grade = _sensor(self.width, self.height, self.seed)
        frame = static.bgr.copy()
        deformation = Deformation.from_scene(scene)
        if deformation is not None:
            render_deformation(frame, self.view, static.look, deformation)
        if plan is None:
            plan, planned = plan_tool(self.view, tool_pose(scene)), 0
        draw_shadow(frame, self.view, plan, planned)
        buried = None
        if deformation is not None:
            pose = plan.pose
            buried = buried_pieces(pose.jaw_corners[planned], pose.shape,
                                   deformation.surface_height)  # fmt: skip
        draw_tool(frame, plan, planned, buried)
        if self._blur_sigma > 0.0:
            frame = np.asarray(cv2.GaussianBlur(frame, (3, 3), self._blur_sigma), np.uint8)
        flicker, ox, oy = frame_draws(self.seed, frame_index)
        gain = 1.0 + FLICKER_SIGMA * min(max(flicker, -3.0), 3.0)
        lit = cv2.multiply(frame, grade, scale=gain * _GRADE_HEADROOM / 255.0)
        win = np.s_[oy : oy + self.height, ox : ox + self.width]
        noisy = cv2.subtract(cv2.add(lit, noise_pos[win]), noise_neg[win])
        out: U8 = np.asarray(noisy, np.uint8)
        return out
