"""The rig configuration (a TOML file): which driver speaks to each device, and its settings.

Example::

    [force_sensor]
    driver = "netft"          # ATI Net F/T over RDT/UDP
    host = "192.168.1.1"
    rate_hz = 1000

    [psm]
    driver = "dvrk"           # sawSocketStreamer JSON over UDP
    port = 48051

    [camera]
    driver = "opencv"
    source = 0
    width = 960
    height = 540
    encoding = "png"

Driver names are keys of the acquisition package's driver registry; this module only checks
the shape of each device's settings. ``load_rig_config`` turns any mistake into a
``RigConfigError`` naming the file, the key and what was expected.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from schemas.errors import SchemaError
from schemas.session import RigGeometry

Port = Annotated[int, Field(ge=1, le=65535)]


class _Settings(BaseModel):
    model_config = ConfigDict(extra="forbid")


class NetFTSettings(_Settings):
    """ATI Net F/T (RDT over UDP; calibration over HTTP or TCP 49151)."""

    driver: Literal["netft"]
    host: str = Field(description="The Net F/T's address (IPv4 or name).")
    rdt_port: Port = 49152
    http_port: Port = 80
    calibration_port: Port = 49151
    calibration_source: Literal["http", "tcp"] = Field(
        default="http", description="Where counts-per-unit are read: /netftapi2.xml or TCP."
    )
    rate_hz: Annotated[int, Field(ge=1, le=7000)] = 1000
    buffer_size: Annotated[int, Field(ge=1, le=40)] = Field(
        default=1, description="Records per datagram (comrdtbsiz); 1 = real-time mode."
    )
    bias_on_start: bool = True
    silence_timeout_s: Annotated[float, Field(gt=0)] = 0.5
    local_port: Annotated[int, Field(ge=0, le=65535)] = Field(
        default=0, description="Local UDP port to receive on; 0 lets the system choose."
    )


class NetCANSettings(_Settings):
    """ATI Net CANbus OEM board over python-can."""

    driver: Literal["netcan"]
    interface: str = Field(default="socketcan", description="python-can interface name.")
    channel: str = "can0"
    bitrate: int | None = None
    base_id: Annotated[int, Field(ge=0, le=0x7F)] = Field(
        default=0, description="The board's base ID; frames use (base_id << 4) | opcode."
    )
    rate_hz: Annotated[float, Field(gt=0, le=2000)] = 1000.0
    timeout_s: Annotated[float, Field(gt=0)] = 0.05

    @property
    def silence_timeout_s(self) -> float:
        """Seconds without a reply before the board counts as silent: five polls, ≥ 0.5 s."""
        return max(0.5, 5.0 / self.rate_hz)


class DvrkSettings(_Settings):
    """The dVRK's sawSocketStreamer: JSON datagrams over UDP, one per CRTK command per period."""

    driver: Literal["dvrk"]
    bind_host: str = Field(default="0.0.0.0", description="Local address the streamer sends to.")
    port: Port = 48051
    arm: str = "PSM2"
    rate_hz: Annotated[float, Field(gt=0)] = 200.0
    silence_timeout_s: Annotated[float, Field(gt=0)] = 0.5
    tool: Literal["T1", "T2"] | None = Field(
        default=None,
        description=(
            "The mounted tool, whose kinematic model gives the body Jacobian from measured_js; "
            "unset: the recorder takes it from the clip's name."
        ),
    )


class CameraSettings(_Settings):
    """A camera: OpenCV's ``VideoCapture``, or ``sim``, the simulated rig's camera fake."""

    driver: Literal["opencv", "sim"]
    source: int | str = Field(
        default=0, description="Device index, V4L2 path, GStreamer/FFmpeg URL or video file."
    )
    width: Annotated[int, Field(gt=0)] = 960
    height: Annotated[int, Field(gt=0)] = 540
    rate_hz: Annotated[float, Field(gt=0)] = 30.0
    encoding: Literal["png", "jpeg"] = "png"
    latency_s: Annotated[float, Field(ge=0)] = Field(
        default=0.0, description="Measured exposure-to-delivery latency of the camera, s."
    )
    png_level: Annotated[int, Field(ge=0, le=9)] = 1
    jpeg_quality: Annotated[int, Field(ge=1, le=100)] = 95

    @property
    def silence_timeout_s(self) -> float:
        """Seconds without a frame before the camera counts as silent: five frames, ≥ 0.5 s."""
        return max(0.5, 5.0 / self.rate_hz)


ForceSensorSettings = Annotated[NetFTSettings | NetCANSettings, Field(discriminator="driver")]


class RecorderSettings(_Settings):
    """How the recorder buffers and writes."""

    queue_size: Annotated[int, Field(gt=0)] = 4096
    image_queue_size: Annotated[int, Field(gt=0)] = 64
    chunk_seconds: Annotated[float, Field(gt=0, le=1.0)] = 1.0
    encoder_threads: Annotated[int, Field(ge=1, le=8)] = 2


class RigConfig(_Settings):
    """A whole rig: one force sensor, one PSM, one camera, and the recorder's settings."""

    name: str = "rig"
    force_sensor: ForceSensorSettings
    psm: DvrkSettings
    camera: CameraSettings
    recorder: RecorderSettings = Field(default_factory=RecorderSettings)
    geometry: RigGeometry | None = Field(
        default=None,
        description="The rig as measured: camera pose, tissue crop box, ...; sessions carry it.",
    )


class RigConfigError(SchemaError):
    """A rig configuration file that cannot be used; the message names file, key, expectation."""


def _location(loc: tuple[int | str, ...]) -> str:
    # Drop discriminator tags pydantic inserts (e.g. "netft") so the key reads as in the file.
    return ".".join(str(p) for p in loc if p not in {"netft", "netcan"}) or "(top level)"


def parse_rig_config(data: dict[str, Any], source: str = "<rig config>") -> RigConfig:
    """Validate an already-parsed TOML table; errors name ``source`` and the key."""
    try:
        return RigConfig.model_validate(data)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            where = _location(tuple(err["loc"]))
            got = err.get("input")
            shown = "" if isinstance(got, dict) else f" (got {got!r})"
            lines.append(f"{source}: {where}: {err['msg']}{shown}")
        raise RigConfigError("\n".join(lines)) from exc


def load_rig_config(path: Path) -> RigConfig:
    """Read and validate a rig configuration TOML file."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise RigConfigError(f"{path}: cannot read rig configuration: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise RigConfigError(
            f"{path}: rig configuration is not UTF-8 text (byte {exc.start}: {exc.reason})"
        ) from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RigConfigError(f"{path}: not valid TOML: {exc}") from exc
    return parse_rig_config(data, str(path))
