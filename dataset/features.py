"""Assembling contract 2's 54-feature state vector and the label columns of a row.

The parts are named after ``schemas.features.SLICES`` so the order is written once (there).
Joint parts have seven columns: the six arm joints, then the jaw.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from dataset.errors import DatasetError
from schemas.features import N_STATE, SLICES

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]

#: Jacobian columns per row (6×6, row-major, linear rows first).
JACOBIAN_SIZE = 36


class FeatureError(DatasetError, ValueError):
    """A part of the state vector is missing or has the wrong shape."""


def assemble_state(parts: dict[str, F64], clip: str = "") -> F32:
    """The (n, 54) float32 state from its parts, keyed by ``SLICES`` names.

    Every slice must be given exactly once with shape (n, width of the slice).
    """
    missing = sorted(set(SLICES) - set(parts))
    extra = sorted(set(parts) - set(SLICES))
    if missing or extra:
        raise FeatureError(f"{clip}: state parts missing {missing}, unknown {extra}")
    n = next(iter(parts.values())).shape[0]
    out = np.empty((n, N_STATE), dtype=np.float32)
    for name, sl in SLICES.items():
        part = np.asarray(parts[name])
        width = sl.stop - sl.start
        if part.shape != (n, width):
            raise FeatureError(
                f"{clip}: state part {name!r} has shape {part.shape}, expected ({n}, {width})"
            )
        out[:, sl] = part
    return out


def joints_with_jaw(arm: F64, jaw: F64) -> F64:
    """Seven joint columns: the arm's six (n, 6) then the jaw (n, 1) or (n,)."""
    jaw2 = jaw.reshape(jaw.shape[0], -1)[:, :1]
    return np.concatenate([arm[:, :6], jaw2], axis=1)


def flatten_jacobian(jacobian: F64) -> F32:
    """(n, 6, 6) body Jacobians as (n, 36) float32, row-major."""
    n = jacobian.shape[0]
    return np.ascontiguousarray(jacobian.reshape(n, JACOBIAN_SIZE), dtype=np.float32)
