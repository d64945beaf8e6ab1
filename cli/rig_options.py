"""Options shared by the commands that run the rig's fakes (``acq record --simulated``,
``acq live --simulated``, ``acq fake``): the simulated camera size and the fault plan."""

from __future__ import annotations

from typing import TYPE_CHECKING

from cli.errors import fail

if TYPE_CHECKING:
    from acquisition.fakes.faults import FaultPlan


def parse_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` as (width, height) in px, or one error line naming ``--size``."""
    try:
        w, h = (int(p) for p in text.lower().split("x"))
    except ValueError:
        raise fail(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 960x540") from None
    if w <= 0 or h <= 0:
        raise fail(f"--size {text!r}: width and height must be positive")
    return w, h


def fault_plan(
    silence: list[str], garbage_hz: float, wrong_header_hz: float, truncate_p: float, dup_p: float
) -> FaultPlan:
    """The faults a fake injects: silences (``START:DURATION`` s), garbage and wrong-header
    datagrams per second, the chance of a truncated or duplicated datagram."""
    from acquisition.fakes.faults import FaultPlan, FaultWindow

    windows = []
    for text in silence:
        try:
            start, duration = (float(p) for p in text.split(":"))
            windows.append(FaultWindow(start_s=start, duration_s=duration))
        except ValueError:
            raise fail(f"--silence {text!r}: expected START:DURATION in seconds") from None
    return FaultPlan(
        silences=tuple(windows),
        garbage_rate_hz=garbage_hz,
        wrong_header_rate_hz=wrong_header_hz,
        truncate_probability=truncate_p,
        duplicate_probability=dup_p,
    )
