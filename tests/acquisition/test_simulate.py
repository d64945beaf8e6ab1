"""A simulated session written through the session writer reads back as contract 1 says."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from mcap.reader import make_reader

from acquisition.sim import simulate_clip
from acquisition.simulate import PAPER_PRESET, plan_jobs, preset_clips, write_simulated_session
from dataset.manifest import SessionEntry, assign_splits, preset_rules
from schemas import topics
from schemas.conditions import ClipName, Configuration
from schemas.messages import MESSAGE_TYPES
from schemas.session import SessionInfo, SimulationTruth
from sessions.errors import SessionExistsError

SECONDS = 3.0
SIZE = (160, 90)


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    clip = simulate_clip(
        ClipName.parse("C_M1_T1_01"), seed=3, clip_seconds=SECONDS, image_size=SIZE
    )
    out = tmp_path_factory.mktemp("sim") / "C_M1_T1_01.mcap"
    stats = write_simulated_session(clip, out)
    assert stats.frames == len(clip.camera.t_s)
    return out


def test_every_topic_at_its_nominal_rate(session: Path) -> None:
    with session.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    counts = {
        summary.channels[cid].topic: n
        for cid, n in summary.statistics.channel_message_counts.items()
    }
    for spec in topics.TOPICS:
        if spec.topic in (topics.DIAGNOSTICS, topics.ESTIMATE):
            continue  # the live recorder's and the live estimator's own topics
        expected = spec.rate_hz * SECONDS
        assert counts[spec.topic] == pytest.approx(expected, rel=0.03), spec.topic


def test_messages_validate_against_their_models(session: Path) -> None:
    with session.open("rb") as f:
        reader = make_reader(f)
        seen: dict[str, int] = {}
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            if channel.message_encoding != "json":
                continue
            if seen.get(channel.topic, 0) >= 5:
                continue
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            MESSAGE_TYPES[schema.name].model_validate_json(message.data)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert len(seen) == len(topics.TOPICS) - 3  # all JSON topics but /diagnostics, /estimate
    info = SessionInfo.model_validate_json(meta["session"]["json"])
    assert info.simulated
    assert info.clip.name == "C_M1_T1_01"
    truth = SimulationTruth.model_validate_json(meta["simulation"]["json"])
    assert set(truth.clocks) == {"force_sensor", "psm", "camera"}


def test_log_times_are_in_receive_order(session: Path) -> None:
    with session.open("rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert times == sorted(times)


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    digests = []
    for k in range(2):
        clip = simulate_clip(
            ClipName.parse("R2_M1_T1_02"), seed=7, clip_seconds=1.0, image_size=SIZE
        )
        path = write_simulated_session(clip, tmp_path / f"{k}" / "R2_M1_T1_02.mcap").path
        digests.append(hashlib.sha256(path.read_bytes()).hexdigest())
    assert digests[0] == digests[1]


def test_paper_preset_has_the_42_clips_the_manifest_needs() -> None:
    clips = preset_clips("paper")
    assert len(clips) == 42 == sum(n for *_, n in PAPER_PRESET)
    assert len({c.name for c in clips}) == 42
    by_config = [
        c
        for c in clips
        if c.configuration is Configuration.C and c.material == "M1" and c.tool == "T1"
    ]
    assert len(by_config) == 8
    assert sum(c.condition == "unseen_tool" for c in clips) == 2


def test_paper_preset_clips_are_exactly_what_the_paper_split_takes() -> None:
    """Every simulated paper clip lands in a split of the paper manifest, and none is missing."""
    entries = [
        SessionEntry(
            clip=c,
            path=Path(f"{c.name}.mcap"),
            relative_path=f"{c.name}.mcap",
            sha256="0" * 64,
            duration_s=1.0,
            operator="",
        )
        for c in preset_clips("paper")
    ]
    chosen = assign_splits(entries, preset_rules("paper"))
    assert sorted(e.clip.name for split in chosen.values() for e in split) == sorted(
        e.clip.name for e in entries
    )


def test_plan_refuses_to_overwrite(tmp_path: Path, session: Path) -> None:
    with pytest.raises(SessionExistsError, match="C_M1_T1_01"):
        plan_jobs([ClipName.parse("C_M1_T1_01")], session.parent, seed=0, clip_seconds=1, size=SIZE)
    assert plan_jobs([ClipName.parse("C_M1_T1_01")], tmp_path, seed=0, clip_seconds=1, size=SIZE)
