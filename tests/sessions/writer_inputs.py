"""The force samples the writer's tests write: functions of their index, so a test can check
what it reads back. (The session header is ``tests.dataset.fixtures_sessions.session_info``.)"""

from __future__ import annotations

from schemas.messages import WrenchSample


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
