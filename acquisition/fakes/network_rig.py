"""Every fake of one simulated clip as its own network endpoint, as the devices are in a lab.

``NetworkRig`` starts the force sensor's fake (Net F/T over RDT/UDP + HTTP + TCP on free
loopback ports, or the Net CANbus board on a SocketCAN ``vcan`` interface, which another
process can share), the dVRK streamer fake (UDP) and the camera as an MJPEG stream over HTTP
(``acquisition.fakes.mjpeg``), all playing the same instant of the clip from one start.
``rig_config`` is the configuration a recorder in another process uses to reach them, with the
real drivers (``opencv`` for the camera), and ``rig_toml`` writes it as TOML.
"""

from __future__ import annotations

import time
from contextlib import ExitStack
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from acquisition.errors import AcquisitionError
from acquisition.fakes.camera import SimCameraFeed
from acquisition.fakes.mjpeg import MjpegCameraFake
from acquisition.fakes.rig import START_LEAD_S, start_network_fakes
from acquisition.sim.clip import SimulatedClip
from schemas.rig import CameraSettings, NetCANSettings, NetFTSettings, RigConfig

#: Seconds of lead before the clip's first instant, so a recorder can connect to every fake.
NETWORK_START_LEAD_S = max(START_LEAD_S, 0.5)


def vcan_available(channel: str = "vcan0") -> bool:
    """Whether the kernel has the SocketCAN interface ``channel`` up (``/sys/class/net``)."""
    state = Path("/sys/class/net") / channel / "operstate"
    try:
        return state.read_text().strip() in ("up", "unknown")
    except OSError:
        return False


class NetworkRig:
    """Start the fakes of ``clip`` as separate endpoints (context manager).

    ``force_sensor`` is ``netft`` or ``netcan`` (on SocketCAN ``can_channel``, which must
    exist: a ``virtual`` bus reaches only its own process). ``size`` is the camera's
    (width, height); ``dvrk_version`` and ``dvrk_packed`` choose what the streamer sends.
    """

    def __init__(
        self,
        clip: SimulatedClip,
        *,
        force_sensor: str = "netft",
        can_channel: str = "vcan0",
        size: tuple[int, int] = (960, 540),
        dvrk_version: str = "2.4",
        dvrk_packed: bool = False,
        host: str = "127.0.0.1",
    ) -> None:
        if force_sensor not in ("netft", "netcan"):
            raise AcquisitionError(f"fake rig: force sensor {force_sensor!r}: netft or netcan")
        self.clip = clip
        self.force_sensor = force_sensor
        self.can_channel = can_channel
        self.size = size
        self.dvrk_version = dvrk_version
        self.dvrk_packed = dvrk_packed
        self.host = host
        self.camera: MjpegCameraFake | None = None
        self._rig: RigConfig | None = None
        self._stack: ExitStack | None = None

    @property
    def rig_config(self) -> RigConfig:
        """The configuration that reaches the running fakes (inside the ``with`` block)."""
        if self._rig is None:
            raise AcquisitionError("fake rig: not started")
        return self._rig

    def _base_rig(self) -> RigConfig:
        if self.force_sensor == "netft":
            fs: NetFTSettings | NetCANSettings = NetFTSettings(driver="netft", host=self.host)
        else:
            if not vcan_available(self.can_channel):
                raise AcquisitionError(
                    f"fake rig: SocketCAN interface {self.can_channel} is not there (create it: "
                    f"ip link add dev {self.can_channel} type vcan && ip link set up "
                    f"{self.can_channel}); a virtual bus cannot reach another process"
                )
            fs = NetCANSettings(driver="netcan", interface="socketcan", channel=self.can_channel)
        return RigConfig.model_validate(
            {
                "name": f"fake-{self.clip.clip.name}",
                "force_sensor": fs.model_dump(),
                "psm": {"driver": "dvrk", "bind_host": self.host, "port": 48051},
                "camera": {"driver": "opencv", "source": ""},
                "geometry": self.clip.geometry.model_dump(mode="json"),
            }
        )

    def __enter__(self) -> Self:
        stack = ExitStack()
        self._stack = stack
        try:
            self._start(stack)
        except BaseException:
            stack.close()
            self._stack = None
            raise
        return self

    def _start(self, stack: ExitStack) -> None:
        rig = self._base_rig()
        start = time.monotonic() + NETWORK_START_LEAD_S
        _, _, updates = start_network_fakes(
            stack,
            self.clip,
            rig,
            {},
            start,
            free_ports=True,
            dvrk_version=self.dvrk_version,
            dvrk_packed=self.dvrk_packed,
        )
        if self.force_sensor == "netcan":
            from acquisition.fakes.netcan import FakeNetCAN
            from acquisition.fakes.wrench_sources import wrench_source_from_clip

            stack.enter_context(
                FakeNetCAN(
                    wrench_source_from_clip(self.clip),
                    interface="socketcan",
                    channel=self.can_channel,
                    time_origin_s=start,
                )
            )
        camera = MjpegCameraFake(
            SimCameraFeed(self.clip, start_monotonic_s=start), host=self.host, size=self.size
        )
        stack.enter_context(camera)
        self.camera = camera
        width, height = self.size
        updates["camera"] = CameraSettings(
            driver="opencv", source=camera.url, width=width, height=height, rate_hz=30.0
        )
        self._rig = rig.model_copy(update=updates)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._stack is not None:
            self._stack.close()
            self._stack = None


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _toml_table(name: str, table: dict[str, Any], lines: list[str]) -> None:
    scalars = {k: v for k, v in table.items() if v is not None and not isinstance(v, dict)}
    tables = {k: v for k, v in table.items() if isinstance(v, dict)}
    if name:
        lines.extend(["", f"[{name}]"])
    lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
    for key, sub in tables.items():
        _toml_table(f"{name}.{key}" if name else key, sub, lines)


def rig_toml(rig: RigConfig, comment: str = "") -> str:
    """``rig`` as rig-configuration TOML (what ``load_rig_config`` reads back)."""
    lines = [f"# {line}" for line in comment.splitlines()]
    _toml_table("", rig.model_dump(mode="json"), lines)
    return "\n".join(lines).lstrip("\n") + "\n"
