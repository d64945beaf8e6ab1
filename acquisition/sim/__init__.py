"""The simulated rig: a PSM palpating and pulling silicone tissue on a force sensor, filmed.

``simulate_clip`` produces every stream the real rig's devices would deliver (force sensor
1 kHz, dVRK PSM 200 Hz, camera 30 Hz) with their own clocks and delays, plus the truth a test
needs (contact wrench, clock offsets and drifts, physics parameters). ``docs/simulation.md``
says what it models; each module documents the numbers it chose.
"""

from __future__ import annotations

from acquisition.sim.clip import (
    CameraStream,
    ContactTruth,
    ForceStream,
    PsmStream,
    SceneState,
    SimulatedClip,
)
from acquisition.sim.errors import SimulationError
from acquisition.sim.simulate import simulate_clip

__all__ = [
    "CameraStream",
    "ContactTruth",
    "ForceStream",
    "PsmStream",
    "SceneState",
    "SimulatedClip",
    "SimulationError",
    "simulate_clip",
]
