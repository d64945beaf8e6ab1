"""A fake dVRK PSM: sawSocketStreamer datagrams over UDP, played from a simulated clip.

Per period of the clip's PSM stream (200 Hz) it sends what a real dVRK of the chosen version
sends (``docs/protocols.md``, "dVRK PSM"): one datagram per CRTK read command (or, with
``packed``, all of a period's commands in one object, as streamers before 2022 did); joint
states with ``Name``, ``Position``, ``Velocity``, ``Effort``, ``Timestamp``,
``AutomaticTimestamp``, ``Valid``; ``measured_cp`` with ``Position: {Rotation (row-major 3×3),
Translation}``; ``local/measured_cv`` with ``VelocityLinear``/``VelocityAngular``;
``body/measured_cf`` and ``body/jacobian`` always ``null``; from dVRK 2.4 ``measured_cs``, whose
``Force`` is the clip's wrench estimate rotated into the base frame. Each datagram ends in a
newline.

Timestamps are the clip's dVRK clock (seconds since the dVRK started); when the clip loops they
keep counting. Faults come from a ``FaultPlan``: silence (nothing sent), error windows
(``Valid: false``), random-byte garbage, a "wrong header" (valid JSON that is not one
``{command: payload}`` object), truncated and duplicated datagrams.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Sequence
from typing import Any, Self

import numpy as np

from acquisition.fakes.base import DeviceFake
from acquisition.fakes.faults import FaultInjector, FaultKind, FaultPlan
from acquisition.sim.clip import PsmStream, SimulatedClip
from schemas.rotations import quaternion_to_matrix
from schemas.topics import JAW_JOINT_NAMES, PSM_JOINT_NAMES


def _list(values: Any) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=np.float64).ravel()]


def _joint_payload(
    names: Sequence[str], position: Any, velocity: Any, effort: Any, stamp: float, valid: bool
) -> dict[str, Any]:
    eff = _list(effort)
    return {
        "Name": list(names),
        "Position": _list(position),
        "Velocity": _list(velocity),
        "Effort": eff if eff else None,
        "Timestamp": stamp,
        "AutomaticTimestamp": True,
        "Valid": valid,
    }


#: dVRK versions whose streamer the fake can be: 2.4.0 added ``measured_cs`` (the wrench).
DVRK_VERSIONS: tuple[str, ...] = ("2.3", "2.4")


def _rotate(rotation: Sequence[Sequence[float]], v: Sequence[float]) -> list[float]:
    r = np.asarray(rotation, dtype=np.float64)
    return _list(r @ np.asarray(v, dtype=np.float64))


def streamer_commands(
    psm: PsmStream,
    i: int,
    stamp: float,
    *,
    valid: bool = True,
    arm: str = "PSM2",
    version: str = "2.4",
) -> dict[str, Any]:
    """The read commands' payloads a real streamer sends for sample ``i`` of ``psm``, in the
    order of the shipped streamer configuration (``acquisition/rigs/dvrk/``).

    As the real thing (``docs/protocols.md``): ``body/measured_cf`` and ``body/jacobian`` are
    always ``null`` (no JSON serialiser); ``measured_cs`` exists from 2.4 and carries the
    wrench estimate rotated into the base frame with the same message's ``Position`` rotation,
    and the body twist rotated likewise; its validity flags follow ``valid``.
    """
    if version not in DVRK_VERSIONS:
        raise ValueError(f"dVRK version {version!r}: expected one of {', '.join(DVRK_VERSIONS)}")
    rotation = quaternion_to_matrix(psm.tip_orientation_xyzw[i : i + 1])[0].tolist()
    translation = _list(psm.tip_position_m[i])
    wrench = _list(psm.wrench_estimate[i])
    linear, angular = _list(psm.twist_linear_mps[i]), _list(psm.twist_angular_radps[i])
    stamped = {"Timestamp": stamp, "AutomaticTimestamp": True, "Valid": valid}
    commands: dict[str, Any] = {
        "measured_js": _joint_payload(
            PSM_JOINT_NAMES,
            psm.measured_position[i],
            psm.measured_velocity[i],
            psm.measured_effort[i],
            stamp,
            valid,
        ),
        "setpoint_js": _joint_payload(
            PSM_JOINT_NAMES,
            psm.setpoint_position[i],
            psm.setpoint_velocity[i],
            psm.setpoint_effort[i],
            stamp,
            valid,
        ),
        "jaw/measured_js": _joint_payload(
            JAW_JOINT_NAMES,
            [psm.jaw_measured_position[i]],
            [psm.jaw_measured_velocity[i]],
            [psm.jaw_measured_effort[i]],
            stamp,
            valid,
        ),
        "jaw/setpoint_js": _joint_payload(
            JAW_JOINT_NAMES,
            [psm.jaw_setpoint_position[i]],
            [psm.jaw_setpoint_velocity[i]],
            [psm.jaw_setpoint_effort[i]],
            stamp,
            valid,
        ),
        "measured_cp": {
            "Position": {"Rotation": rotation, "Translation": translation},
            "MovingFrame": arm,
            "ReferenceFrame": f"{arm}_base",
            **stamped,
        },
        "local/measured_cv": {
            "VelocityLinear": linear,
            "VelocityAngular": angular,
            "MovingFrame": arm,
            "ReferenceFrame": arm,
            **stamped,
        },
        "body/measured_cf": None,
        "body/jacobian": None,
    }
    if version == "2.4":
        commands["measured_cs"] = {
            "Position": {"Rotation": rotation, "Translation": translation},
            "PositionIsValid": valid,
            "Velocity": _rotate(rotation, linear) + _rotate(rotation, angular),
            "VelocityIsValid": valid,
            "Force": _rotate(rotation, wrench[:3]) + _rotate(rotation, wrench[3:]),
            "ForceIsValid": valid,
            "Timestamp": stamp,
            "Valid": valid,
        }
    return commands


def streamer_datagrams(
    psm: PsmStream,
    i: int,
    stamp: float,
    *,
    valid: bool = True,
    arm: str = "PSM2",
    version: str = "2.4",
    packed: bool = False,
) -> list[bytes]:
    """The datagrams the streamer sends for sample ``i`` (without the newline): one per command
    (since 2022), or all commands in one object when ``packed`` (the older streamer)."""
    commands = streamer_commands(psm, i, stamp, valid=valid, arm=arm, version=version)
    if packed:
        return [json.dumps(commands, separators=(",", ":")).encode()]
    return [
        json.dumps({name: payload}, separators=(",", ":")).encode()
        for name, payload in commands.items()
    ]


class DvrkFake(DeviceFake):
    """Streams a clip's PSM state to ``host:port`` in real time, like the dVRK's streamer.

    ``start_monotonic_s`` (``time.monotonic()`` seconds) is the instant of the clip's first
    sample, so several fakes of one simulated rig play the same instant together; by default
    the fake starts when ``start()`` is called. Sample times loop with period
    ``clip.truth.clip_seconds`` when ``loop``; otherwise the fake falls silent at the clip's end.
    """

    def __init__(
        self,
        clip: SimulatedClip,
        *,
        host: str = "127.0.0.1",
        port: int = 48051,
        faults: FaultPlan | None = None,
        loop: bool = True,
        start_monotonic_s: float | None = None,
        arm: str = "PSM2",
        version: str = "2.4",
        packed: bool = False,
    ) -> None:
        self.clip = clip
        self.host = host
        self.port = port
        self.injector = FaultInjector(faults or FaultPlan())
        self.loop = loop
        if version not in DVRK_VERSIONS:
            raise ValueError(f"dVRK version {version!r}: expected one of {DVRK_VERSIONS}")
        self.arm = arm
        self.version = version
        self.packed = packed
        self._start_s = start_monotonic_s
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.periods_sent = 0
        self.datagrams_sent = 0
        self.null_duplicates = 0
        """Duplicated datagrams of a ``null`` command: they carry nothing, so a driver cannot
        (and need not) tell them from the original."""
        psm = clip.psm
        n = len(psm.t_s)
        if n == 0:
            raise ValueError(f"clip {clip.clip.name}: no PSM samples to play")
        self._t0 = float(psm.t_s[0])
        period = float(np.median(np.diff(psm.t_s))) if n > 1 else 1.0 / 200.0
        self.loop_period_s = max(float(clip.truth.clip_seconds), float(psm.t_s[-1]) + period)
        dev = psm.device_time_s
        self._device_span_s = float(dev[-1] - dev[0]) + period

    @property
    def address(self) -> str:
        """Where the datagrams go."""
        return f"udp://{self.host}:{self.port}"

    def start(self) -> Self:
        """Start streaming on a background thread; returns ``self``."""
        if self._thread is not None:
            return self
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if self._start_s is None:
            self._start_s = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=f"dvrk-fake:{self.port}")
        self._thread.daemon = True
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop streaming and close the socket; idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _send(self, data: bytes) -> None:
        if self._sock is None:
            return
        try:
            self._sock.sendto(data, (self.host, self.port))
            self.datagrams_sent += 1
        except OSError:
            pass  # nobody listening (ICMP port unreachable): a streamer just carries on

    def _wrong_header(self, body: bytes) -> bytes:
        # Valid JSON that is not one {command: payload} object: the pair as a list.
        command, payload = next(iter(json.loads(body).items()))
        return json.dumps([command, payload], separators=(",", ":")).encode() + b"\n"

    def _run(self) -> None:
        psm = self.clip.psm
        n = len(psm.t_s)
        start = self._start_s if self._start_s is not None else time.monotonic()
        i = 0
        lap = 0
        while not self._stop.is_set():
            if i >= n:
                if not self.loop:
                    return
                i, lap = 0, lap + 1
            t_s = float(psm.t_s[i]) - self._t0 + lap * self.loop_period_s
            delay = start + t_s - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                return
            stamp = float(psm.device_time_s[i]) + lap * self._device_span_s
            error = self.injector.error_at(t_s)
            bodies = streamer_datagrams(
                psm,
                i,
                stamp,
                valid=not error,
                arm=self.arm,
                version=self.version,
                packed=self.packed,
            )
            for kind in self.injector.extras(t_s):
                if kind is FaultKind.GARBAGE:
                    self._send(self.injector.garbage())
                else:
                    self._send(self._wrong_header(bodies[0]))
            sent_any = False
            for body in bodies:
                outs = self.injector.outgoing(body, t_s)
                if len(outs) > 1 and body.endswith(b":null}"):
                    self.null_duplicates += len(outs) - 1
                for out in outs:
                    self._send(out + b"\n")
                    sent_any = True
            if sent_any:
                self.periods_sent += 1
                if error:
                    self.injector.note_error_flagged()
            i += 1
