"""The simulated clip's true contact wrench as a recorder stream, beside the rig's devices.

A simulated session records what no real device gives: the contact wrench the simulation
applied, at 1 kHz in the sensor frame, as ``/simulation/contact_wrench`` (contract 1), so that
alignment can be tested against the truth. ``ContactTruthStream`` plays it from the clip on
the fakes' clock (``acquisition.fakes.rig.SimulatedRig`` starts both from one instant and
hands the recorder this stream). It is a ``Driver``, so the recorder treats it as any stream,
but it reads the clip directly, with no wire in between, and is not in the driver registry.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from acquisition.clock import HostClock
from acquisition.drivers.base import Driver, Frame, Sample
from acquisition.errors import DeviceConnectionError
from acquisition.sim.clip import SimulatedClip
from schemas.messages import WrenchSample
from schemas.topics import SIM_CONTACT


@dataclass(frozen=True)
class TruthStreamSettings:
    """Settings of the contact-truth stream: only how long it may stay quiet (s)."""

    silence_timeout_s: float = 0.5


class ContactTruthStream(Driver[TruthStreamSettings]):
    """The simulated clip's true contact wrench (1 kHz, sensor frame) as a recorder stream.

    Not a device (not in the driver registry): a simulated session's ground truth for testing
    alignment, as contract 1's ``/simulation/contact_wrench``. Each sample is delivered once
    its true time has come and stamped with it (``log_time`` = the fakes' start + ``t_s``, UNIX
    ns), ``device_time_s`` = true seconds since the start; the clip loops as the fakes do.
    """

    name: ClassVar[str] = "simulation-truth"
    device: ClassVar[str] = "simulation"

    def __init__(
        self, clip: SimulatedClip, start_monotonic_s: float, start_unix_ns: int, clock: HostClock
    ) -> None:
        super().__init__(TruthStreamSettings(), clock)
        self.clip = clip
        self._start_s = start_monotonic_s
        self._start_ns = start_unix_ns
        t = np.asarray(clip.contact.t_s, dtype=np.float64)
        self._t = t - t[0]
        period = float(np.median(np.diff(t))) if len(t) > 1 else 1e-3
        self._loop_s = max(float(clip.truth.clip_seconds), float(self._t[-1]) + period)
        self._i = 0
        self._lap = 0
        self._seq = 0

    def address(self) -> str:
        return f"sim:{self.clip.clip.name}/contact"

    def _open(self) -> None:
        if len(self._t) == 0:
            raise DeviceConnectionError(f"{self.describe()}: the clip has no contact truth")
        elapsed = max(time.monotonic() - self._start_s, 0.0)
        self._lap = int(elapsed // self._loop_s)
        self._i = int(np.searchsorted(self._t, elapsed - self._lap * self._loop_s))

    def _recv(self, timeout_s: float) -> list[Sample | Frame]:
        time.sleep(max(min(timeout_s, 0.05), 0.0))
        now_t = time.monotonic() - self._start_s
        out: list[Sample | Frame] = []
        force, torque = self.clip.contact.force_n, self.clip.contact.torque_nm
        while len(out) < 5000:
            if self._i >= len(self._t):
                self._i, self._lap = 0, self._lap + 1
            t_s = float(self._t[self._i]) + self._lap * self._loop_s
            if t_s > now_t:
                break
            msg = WrenchSample(
                frame_id="sensor",
                device_time_s=t_s,
                force_n=[float(v) for v in force[self._i]],
                torque_nm=[float(v) for v in torque[self._i]],
            )
            out.append(Sample(SIM_CONTACT, msg, self._start_ns + round(t_s * 1e9), self._seq))
            self._seq += 1
            self._i += 1
        self.counters.add(received=len(out))
        return out

    def _close(self) -> None:
        pass
