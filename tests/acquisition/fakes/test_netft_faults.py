"""The shared fault injector (``acquisition.fakes.faults``), as the fakes use it."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from acquisition.fakes.faults import FaultInjector, FaultKind, FaultPlan, FaultWindow


def test_an_empty_plan_changes_nothing() -> None:
    injector = FaultInjector(FaultPlan())
    assert FaultPlan(seed=5).empty and not FaultPlan(garbage_rate_hz=1.0).empty
    for i in range(100):
        t = i * 0.01
        assert injector.outgoing(b"payload", t) == [b"payload"]
        assert injector.extras(t) == []
        assert injector.silence_at(t) is None and not injector.error_at(t)


def test_silence_and_error_windows_cover_their_time_span() -> None:
    plan = FaultPlan(
        silences=(FaultWindow(start_s=1.0, duration_s=0.5, drop_stream=True),),
        error_windows=(FaultWindow(start_s=2.0, duration_s=1.0),),
    )
    injector = FaultInjector(plan)
    assert injector.silence_at(0.99) is None
    window = injector.silence_at(1.0)
    assert window is not None and window.drop_stream
    assert injector.silence_at(1.5) is None
    assert injector.outgoing(b"x", 1.2) == []
    assert injector.counts.silenced == 1
    assert [injector.error_at(t) for t in (1.9, 2.0, 2.99, 3.0)] == [False, True, True, False]


def test_bad_datagrams_come_at_their_rates_and_not_while_silent() -> None:
    plan = FaultPlan(
        garbage_rate_hz=10.0,
        wrong_header_rate_hz=4.0,
        silences=(FaultWindow(start_s=5.0, duration_s=1.0),),
    )
    injector = FaultInjector(plan)
    kinds = [k for i in range(1, 101) for k in injector.extras(i * 0.01)]
    assert kinds.count(FaultKind.GARBAGE) == 10
    assert kinds.count(FaultKind.WRONG_HEADER) == 4
    assert injector.extras(5.5) == []
    assert (injector.counts.garbage, injector.counts.wrong_header) == (10, 4)


def test_truncation_and_duplication_follow_the_seeded_probabilities() -> None:
    plan = FaultPlan(truncate_probability=0.3, duplicate_probability=0.3, seed=7)
    payload = bytes(range(144))
    results = [FaultInjector(plan).outgoing(payload, 0.0, avoid_multiple_of=36) for _ in range(2)]
    assert results[0] == results[1]  # the seed decides
    injector = FaultInjector(plan)
    outs = [injector.outgoing(payload, i * 0.001, avoid_multiple_of=36) for i in range(1000)]
    cut = [o[0] for o in outs if len(o) == 1 and o[0] != payload]
    twice = [o for o in outs if len(o) == 2]
    assert len(cut) == injector.counts.truncated and 200 < len(cut) < 400
    assert len(twice) == injector.counts.duplicated and 100 < len(twice) < 300
    assert all(0 < len(c) < len(payload) and len(c) % 36 for c in cut)
    assert all(c == payload[: len(c)] for c in cut)


def test_garbage_never_has_the_forbidden_length() -> None:
    injector = FaultInjector(FaultPlan(seed=3))
    sizes = [len(injector.garbage(max_size=80, avoid_multiple_of=36)) for _ in range(500)]
    assert min(sizes) >= 1 and max(sizes) <= 80
    assert all(n % 36 for n in sizes)


@pytest.mark.parametrize(
    "bad",
    [
        {"garbage_rate_hz": -1.0},
        {"truncate_probability": 1.5},
        {"silences": [{"start_s": 0.0, "duration_s": 0.0}]},
        {"unknown_fault": 1},
    ],
)
def test_plans_are_validated(bad: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        FaultPlan.model_validate(bad)
