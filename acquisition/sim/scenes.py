"""The camera's scenes of one clip: what the physics shows at each frame's exposure.

``SceneTrack`` samples the 1 kHz physics at every camera frame's true exposure time in one
vectorised pass (the tool's forward kinematics for all frames at once), the first time a scene
is asked for, and hands each frame's ``SceneState`` out of those arrays: a frame's scene costs a
few attribute reads instead of a dozen small interpolations and a kinematics call.

Stage frame (m, rad); times are true host time, s since the session start.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from acquisition import kinematics as kin_mod
from acquisition.sim.clip import SceneState
from acquisition.sim.errors import SimulationError
from acquisition.sim.operator import OperatorPlan
from acquisition.sim.rig import RigLayout
from acquisition.sim.tissue import ContactState
from schemas.conditions import ClipName

F64 = npt.NDArray[np.float64]


def interp_columns(grid: F64, values: F64, t: F64) -> F64:
    """Linear interpolation of (n,) or (n, k, ...) samples on ``grid`` at times ``t``."""
    if values.ndim == 1:
        return np.interp(t, grid, values)
    flat = values.reshape(values.shape[0], -1)
    out = np.column_stack([np.interp(t, grid, flat[:, j]) for j in range(flat.shape[1])])
    return out.reshape((t.shape[0], *values.shape[1:]))


@dataclass(frozen=True)
class Physics:
    """The 1 kHz truth a clip's streams and scenes are sampled from."""

    grid: F64
    """(n,) true host time of each physics sample, s (uniform at ``rate_hz``)."""
    rate_hz: float
    plan: OperatorPlan
    q: F64
    """(n, 6) true joint positions."""
    contact: ContactState
    layout: RigLayout


@dataclass(frozen=True)
class FrameArrays:
    """Every frame's scene fields, one row per frame (read-only)."""

    tip: F64
    rotation: F64
    jaw: F64
    indentation: F64
    grasped: npt.NDArray[np.bool_]
    anchor: F64
    displacement: F64
    normal: F64
    tangential: F64


class SceneTrack:
    """``track(i)`` is the scene at camera frame ``i`` (exposure time ``t_s[i]``).

    Thread-safe: the frames may be rendered on a worker thread while another asks for scenes.
    The arrays of a returned scene are read-only views shared between calls.
    """

    def __init__(
        self, clip: ClipName, kin: kin_mod.ToolKinematics, physics: Physics, t_s: F64
    ) -> None:
        self._clip = clip
        self._kin = kin
        self._physics = physics
        self._t = np.asarray(t_s, np.float64)
        self._frames: FrameArrays | None = None
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return int(self._t.shape[0])

    def _sample(self) -> FrameArrays:
        phys = self._physics
        grid, t = phys.grid, self._t
        q = interp_columns(grid, phys.q, t)
        pose = kin_mod.forward(self._kin, q)
        tip = phys.layout.base_to_stage(pose[:, :3, 3])
        idx = np.clip(np.rint(t * phys.rate_hz), 0, grid.shape[0] - 1).astype(np.intp)
        touch = phys.contact
        grasped = np.asarray(touch.grasped[idx], bool)
        anchor = np.array(touch.grasp_anchor_m[idx], np.float64)
        displacement = np.where(grasped[:, None], tip[:, :2] - anchor, 0.0)
        frames = FrameArrays(
            tip=tip,
            rotation=np.ascontiguousarray(pose[:, :3, :3]),
            jaw=np.interp(t, grid, phys.plan.jaw_rad),
            indentation=np.interp(t, grid, touch.indentation_m),
            grasped=grasped,
            anchor=anchor,
            displacement=displacement,
            normal=np.interp(t, grid, touch.normal_force_n),
            tangential=interp_columns(grid, touch.tangential_force_n, t),
        )
        for arr in vars(frames).values():
            arr.setflags(write=False)
        return frames

    @property
    def frames(self) -> FrameArrays:
        """Every frame's scene, as arrays (computed on first use)."""
        return self._all()

    def _all(self) -> FrameArrays:
        frames = self._frames
        if frames is None:
            with self._lock:
                if self._frames is None:
                    self._frames = self._sample()
                frames = self._frames
        return frames

    def __call__(self, i: int) -> SceneState:
        n = len(self)
        if not 0 <= i < n:
            raise SimulationError(
                f"clip {self._clip.name}: camera frame {i} out of range 0..{n - 1}"
            )
        f = self._all()
        tip = f.tip[i]
        return SceneState(
            time_s=float(self._t[i]),
            configuration=self._clip.configuration,
            material=self._clip.material,
            tool=self._clip.tool,
            tip_position_m=tip,
            tip_rotation=f.rotation[i],
            rcm_position_m=self._physics.layout.rcm_stage_m,
            jaw_angle_rad=float(f.jaw[i]),
            contact_point_m=tip[:2],
            indentation_m=float(f.indentation[i]),
            grasped=bool(f.grasped[i]),
            grasp_anchor_m=f.anchor[i],
            grasp_displacement_m=f.displacement[i],
            normal_force_n=float(f.normal[i]),
            tangential_force_n=f.tangential[i],
        )
