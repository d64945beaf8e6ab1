"""``acq live`` on the simulated rig with a tiny V+S run: the session as ``acq record`` makes
it plus ``/estimate/wrench``; a starved estimator costs the recording nothing; curating the
session and scoring the run offline gives the live estimates back, up to the causal reading."""

from __future__ import annotations

import hashlib
import json
import re
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import typer
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader
from typer.testing import CliRunner

from acquisition.fakes.rig import SimulatedRig
from acquisition.recorder import record_session
from cli.commands import live
from cli.live.engine import LiveEstimator
from cli.live.predictor import load_live_predictor
from dataset.curate import curate_dataset
from estimators.data import read_split_rows
from estimators.runs import load_run, predict
from schemas import topics
from schemas.dataset import CurationParameters
from schemas.manifest import ManifestSource, Split, SplitManifest
from schemas.messages import ForceEstimate, RecorderStatus
from sessions.reader import SessionReader
from tests.acquisition.test_recorder import CLIP, read_counts, tiny_rig
from tests.cli.commands.live_fixtures import IMAGE_PX, train_tiny_vs

runner = CliRunner()
SIZE = (320, 180)


def app() -> typer.Typer:
    a = typer.Typer()
    live.register(a)
    a.command("noop")(lambda: None)  # a group, so the command is addressed by name
    return a


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train_tiny_vs(tmp_path_factory.mktemp("tiny-vs"))


@pytest.fixture(scope="module")
def live_session(tiny_run: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("live")
    args = ["live", "--simulated", "--clip", CLIP.name, "--run", str(tiny_run)]
    args += ["--duration", "4", "--size", f"{SIZE[0]}x{SIZE[1]}", "--out", str(out), "--quiet"]
    result = runner.invoke(app(), args)
    assert result.exit_code == 0, result.output
    return out / f"{CLIP.name}.mcap", result.output


DEVICES = ("force_sensor", "psm", "camera")


def written_per_device(counts: dict[str, int]) -> dict[str, int]:
    """Messages written per device (a camera frame counted once): what the recorder kept of
    what it received. (Losses before the recorder, counted by the drivers as ``dropped``,
    depend on the machine's load, not on the estimator.)"""
    out = dict.fromkeys(DEVICES, 0)
    for spec in topics.TOPICS:
        if spec.device in out and spec.topic != topics.CAMERA_FRAME_INFO:
            out[spec.device] += counts.get(spec.topic, 0)
    return out


def _messages(path: Path, topic: str) -> list[tuple[int, int, bytes]]:
    with path.open("rb") as f:
        return [
            (m.log_time, m.sequence, m.data)
            for _, _, m in make_reader(f).iter_messages(topics=[topic])
        ]


def _estimates(path: Path) -> list[ForceEstimate]:
    return [ForceEstimate.model_validate_json(d) for _, _, d in _messages(path, topics.ESTIMATE)]


def test_help_shows_the_example() -> None:
    result = runner.invoke(app(), ["live", "--help"])
    assert result.exit_code == 0 and "acq live --simulated" in result.output


def test_session_has_every_stream_and_one_estimate_per_estimated_frame(
    live_session: tuple[Path, str],
) -> None:
    path, output = live_session
    counts = read_counts(path)
    for topic in topics.REQUIRED_TOPICS:
        assert counts.get(topic, 0) > 0, topic
    received = {
        m.group(1): int(m.group(2)) for m in re.finditer(r"  (\w+): received (\d+),", output)
    }
    assert written_per_device(counts) == {d: received[d] for d in DEVICES}
    estimates = _estimates(path)
    frame_log = {seq: t for t, seq, _ in _messages(path, topics.CAMERA_IMAGE)}
    indices = [e.frame_index for e in estimates]
    assert indices == sorted(set(indices)), "one estimate per frame, in frame order"
    for (log_ns, _, _), e in zip(_messages(path, topics.ESTIMATE), estimates, strict=True):
        assert frame_log[e.frame_index] == e.frame_log_time_ns  # the frame it came from
        assert e.latency_s == pytest.approx((log_ns - e.frame_log_time_ns) / 1e9, abs=1e-6)
        assert e.model.startswith("vs ") and e.sensor_force_n is not None
    # the last diagnostics carry the estimator's settled counters
    last = RecorderStatus.model_validate_json(_messages(path, topics.DIAGNOSTICS)[-1][2])
    est = last.estimator
    assert est is not None and est.estimated == len(estimates)
    assert est.frames == counts[topics.CAMERA_IMAGE] == est.estimated + est.skipped
    assert sum(e.skipped_before for e in estimates) <= est.skipped
    assert est.latency_p50_s is not None and est.latency_p99_s is not None
    assert f"/estimate/wrench: {len(estimates)} of {est.frames} frames" in output
    assert "latency p50" in output


def _curated(
    manifest: Path, out: Path, run: Path, cutoff_hz: float | None
) -> tuple[dict[int, Any], dict[int, Any]]:
    """Curate ``manifest`` into ``out`` and score ``run`` on it: (offline estimate, state) by
    frame index."""
    params = CurationParameters(size=IMAGE_PX, cutoff_hz=cutoff_hz)
    curate_dataset(manifest, out, params)
    scored = predict(load_run(run, device="cpu"), out, Split.TEST_SEEN)
    rows = read_split_rows(out, Split.TEST_SEEN)
    return (
        {int(f): scored.force_n[i] for i, f in enumerate(scored.frame_index)},
        {int(f): rows.state[i] for i, f in enumerate(rows.frame_index)},
    )


def test_offline_scoring_of_the_curated_session_gives_the_live_estimates(
    live_session: tuple[Path, str], tiny_run: Path, tmp_path: Path
) -> None:
    """The image path is the same (same frame + curated state → the offline estimate, to float
    precision). What remains is the state's causal reading: no future samples, no zero-phase
    low-pass, a running clock fit of the samples so far. Against a curation without the
    low-pass (``cutoff_hz`` above every stream's Nyquist frequency, so both read the same raw
    samples), the live estimates differ by no more than reading that state one frame (33 ms)
    off does, on a quiet machine and with ``stress-ng --cpu 2`` taking both cores."""
    path, _ = live_session
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    source = ManifestSource(clip=CLIP.name, path=path.name, sha256=digest)
    manifest = SplitManifest(sessions_root=str(path.parent), splits={Split.TEST_SEEN: [source]})
    (tmp_path / "manifest.json").write_text(manifest.model_dump_json())
    offline, state = _curated(tmp_path / "manifest.json", tmp_path / "ds", tiny_run, None)

    estimates = _estimates(path)
    live_est = {e.frame_index: np.asarray(e.force_n) for e in estimates}
    assert set(live_est) <= set(offline)
    # held: no robot sample after the frame's instant arrived within the stated delay (a
    # stalled machine); the state is then older than alignment alone explains
    common = [e.frame_index for e in estimates if not e.state_held and e.frame_index - 1 in state]
    assert len(common) >= 5, f"{len(common)} estimates with a fresh state of {len(estimates)}"

    with SessionReader(path) as reader:
        info = reader.info
    predictor = load_live_predictor(tiny_run, info, "torch")
    frames: dict[int, Any] = {}
    for _, seq, data in _messages(path, topics.CAMERA_IMAGE):
        img = CompressedImage.FromString(data)
        frames[seq] = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
    same = [predictor.predict(frames[i], state[i]) - offline[i] for i in common]
    assert np.abs(same).max() < 1e-4

    raw, raw_state = _curated(tmp_path / "manifest.json", tmp_path / "raw", tiny_run, 1e6)
    live_diff = np.array([live_est[i] - raw[i] for i in common])
    shifted = np.array([predictor.predict(frames[i], raw_state[i - 1]) - raw[i] for i in common])
    live_rms = np.sqrt((live_diff**2).mean(axis=0))
    one_frame_rms = np.sqrt((shifted**2).mean(axis=0))
    assert np.all(live_rms <= one_frame_rms), (live_rms, one_frame_rms)


def test_a_starved_estimator_skips_frames_and_the_recording_loses_nothing(
    tiny_run: Path, tmp_path: Path
) -> None:
    """A model six times slower than the camera: the estimator skips to the newest frame
    each time, and the recorder writes every sample and frame it receives."""

    def slow(frame: Any, state: Any) -> Any:
        time.sleep(0.2)
        return np.zeros(3, np.float32)

    est = LiveEstimator(slow, model="slow test", runtime="none")
    with SimulatedRig(CLIP, 7, tiny_rig(), (160, 90), free_ports=True, clip_seconds=2.0) as sim:
        result = record_session(
            sim.rig_config,
            clip=CLIP,
            out_dir=tmp_path,
            duration_s=3.0,
            geometry=sim.clip.geometry,
            simulated=True,
            simulation_truth=sim.truth,
            handle_signals=False,
            attach=[est.attach],
        )
    counts = read_counts(result.path)
    assert counts == result.written
    received = {s.stream: s.received for s in result.streams}
    assert written_per_device(counts) == {d: received[d] for d in DEVICES}  # nothing lost here
    frames_received = received["camera"]
    assert est.frames == frames_received == est.estimated + est.skipped
    assert est.estimated <= 3.0 / 0.2 + 2 and est.skipped > 0
    estimates = _estimates(result.path)
    assert len(estimates) == est.estimated
    assert sum(e.skipped_before for e in estimates) <= est.skipped
    assert json.loads(_messages(result.path, topics.DIAGNOSTICS)[-1][2])["estimator"][
        "skipped"
    ] == (est.skipped)
