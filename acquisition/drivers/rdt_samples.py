"""RDT records as ``/force_sensor/wrench`` samples: counts scaled to N and N·m, the sensor's
sample counter over the RDT rate as the device time (s).

One record at a time (``sample_of``) or a checked run of them (``samples_of_run``), built with
``checked_message``: every field is already of its declared type (counts are ints, scales and
the rate floats, so the products and quotient are floats).
"""

from __future__ import annotations

from acquisition.drivers.base import Sample
from acquisition.drivers.rdt import RdtFields, RecordRun
from schemas.messages import WrenchSample, checked_message
from schemas.topics import FORCE


def sample_of(
    fields: RdtFields, host_time_ns: int, force_scale: float, torque_scale: float, rate_hz: float
) -> Sample:
    """The sample of one record received at ``host_time_ns`` (UNIX ns); scales in N (N·m) per
    count, ``rate_hz`` the RDT output rate."""
    rdt_sequence, ft_sequence, status, c0, c1, c2, c3, c4, c5 = fields
    fs, ts = force_scale, torque_scale
    message = checked_message(
        WrenchSample,
        {
            "frame_id": "sensor",
            "device_time_s": ft_sequence / rate_hz,
            "force_n": [c0 * fs, c1 * fs, c2 * fs],
            "torque_nm": [c3 * ts, c4 * ts, c5 * ts],
            "rdt_sequence": rdt_sequence,
            "ft_sequence": ft_sequence,
            "status": status,
        },
    )
    return Sample(FORCE, message, host_time_ns, rdt_sequence)


def samples_of_run(
    run: RecordRun,
    stamps_ns: list[int],
    force_scale: float,
    torque_scale: float,
    rate_hz: float,
    out: list[Sample],
) -> None:
    """Append the samples of ``run``, as ``sample_of`` makes them, each datagram's records
    stamped with that datagram's arrival time (``stamps_ns``, one a datagram)."""
    per = run.per_datagram
    if per != 1:
        stamps_ns = [ns for ns in stamps_ns for _ in range(per)]
    append = out.append
    for fields, host_ns in zip(run.records, stamps_ns, strict=True):
        append(sample_of(fields, host_ns, force_scale, torque_scale, rate_hz))
