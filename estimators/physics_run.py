"""A fitted physics baseline as a run directory: ``RUN/physics.json``.

The document holds the settings, each arm joint's feature names and parameters (the names are
checked against :func:`estimators.kinematics.feature_names` on load, so a file written for
another regressor is refused) and the base→sensor frame matrix, so ``acq score`` takes a
physics run beside the networks' runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from estimators.errors import EstimatorError
from estimators.kinematics import N_ARM, feature_names
from estimators.physics import PhysicsModel, PhysicsSettings
from schemas.files import write_bytes_atomic

PHYSICS_FILE = "physics.json"
PHYSICS_VERSION = 1


def is_physics_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a fitted physics baseline."""
    return (run_dir / PHYSICS_FILE).is_file()


def to_json(model: PhysicsModel) -> dict[str, Any]:
    """The JSON document of ``physics.json``."""
    s = model.settings
    return {
        "kind": "physics",
        "version": PHYSICS_VERSION,
        "label": "physics",
        "settings": {
            "free_force_n": s.free_force_n,
            "coulomb_velocity": s.coulomb_velocity,
            "lowpass_hz": s.lowpass_hz,
            "lowpass_order": s.lowpass_order,
            "ridge": s.ridge,
            "frame_map": s.frame_map,
        },
        "joints": [
            {"joint": j + 1, "features": feature_names(j), "parameters": list(model.parameters[j])}
            for j in range(N_ARM)
        ],
        "frame_matrix": [list(r) for r in model.frame_matrix],
        "fit": model.fit_info,
    }


def from_json(doc: dict[str, Any], source: str) -> PhysicsModel:
    """Parse a ``physics.json`` document; errors name ``source``."""
    try:
        if doc.get("kind") != "physics" or doc.get("version") != PHYSICS_VERSION:
            raise EstimatorError(f"{source}: not a version {PHYSICS_VERSION} physics run")
        raw = doc["settings"]
        frame_map = raw["frame_map"]
        if frame_map not in ("orthogonal", "rotation", "none"):
            raise EstimatorError(f"{source}: settings.frame_map {frame_map!r} unknown")
        settings = PhysicsSettings(
            free_force_n=float(raw["free_force_n"]),
            coulomb_velocity=float(raw["coulomb_velocity"]),
            lowpass_hz=float(raw["lowpass_hz"]),
            lowpass_order=int(raw["lowpass_order"]),
            ridge=float(raw["ridge"]),
            frame_map=frame_map,
        )
        params: list[tuple[float, ...]] = []
        for j, entry in enumerate(doc["joints"]):
            if list(entry["features"]) != feature_names(j):
                raise EstimatorError(f"{source}: joints[{j}].features differ from this regressor")
            params.append(tuple(float(v) for v in entry["parameters"]))
        if len(params) != N_ARM:
            raise EstimatorError(f"{source}: expected {N_ARM} joints, found {len(params)}")
        frame = tuple(tuple(float(v) for v in r) for r in doc["frame_matrix"])
        if len(frame) != 3 or any(len(r) != 3 for r in frame):
            raise EstimatorError(f"{source}: frame_matrix must be 3×3")
    except (KeyError, TypeError, ValueError) as exc:
        raise EstimatorError(f"{source}: malformed physics run: {exc!r}") from exc
    return PhysicsModel(
        parameters=tuple(params),
        frame_matrix=frame,
        settings=settings,
        fit_info=dict(doc.get("fit", {})),
    )


def save_run(model: PhysicsModel, run_dir: Path) -> Path:
    """Write ``run_dir/physics.json`` (directory created); returns the file's path."""
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / PHYSICS_FILE
    write_bytes_atomic(path, (json.dumps(to_json(model), indent=2) + "\n").encode("utf-8"))
    return path


def load_run(run_dir: Path) -> PhysicsModel:
    """Read a physics run directory written by :func:`save_run`."""
    path = run_dir / PHYSICS_FILE
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise EstimatorError(f"{path}: cannot read physics run: {exc.strerror}") from exc
    except json.JSONDecodeError as exc:
        raise EstimatorError(f"{path}: not valid JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise EstimatorError(f"{path}: expected a JSON object")
    return from_json(doc, str(path))
