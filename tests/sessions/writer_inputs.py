"""What the writer's tests write: a session header and force samples that are functions of
their index, so a test can check what it reads back."""

from __future__ import annotations

from schemas.conditions import ClipName
from schemas.messages import WrenchSample
from schemas.session import CropBox, Pose, RigGeometry, SessionInfo

#: The session's start (host time, ns); the tests stamp sample ``i`` at ``T0 + i`` ms.
T0 = 1_700_000_000_000_000_000
#: The header's image size (px): that of the frames the compression test writes.
IMAGE_WIDTH, IMAGE_HEIGHT = 320, 180


def session_info() -> SessionInfo:
    """The header of clip C_M1_T1_03, operator "tester", starting at ``T0``."""
    return SessionInfo(
        clip=ClipName.parse("C_M1_T1_03"),
        operator="tester",
        start_time_ns=T0,
        rig=RigGeometry(
            camera_pose=Pose(position_m=[0, -0.1, 0.2], orientation_xyzw=[0, 0, 0, 1]),
            image_width=IMAGE_WIDTH,
            image_height=IMAGE_HEIGHT,
            robot_base_offset_m=[0, 0, 0],
            stage_drop_m=0,
            tissue_crop_box=CropBox(x=55, y=20, width=100, height=100),
        ),
        software_version="test",
    )


def wrench(i: int) -> WrenchSample:
    """The ``i``-th force sample (1 kHz): device time ``i`` ms, force z ``i`` mN, RDT sequence
    ``i + 1``."""
    return WrenchSample(
        frame_id="sensor",
        device_time_s=i / 1000,
        force_n=[0.0, 0.0, i / 1000],
        torque_nm=[0.0, 0.0, 0.0],
        rdt_sequence=i + 1,
        ft_sequence=i,
        status=0,
    )
