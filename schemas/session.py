"""Session metadata (contract 1's ``session`` and ``simulation`` metadata records).

Frames: the *stage frame* has its origin at the centre of the undeformed tissue's top surface,
x along the tissue's long side, y along its short side, z up out of the tissue. Its axes are
parallel to the PSM base frame's. The *sensor frame* has the stage frame's axes and its origin
at the centre of the force sensor's platform, below the tissue.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.conditions import ClipField, Condition

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Quat = Annotated[list[float], Field(min_length=4, max_length=4, description="x, y, z, w")]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CropBox(_Model):
    """An axis-aligned box in image pixels: top-left corner, width and height."""

    x: Annotated[int, Field(ge=0)]
    y: Annotated[int, Field(ge=0)]
    width: Annotated[int, Field(gt=0)]
    height: Annotated[int, Field(gt=0)]

    @classmethod
    def parse(cls, text: str) -> CropBox:
        """Parse ``X,Y,W,H`` as given on a command line."""
        from schemas.errors import SchemaError

        parts = text.split(",")
        try:
            x, y, w, h = (int(p) for p in parts)
        except ValueError as exc:
            raise SchemaError(f"crop box {text!r}: expected X,Y,W,H in whole pixels") from exc
        return cls(x=x, y=y, width=w, height=h)

    def fits(self, width: int, height: int) -> bool:
        """Whether the box lies inside a ``width`` × ``height`` image."""
        return self.x + self.width <= width and self.y + self.height <= height


class Pose(_Model):
    """A rigid pose: position (m) and orientation quaternion (x, y, z, w)."""

    position_m: Vec3
    orientation_xyzw: Quat


class RigGeometry(_Model):
    """Where things stand on the rig for this session."""

    camera_pose: Pose = Field(description="Camera optical frame in the stage frame (z forward).")
    camera_focal_px: float | None = Field(default=None, description="Focal length, pixels.")
    image_width: Annotated[int, Field(gt=0)]
    image_height: Annotated[int, Field(gt=0)]
    robot_base_offset_m: Vec3 = Field(
        description="Shift of the robot base (and camera) from configuration C, base frame."
    )
    stage_drop_m: float = Field(ge=0.0, description="How far the stage is lowered from C, m.")
    tissue_crop_box: CropBox = Field(description="The tissue's box in the camera image, pixels.")

    @classmethod
    def placeholder(cls, width: int, height: int, focal_px: float | None = None) -> RigGeometry:
        """The geometry of a rig that gives none (a real rig not yet measured, an imported bag):
        a 300×300 tissue box (scaled from the study's 960×540) centred in the image, the camera
        0.2 m above the stage looking straight down. Configure the measured one, or crop with
        ``acq curate --crop``."""
        side = max(1, min(round(300 * width / 960), width, height))
        return cls(
            camera_pose=Pose(position_m=[0.0, 0.0, 0.2], orientation_xyzw=[1.0, 0.0, 0.0, 0.0]),
            camera_focal_px=focal_px,
            image_width=width,
            image_height=height,
            robot_base_offset_m=[0.0, 0.0, 0.0],
            stage_drop_m=0.0,
            tissue_crop_box=CropBox(
                x=(width - side) // 2, y=(height - side) // 2, width=side, height=side
            ),
        )

    @model_validator(mode="after")
    def _crop_inside(self) -> RigGeometry:
        if not self.tissue_crop_box.fits(self.image_width, self.image_height):
            raise ValueError(
                f"tissue_crop_box {self.tissue_crop_box} does not fit the "
                f"{self.image_width}x{self.image_height} image"
            )
        return self


class DeviceInfo(_Model):
    """What the session knows of one device, as the device reported it."""

    driver: str
    address: str = ""
    serial: str = ""
    firmware: str = ""
    model: str = ""
    streams: dict[str, str] = Field(
        default_factory=dict,
        description=(
            "How topics of this device were obtained, where not simply received: computed "
            "(and from what), converted, or absent (and why)."
        ),
    )


class SessionInfo(_Model):
    """The ``session`` metadata record of a session file."""

    clip: ClipField
    operator: str = ""
    notes: str = ""
    start_time_ns: int = Field(ge=0, description="Host UNIX time (ns) the session started.")
    rig: RigGeometry
    devices: dict[str, DeviceInfo] = Field(default_factory=dict)
    software_version: str
    simulated: bool = False
    latency_s: dict[str, float] = Field(
        default_factory=dict,
        description=(
            "Known constant delivery latency per device (s), e.g. the camera's exposure and "
            "read-out before transfer, measured once per rig. Receive times cannot tell a "
            "constant latency from a clock offset, so curation subtracts it before fitting."
        ),
    )

    @property
    def condition(self) -> Condition:
        """The scoring condition of this clip."""
        return self.clip.condition


class ClockTruth(_Model):
    """One simulated device clock against true host time.

    ``device_time_s = offset_s + (1 + drift_ppm·1e-6) · (t − t_start)``, with ``t`` the true host
    time (s) of the sample instant and ``t_start`` the session start; the host receives the
    sample at ``t + delay`` with ``delay ≥ 0``.
    """

    offset_s: float
    drift_ppm: float
    delay_mean_s: float = Field(ge=0.0)
    delay_spike_probability: float = Field(default=0.0, ge=0.0, le=1.0)


class SimulationTruth(_Model):
    """The ``simulation`` metadata record: what a test needs to check curation against."""

    seed: int
    clip_seconds: float = Field(gt=0.0)
    start_time_ns: int = Field(ge=0, description="True host UNIX time (ns) of t_start.")
    clocks: dict[str, ClockTruth] = Field(description="Per device: force_sensor, psm, camera.")
    parameters: dict[str, float | str] = Field(
        default_factory=dict, description="Physics parameters of this clip (stiffness, ...)."
    )
