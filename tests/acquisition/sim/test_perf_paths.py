"""The simulator's fast paths give the bytes and values of the plain ones."""

from __future__ import annotations

import json

import numpy as np
import pytest

from acquisition import simulate as sim_write
from acquisition.encoding import encode_image
from acquisition.sim import messages, simulate_clip
from acquisition.sim.clip import SimulatedClip
from acquisition.sim.sensor import moving_average
from acquisition.sim.tissue import first_order_filter
from schemas.conditions import ClipName


def test_first_order_filter_equals_lfilter_bit_for_bit() -> None:
    from scipy.signal import lfilter

    rng = np.random.default_rng(4)
    x = np.diff(np.maximum(np.cumsum(rng.normal(size=5000)) * 1e-4, 0.0) ** 1.5, prepend=0.0)
    got = first_order_filter(x, 321.5, 0.9987)
    assert np.array_equal(got, lfilter([321.5], [1.0, -0.9987], x))


@pytest.fixture(scope="module")
def clip() -> SimulatedClip:
    return simulate_clip(
        ClipName.parse("C_M1_T1_01"), seed=2, clip_seconds=1.0, image_size=(64, 36)
    )


def _all_messages(clip: SimulatedClip) -> dict[str, list[bytes]]:
    streams = {"force": list(messages.force_messages(clip))}
    streams["contact"] = list(messages.contact_messages(clip))
    for topic, gen in messages.psm_messages(clip).items():
        streams[topic] = list(gen)
    return streams


def _parsed(data: bytes) -> list[tuple[str, object]]:
    """A message's keys in order with their values; numbers keep their type (1 is not 1.0)."""
    return json.loads(data, object_pairs_hook=list, parse_int=lambda s: ("int", int(s)))  # type: ignore[no-any-return]


def test_message_templates_write_the_numbers_of_json_dumps(
    clip: SimulatedClip, monkeypatch: pytest.MonkeyPatch
) -> None:
    fast = _all_messages(clip)
    monkeypatch.setattr(messages, "_fast_ok", lambda *a: False)
    plain = _all_messages(clip)
    assert fast.keys() == plain.keys()
    for topic in fast:
        assert len(fast[topic]) == len(plain[topic]) > 0, topic
        for got, want in zip(fast[topic], plain[topic], strict=True):
            # The same keys in the same order, each float the same double, each int an int.
            assert _parsed(got) == _parsed(want), topic


def test_message_templates_spell_floats_that_read_back_exactly() -> None:
    values = np.array([0.1, -0.0, 1e-7, 1.5e16, 5e-324, -1.7976931348623157e308, 123456789.0])
    rows = messages._rows(values)
    assert [float(r) for r in rows] == values.tolist()
    assert np.signbit(float(rows[1]))
    grid = messages._rows(np.arange(6, dtype=np.int64).reshape(3, 2))
    assert grid == [b"0,1", b"2,3", b"4,5"]


def test_non_finite_values_fall_back_to_json_spelling() -> None:
    assert not messages._fast_ok(np.array([1.0, np.nan]))
    assert not messages._fast_ok(np.array([True]))
    assert messages._fast_ok(np.array([1.0, -0.0]), np.array([3], np.uint32))


def test_frames_made_on_the_second_thread_equal_the_plain_render(
    clip: SimulatedClip,
) -> None:
    with sim_write._FrameMaker(clip, "png", lambda: 0.0, ahead=3, workers=2) as frames:
        made = [data for data, _, _ in frames]
    assert len(made) == len(clip.camera.host_receive_ns)
    for i in range(len(made)):
        assert made[i] == encode_image(clip.render(i), "png"), i


@pytest.mark.parametrize(("n", "size"), [(5000, 1001), (1000, 1000), (999, 999), (6, 4), (3, 1)])
def test_moving_average_equals_scipys_uniform_filter(n: int, size: int) -> None:
    from scipy.ndimage import uniform_filter1d

    rng = np.random.default_rng(n + size)
    x = np.cumsum(rng.normal(size=(n, 6)), axis=0) * 0.01
    want = uniform_filter1d(x, size=size, axis=0, mode="nearest")
    np.testing.assert_allclose(moving_average(x, size), want, rtol=0, atol=1e-12)


def test_frames_drawn_from_the_clips_plan_equal_those_planned_one_by_one() -> None:
    """A clip plans its instrument's drawing for all frames at once; planning one scene alone
    (as ``SimCamera.render`` does without a plan) draws the same picture."""
    from acquisition.sim.camera import SimCamera

    name = ClipName.parse("C_M1_T2_01")
    clip = simulate_clip(name, seed=5, clip_seconds=4.0, image_size=(160, 90))
    camera = SimCamera(name.configuration, name.material, name.tool, 160, 90, seed=11)
    frames = range(0, len(clip.camera.t_s), 9)
    planned = camera.plan_tool(
        np.stack([clip.scene(i).tip_position_m for i in frames]),
        np.stack([clip.scene(i).tip_rotation for i in frames]),
        clip.scene(0).rcm_position_m,
        np.array([clip.scene(i).jaw_angle_rad for i in frames]),
    )
    for k, i in enumerate(frames):
        alone = camera.render(clip.scene(i), i).astype(np.int16)
        batch = camera.render(clip.scene(i), i, planned, k).astype(np.int16)
        # The same but for rounding in the last bits of a vertex (a pixel's edge coverage).
        assert np.abs(alone - batch).max() <= 8, i
        assert np.count_nonzero(alone != batch) <= 0.001 * alone.size, i


def test_messages_do_not_depend_on_the_serialisation_block(
    clip: SimulatedClip, monkeypatch: pytest.MonkeyPatch
) -> None:
    whole = _all_messages(clip)
    monkeypatch.setattr(messages, "BLOCK_ROWS", 7)  # blocks that end mid-stream, unevenly
    assert _all_messages(clip) == whole


def test_frames_do_not_depend_on_the_planning_block(monkeypatch: pytest.MonkeyPatch) -> None:
    from acquisition.sim import simulate as sim_clip

    name = ClipName.parse("C_M1_T1_01")
    whole = simulate_clip(name, seed=2, clip_seconds=1.0, image_size=(64, 36))
    monkeypatch.setattr(sim_clip, "PLAN_BLOCK_FRAMES", 7)  # blocks that end mid-clip
    blocks = simulate_clip(name, seed=2, clip_seconds=1.0, image_size=(64, 36))
    for i in (0, 6, 7, 8, 20, len(whole.camera.t_s) - 1):
        a, b = whole.render(i).astype(np.int16), blocks.render(i).astype(np.int16)
        assert np.abs(a - b).max() <= 8, i
        assert np.count_nonzero(a != b) <= 0.001 * a.size, i
