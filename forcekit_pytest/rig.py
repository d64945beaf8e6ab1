"""``forcekit_rig``'s engine: the fakes of one simulated clip on free loopback ports, with the
rig configuration that records from them, and fault options in the words of ``acq fake``.

This is the one place the plugin starts a ``SimulatedRig``; a test gets the running rig
(``rig.rig_config`` for the drivers or ``record_session``, ``rig.clip`` and ``rig.truth`` for
what the fakes play).
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import ExitStack

from acquisition.fakes.faults import FaultPlan, FaultWindow
from acquisition.fakes.rig import SimulatedRig, simulated_rig_config
from forcekit_pytest import files, params
from schemas.conditions import ClipName
from schemas.rig import RigConfig

#: The devices a fault can be put on (the rig's roles).
DEVICES = ("force_sensor", "psm", "camera")


def small_rig_config(size: tuple[int, int] = params.SIZE) -> RigConfig:
    """The shipped simulated rig with the camera at ``size`` (width, height)."""
    rig = simulated_rig_config()
    camera = rig.camera.model_copy(update={"width": size[0], "height": size[1]})
    return rig.model_copy(update={"camera": camera})


def start_rig(
    stack: ExitStack,
    clip: str = params.DEFAULT_CLIP,
    *,
    device: str = "force_sensor",
    seconds: float = params.SECONDS,
    size: tuple[int, int] = params.SIZE,
    silence: Sequence[tuple[float, float]] = (),
    errors: Sequence[tuple[float, float]] = (),
    garbage_hz: float = 0.0,
    wrong_header_hz: float = 0.0,
    truncate_p: float = 0.0,
    duplicate_p: float = 0.0,
) -> SimulatedRig:
    """Start the fakes of ``clip`` on free loopback ports inside ``stack`` (which stops them).

    Faults go on ``device`` (one of ``DEVICES``): ``silence`` and ``errors`` are
    ``(start_s, duration_s)`` windows of the fake's clock, ``garbage_hz`` and
    ``wrong_header_hz`` rates, ``truncate_p`` and ``duplicate_p`` probabilities per datagram.
    """
    if device not in DEVICES:
        raise ValueError(f"forcekit_rig: device {device!r} is not one of {', '.join(DEVICES)}")
    faults = FaultPlan(
        silences=tuple(FaultWindow(start_s=s, duration_s=d) for s, d in silence),
        error_windows=tuple(FaultWindow(start_s=s, duration_s=d) for s, d in errors),
        garbage_rate_hz=garbage_hz,
        wrong_header_rate_hz=wrong_header_hz,
        truncate_probability=truncate_p,
        duplicate_probability=duplicate_p,
    )
    plans = {device: faults} if not faults.empty else {}
    rig = SimulatedRig(
        ClipName.parse(clip),
        params.SEED,
        small_rig_config(size),
        size,
        clip=files.simulated(clip, seconds, size),
        faults=plans,
        free_ports=True,
    )
    return stack.enter_context(rig)
