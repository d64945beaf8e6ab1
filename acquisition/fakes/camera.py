"""The simulated rig's camera feed: a simulated clip's rendered frames, on its camera clock.

The ``sim`` camera driver (``acquisition.drivers.sim_camera``) reads a feed published under a
name; ``SimCameraFeed`` is that feed for a simulated clip: frames due at the clip's frame times
(30 Hz with the clip's jitter) from ``start_monotonic_s``, stamped with the clip's camera
clock, looping, silent in the silence windows of its ``FaultPlan``. ``acq fake camera``
(``acquisition.fakes.mjpeg``) serves the same feed over HTTP for the OpenCV driver.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from acquisition.fakes.faults import FaultPlan
from acquisition.sim.clip import SimulatedClip


@dataclass
class SimCameraFeed:
    """A clip's camera, playing from ``start_monotonic_s`` (``time.monotonic()`` seconds)."""

    clip: SimulatedClip
    start_monotonic_s: float = field(default_factory=time.monotonic)
    loop: bool = True
    faults: FaultPlan | None = None
    max_late_s: float = 1.0

    @property
    def loop_period_s(self) -> float:
        """How long one pass of the clip lasts, s."""
        t = self.clip.camera.t_s
        period = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / 30.0
        return max(float(self.clip.truth.clip_seconds), float(t[-1]) + period)

    def frame_times_s(self) -> npt.NDArray[np.float64]:
        """Seconds after the start at which each frame of one pass is due."""
        t = np.asarray(self.clip.camera.t_s, dtype=np.float64)
        return t - t[0] if len(t) else t

    def device_times_s(self) -> npt.NDArray[np.float64]:
        """The clip's camera clock per frame, s."""
        return np.asarray(self.clip.camera.device_time_s, dtype=np.float64)

    def render(self, i: int) -> npt.NDArray[np.uint8]:
        """Frame ``i`` of the clip, BGR."""
        image: npt.NDArray[np.uint8] = self.clip.render(i)
        return image

    def silent_at(self, t_s: float) -> bool:
        """Whether a silence window of the fault plan covers ``t_s``."""
        plan = self.faults
        return plan is not None and any(w.contains(t_s) for w in plan.silences)
