"""Where the simulated rig's parts stand, per configuration (C, L1-L3, R1-R3, Z1-Z3).

Frames (``schemas.session``): the stage frame's origin is the centre of the undeformed tissue's
top surface, z up; the PSM base frame has the same axes and its origin at the remote centre of
motion (RCM), as the dVRK's kinematics put it. So a change of frame is a translation only:
``p_base = p_stage + tissue_centre_base_m``.

Chosen numbers (m): in configuration C the tissue centre lies 0.06 m from the RCM in +X and
0.125 m below it, so the tip reaches the centre at an insertion of about 0.145 m (0.13-0.17 m
over the tissue). L/R configurations move the robot base and camera together by
``BASE_SHIFT_X_M`` in base X (so the tissue moves the other way in the base frame); Z
configurations lower the stage by ``STAGE_DROP_M``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from schemas.conditions import BASE_SHIFT_X_M, STAGE_DROP_M, Configuration

F64 = npt.NDArray[np.float64]

#: Tissue centre in the PSM base (RCM) frame in configuration C, m.
TISSUE_CENTRE_BASE_C_M = (0.06, 0.0, -0.125)
#: Tissue sheet size (m): x along the long side, y along the short side.
TISSUE_LENGTH_M = 0.125
TISSUE_WIDTH_M = 0.072
TISSUE_SIZE_M = (TISSUE_LENGTH_M, TISSUE_WIDTH_M)
#: The tissue's two layers, m: a silicone sheet on a sponge of the same footprint.
SHEET_THICKNESS_M = 0.003
SPONGE_THICKNESS_M = 0.010
#: Total tissue thickness, m: sheet plus sponge, written as the decimal (their floating-point
#: sum is one ulp above it, and the sensor's depth is defined from this value).
TISSUE_THICKNESS_M = 0.013
#: Printed platform between the sensor's tool face (its frame's origin) and the sponge, m.
PLATFORM_THICKNESS_M = 0.012
#: Depth of the sensor frame's origin below the tissue's top surface, m.
SENSOR_DEPTH_M = TISSUE_THICKNESS_M + PLATFORM_THICKNESS_M


@dataclass(frozen=True)
class RigLayout:
    """The rig's geometry for one configuration."""

    configuration: Configuration
    tissue_centre_base_m: F64
    """(3,) stage-frame origin in the PSM base frame."""
    base_shift_m: F64
    """(3,) shift of the robot base and camera from configuration C (base frame)."""
    stage_drop_m: float

    @property
    def rcm_stage_m(self) -> F64:
        """(3,) the RCM (PSM base origin) in the stage frame."""
        return -self.tissue_centre_base_m

    @property
    def sensor_origin_stage_m(self) -> F64:
        """(3,) the force sensor frame's origin in the stage frame (below the tissue)."""
        return np.array([0.0, 0.0, -SENSOR_DEPTH_M])

    def stage_to_base(self, p_stage: F64) -> F64:
        """Points (…, 3) from the stage frame to the PSM base frame."""
        return np.asarray(p_stage, dtype=np.float64) + self.tissue_centre_base_m

    def base_to_stage(self, p_base: F64) -> F64:
        """Points (…, 3) from the PSM base frame to the stage frame."""
        return np.asarray(p_base, dtype=np.float64) - self.tissue_centre_base_m


def rig_layout(configuration: Configuration) -> RigLayout:
    """The layout of ``configuration``: base shift in X, stage drop in Z, as the study's."""
    shift = np.array([BASE_SHIFT_X_M[configuration], 0.0, 0.0])
    drop = STAGE_DROP_M[configuration]
    centre = np.array(TISSUE_CENTRE_BASE_C_M) - shift - np.array([0.0, 0.0, drop])
    return RigLayout(
        configuration=configuration,
        tissue_centre_base_m=centre,
        base_shift_m=shift,
        stage_drop_m=drop,
    )
