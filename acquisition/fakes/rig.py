"""A whole simulated rig on loopback: one simulated clip drives every device fake of a session.

``SimulatedRig`` simulates the clip once, then starts the force sensor's fake (Net F/T over
RDT/UDP + HTTP + TCP, or the Net CANbus board on a virtual CAN bus), the dVRK streamer fake and
the simulated camera's feed, all playing the same instant of the clip from one shared start, so
force, robot state and images agree. Longer sessions than the simulated clip loop it.

The rig configuration says where each fake listens or sends. ``free_ports=True`` picks free
loopback ports instead (tests, benchmarks, several rigs at once); ``rig_config`` is then the
configuration that points the real drivers at them. The shipped ``acquisition/rigs/
simulated.toml`` (``simulated_rig_config()``) is an all-loopback rig for ``--simulated``.

Besides the fakes, the rig gives the recorder the clip's true contact wrench as one more
stream (``truth_stream``; the stream itself is ``acquisition.fakes.contact_truth``).
"""

from __future__ import annotations

import contextlib
import importlib.resources
import itertools
import json
import os
import socket
import subprocess
import sys
import time
import tomllib
from collections.abc import Mapping
from contextlib import ExitStack
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from acquisition.clock import HostClock
from acquisition.drivers.base import AnyDriver
from acquisition.drivers.sim_camera import published_feed
from acquisition.errors import AcquisitionError
from acquisition.fakes.camera import SimCameraFeed
from acquisition.fakes.contact_truth import ContactTruthStream
from acquisition.fakes.dvrk import DvrkFake
from acquisition.fakes.faults import FaultPlan
from acquisition.fakes.netft import FakeNetFT
from acquisition.fakes.wrench_sources import wrench_source_from_clip
from acquisition.sim.clip import SimulatedClip
from schemas.conditions import ClipName
from schemas.rig import RigConfig, parse_rig_config
from schemas.session import SimulationTruth

#: The shipped all-loopback rig configuration of ``--simulated``.
SIMULATED_RIG_RESOURCE = "simulated.toml"
#: Seconds between starting the fakes and the clip's first instant, so every fake is up.
START_LEAD_S = 0.2
#: The longest clip simulated; longer sessions loop it (s).
MAX_CLIP_SECONDS = 120.0

_feed_names = itertools.count()


def simulated_rig_text() -> str:
    """The TOML text of the shipped simulated rig configuration."""
    return (
        importlib.resources.files("acquisition.rigs")
        .joinpath(SIMULATED_RIG_RESOURCE)
        .read_text(encoding="utf-8")
    )


def simulated_rig_config() -> RigConfig:
    """The shipped simulated rig configuration (all loopback; camera driver ``sim``)."""
    text = simulated_rig_text()
    return parse_rig_config(tomllib.loads(text), f"acquisition/rigs/{SIMULATED_RIG_RESOURCE}")


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port free on ``host`` right now (the OS's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def _loopback(host: str) -> str:
    return "127.0.0.1" if host in ("0.0.0.0", "", "localhost") else host


class SimulatedRig:
    """Start every fake of ``rig`` from one simulation of ``clip_name`` (context manager).

    ``faults`` maps a role (``force_sensor``, ``psm``, ``camera``) to a ``FaultPlan``. ``clip``
    gives an already simulated clip (tests); otherwise ``simulate_clip`` runs on entry with
    ``seed``, ``clip_seconds`` and ``image_size`` (width, height).
    """

    def __init__(
        self,
        clip_name: ClipName,
        seed: int,
        rig: RigConfig,
        image_size: tuple[int, int] = (960, 540),
        *,
        clip_seconds: float = MAX_CLIP_SECONDS,
        faults: Mapping[str, FaultPlan] | None = None,
        clip: SimulatedClip | None = None,
        free_ports: bool = False,
        dvrk_version: str = "2.4",
        dvrk_packed: bool = False,
        fakes_process: bool = False,
    ) -> None:
        if rig.camera.driver != "sim":
            raise AcquisitionError(
                f"simulated rig: [camera] driver must be 'sim', not {rig.camera.driver!r}"
            )
        self.clip_name = clip_name
        self.seed = seed
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.clip_seconds = min(max(clip_seconds, 1.0), MAX_CLIP_SECONDS)
        self.faults = dict(faults or {})
        self.free_ports = free_ports
        self.fakes_process = fakes_process
        self.dvrk_version = dvrk_version
        self.dvrk_packed = dvrk_packed
        self._clip = clip
        self._rig = rig
        self._stack: ExitStack | None = None
        self.start_monotonic_s = 0.0
        self.start_unix_ns = 0
        self.netft: FakeNetFT | None = None
        self.netcan: Any = None
        self.dvrk: DvrkFake | None = None
        self.camera_feed: SimCameraFeed | None = None

    @classmethod
    def for_recording(
        cls,
        clip_name: ClipName,
        seed: int,
        rig: RigConfig,
        image_size: tuple[int, int],
        *,
        duration_s: float | None,
        free_ports: bool,
        faults: Mapping[str, FaultPlan] | None = None,
    ) -> SimulatedRig:
        """The simulated rig ``acq record --simulated`` records from: ``rig`` with its camera
        made the ``sim`` driver at ``image_size`` (width, height), a clip as long as the session
        (at most ``MAX_CLIP_SECONDS``; longer sessions loop it), the network fakes in a child
        process, with ``faults`` per role. ``recording_streams`` gives the streams to record
        beside the rig's devices."""
        width, height = int(image_size[0]), int(image_size[1])
        camera = rig.camera.model_copy(
            update={
                "driver": "sim",
                "source": str(rig.camera.source) if rig.camera.driver == "sim" else "simulated-rig",
                "width": width,
                "height": height,
            }
        )
        clip_s = min(duration_s, MAX_CLIP_SECONDS) if duration_s is not None else MAX_CLIP_SECONDS
        return cls(
            clip_name,
            seed,
            rig.model_copy(update={"camera": camera}),
            (width, height),
            clip_seconds=max(clip_s, 1.0),
            free_ports=free_ports,
            fakes_process=True,
            faults=faults,
        )

    def recording_streams(self, clock: HostClock) -> dict[str, AnyDriver]:
        """Streams recorded beside the rig's devices: the contact truth (``simulation``)."""
        return {"simulation": self.truth_stream(clock)}

    @property
    def clip(self) -> SimulatedClip:
        """The simulated clip (available inside the ``with`` block)."""
        if self._clip is None:
            raise AcquisitionError("simulated rig: not started")
        return self._clip

    @property
    def rig_config(self) -> RigConfig:
        """The configuration that points the real drivers at the running fakes."""
        return self._rig

    @property
    def truth(self) -> SimulationTruth:
        """The clip's truth, with ``start_time_ns`` the UNIX time the fakes' clip started."""
        return self.clip.truth.model_copy(update={"start_time_ns": self.start_unix_ns})

    def __enter__(self) -> Self:
        stack = ExitStack()
        self._stack = stack
        try:
            child = None
            if self.fakes_process and self._rig.force_sensor.driver == "netft":
                child = _FakesProcess(self, stack)  # simulates beside us
            if self._clip is None:
                from acquisition.sim import simulate_clip

                self._clip = simulate_clip(
                    self.clip_name,
                    seed=self.seed,
                    clip_seconds=self.clip_seconds,
                    image_size=self.image_size,
                )
            self._start(stack, child)
        except BaseException:
            stack.close()
            self._stack = None
            raise
        return self

    def _start(self, stack: ExitStack, child: _FakesProcess | None) -> None:
        clip = self.clip
        rig = self._rig
        if child is not None:
            child.wait_ready()
        now = time.monotonic()
        self.start_monotonic_s = now + START_LEAD_S
        self.start_unix_ns = time.time_ns() + int(START_LEAD_S * 1e9)
        updates: dict[str, Any] = {}
        if child is not None:
            updates.update(child.start(self.start_monotonic_s, rig))
        else:
            netft, dvrk, fake_updates = start_network_fakes(
                stack,
                clip,
                rig,
                self.faults,
                self.start_monotonic_s,
                free_ports=self.free_ports,
                dvrk_version=self.dvrk_version,
                dvrk_packed=self.dvrk_packed,
            )
            self.netft, self.dvrk = netft, dvrk
            updates.update(fake_updates)
            if netft is None:
                self.netcan = self._start_netcan(stack, clip, rig)

        cam = rig.camera
        name = str(cam.source)
        if self.free_ports:
            name = f"sim-{os.getpid()}-{next(_feed_names)}"
        feed = SimCameraFeed(
            clip, start_monotonic_s=self.start_monotonic_s, faults=self.faults.get("camera")
        )
        stack.enter_context(published_feed(name, feed))
        self.camera_feed = feed
        updates["camera"] = cam.model_copy(update={"source": name})
        self._rig = rig.model_copy(update=updates)

    def _start_netcan(self, stack: ExitStack, clip: SimulatedClip, rig: RigConfig) -> Any:
        """The Net CANbus fake on the rig's python-can interface and channel."""
        from acquisition.fakes.netcan import FakeNetCAN

        fs = rig.force_sensor
        fake = FakeNetCAN(
            wrench_source_from_clip(clip),
            interface=getattr(fs, "interface", "virtual"),
            channel=getattr(fs, "channel", "netcan-fake"),
            base_id=getattr(fs, "base_id", 0),
            faults=self.faults.get("force_sensor"),
            time_origin_s=self.start_monotonic_s,
        )
        stack.enter_context(fake)
        return fake

    def truth_stream(self, clock: HostClock) -> ContactTruthStream:
        """A stream of the clip's true contact wrench for the recorder (``/simulation/
        contact_wrench``), stamped in true host time; open it inside the ``with`` block."""
        return ContactTruthStream(self.clip, self.start_monotonic_s, self.start_unix_ns, clock)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._stack is not None:
            self._stack.close()
            self._stack = None


def start_network_fakes(
    stack: ExitStack,
    clip: SimulatedClip,
    rig: RigConfig,
    faults: Mapping[str, FaultPlan],
    start_monotonic_s: float,
    *,
    free_ports: bool,
    dvrk_version: str = "2.4",
    dvrk_packed: bool = False,
) -> tuple[FakeNetFT | None, DvrkFake, dict[str, Any]]:
    """Start the Net F/T fake (if the rig's sensor is a Net F/T) and the dVRK fake on ``stack``;
    returns them and the rig-config updates that point the drivers at them."""
    updates: dict[str, Any] = {}
    netft: FakeNetFT | None = None
    fs = rig.force_sensor
    if fs.driver == "netft":
        netft = FakeNetFT(
            wrench_source_from_clip(clip),
            host=_loopback(fs.host),
            rdt_port=0 if free_ports else fs.rdt_port,
            http_port=0 if free_ports else fs.http_port,
            tcp_port=0 if free_ports else fs.calibration_port,
            rate_hz=fs.rate_hz,
            buffer_size=fs.buffer_size,
            faults=faults.get("force_sensor"),
            time_origin_s=start_monotonic_s,
        )
        stack.enter_context(netft)
        updates["force_sensor"] = fs.model_copy(
            update={
                "host": netft.host,
                "rdt_port": netft.rdt_port,
                "http_port": netft.http_port,
                "calibration_port": netft.tcp_port,
            }
        )
    psm = rig.psm
    port = free_udp_port(_loopback(psm.bind_host)) if free_ports else psm.port
    updates["psm"] = psm.model_copy(update={"port": port})
    dvrk = DvrkFake(
        clip,
        host=_loopback(psm.bind_host),
        port=port,
        faults=faults.get("psm"),
        start_monotonic_s=start_monotonic_s,
        arm=psm.arm,
        version=dvrk_version,
        packed=dvrk_packed,
    )
    stack.enter_context(dvrk)
    return netft, dvrk, updates


class _FakesProcess:
    """The Net F/T and dVRK fakes in a child process (``python -m acquisition.fakes.rig``), so
    their Python work does not compete with the recorder for its interpreter lock.

    Protocol on the child's stdin/stdout, one line each: parent sends the spec (JSON); child
    answers ``ready`` once it has simulated the same clip (same seed: identical streams); parent
    sends ``start <time.monotonic() s>`` (CLOCK_MONOTONIC is system-wide); child answers the
    rig-config updates (JSON) once its fakes listen; parent closing stdin stops it.
    """

    def __init__(self, rig: SimulatedRig, stack: ExitStack) -> None:
        root = str(Path(__file__).resolve().parents[2])
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]),
        }
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "acquisition.fakes.rig"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        stack.callback(self.stop)
        spec = {
            "clip": rig.clip_name.name,
            "seed": rig.seed,
            "clip_seconds": rig.clip_seconds,
            "rig": rig.rig_config.model_dump(mode="json"),
            "faults": {k: v.model_dump(mode="json") for k, v in rig.faults.items()},
            "free_ports": rig.free_ports,
            "dvrk_version": rig.dvrk_version,
            "dvrk_packed": rig.dvrk_packed,
        }
        self._send(json.dumps(spec))

    def _send(self, line: str) -> None:
        if self._proc.stdin is None:
            raise AcquisitionError("simulated rig: the fakes' process has no stdin")
        try:
            self._proc.stdin.write(line + "\n")
            self._proc.stdin.flush()
        except OSError as exc:
            raise AcquisitionError(f"simulated rig: the fakes' process died: {exc}") from exc

    def _read(self) -> str:
        line = self._proc.stdout.readline() if self._proc.stdout is not None else ""
        if not line:
            code = self._proc.wait(10)
            raise AcquisitionError(f"simulated rig: the fakes' process exited ({code})")
        return line.strip()

    def wait_ready(self) -> None:
        line = self._read()
        if line != "ready":
            raise AcquisitionError(f"simulated rig: unexpected answer from the fakes: {line!r}")

    def start(self, start_monotonic_s: float, rig: RigConfig) -> dict[str, Any]:
        self._send(f"start {start_monotonic_s!r}")
        raw = json.loads(self._read())
        updates: dict[str, Any] = {}
        if "force_sensor" in raw:
            updates["force_sensor"] = rig.force_sensor.model_validate(raw["force_sensor"])
        updates["psm"] = rig.psm.model_validate(raw["psm"])
        return updates

    def stop(self) -> None:
        if self._proc.stdin is not None and not self._proc.stdin.closed:
            with contextlib.suppress(OSError):
                self._proc.stdin.close()
        try:
            self._proc.wait(10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(10)
        if self._proc.stdout is not None:
            self._proc.stdout.close()


def _child_main() -> int:
    """The fakes' process: see ``_FakesProcess``."""
    import signal

    from acquisition.sim import simulate_clip

    # Ctrl-C in a terminal reaches the whole process group: the recorder decides when we stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    spec = json.loads(sys.stdin.readline())
    rig = RigConfig.model_validate(spec["rig"])
    faults = {k: FaultPlan.model_validate(v) for k, v in spec["faults"].items()}
    clip = simulate_clip(
        ClipName.parse(spec["clip"]),
        seed=int(spec["seed"]),
        clip_seconds=float(spec["clip_seconds"]),
        image_size=(32, 18),  # the physics does not depend on it; this process renders nothing
    )
    print("ready", flush=True)
    command, _, value = sys.stdin.readline().partition(" ")
    if command != "start":
        return 2
    with ExitStack() as stack:
        _, _, updates = start_network_fakes(
            stack,
            clip,
            rig,
            faults,
            float(value),
            free_ports=bool(spec["free_ports"]),
            dvrk_version=str(spec["dvrk_version"]),
            dvrk_packed=bool(spec["dvrk_packed"]),
        )
        print(json.dumps({k: v.model_dump(mode="json") for k, v in updates.items()}), flush=True)
        while sys.stdin.readline():
            pass  # until the parent closes our stdin
    return 0


if __name__ == "__main__":
    sys.exit(_child_main())
