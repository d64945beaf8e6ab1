"""What a session needs before the recorder starts: where its file goes (never over another
session), the rig's drivers from the registry, and the metadata a rig configuration may leave
out (geometry, latencies), plus the media types of the files attached to it.

Lengths are in metres, image sizes in pixels, latencies in seconds.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from acquisition.clock import HostClock
from acquisition.drivers.base import AnyDriver, driver_class
from schemas.conditions import ClipName
from schemas.rig import RigConfig
from schemas.session import RigGeometry, SimulationTruth
from sessions.errors import SessionExistsError
from sessions.files import partial_path


def load_builtin_drivers() -> None:
    """Import the driver package so every driver registers itself (netft, netcan, dvrk, opencv,
    sim). A driver module that fails to import raises: a missing driver is an error here, not
    a rig configuration that later names an unknown driver."""
    importlib.import_module("acquisition.drivers")


def make_drivers(rig: RigConfig, clock: HostClock) -> dict[str, AnyDriver]:
    """The rig's three drivers, by role, from the registry (not yet opened)."""
    load_builtin_drivers()
    return {
        "force_sensor": driver_class(rig.force_sensor.driver)(rig.force_sensor, clock),
        "psm": driver_class(rig.psm.driver)(rig.psm, clock),
        "camera": driver_class(rig.camera.driver)(rig.camera, clock),
    }


def session_path(out_dir: Path, clip: ClipName) -> Path:
    """Where the session of ``clip`` goes in ``out_dir``: ``OUT/CLIP.mcap``."""
    return Path(out_dir) / f"{clip.name}.mcap"


def ensure_no_session(path: Path) -> None:
    """Raise ``SessionExistsError`` if ``path`` or its ``.partial`` file exists (never
    overwrite a session); the one check, made before any device or fake is started."""
    for p in (path, partial_path(path)):
        if p.exists():
            raise SessionExistsError(f"{p}: a session file is already there; not overwriting")


def device_latencies(rig: RigConfig, truth: SimulationTruth | None) -> dict[str, float]:
    """Known constant latencies for the session metadata: the rig's calibrated camera latency,
    or, for the simulated rig, the exposure delay it simulates."""
    if truth is not None:
        return {"camera": float(truth.parameters.get("camera_exposure_delay_s", 0.0))}
    return {"camera": rig.camera.latency_s}


def default_geometry(rig: RigConfig) -> RigGeometry:
    """Rig geometry of a real rig when none is configured: ``RigGeometry.placeholder`` at the
    camera's size, with the study's 800 px focal length at 960×540 scaled to it. A
    placeholder: measure and configure it."""
    width, height = rig.camera.width, rig.camera.height
    return RigGeometry.placeholder(width, height, focal_px=800.0 * width / 960)


def media_type(name: str) -> str:
    """The media type of an attachment, from its file name (rig configuration, calibration)."""
    if name.endswith(".toml"):
        return "application/toml"
    if name.endswith(".xml"):
        return "application/xml"
    if name.endswith(".json"):
        return "application/json"
    return "application/octet-stream"
