"""Every kind of run as a live predictor: S (with an ablation), V and the RNN over its window."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cli.live.predictor import load_live_predictor
from estimators.models import ModelKind
from estimators.runs import load_run
from schemas.conditions import ClipName
from schemas.features import ABLATION_INDICES, Ablation
from schemas.session import CropBox, Pose, RigGeometry, SessionInfo
from tests.cli.commands.live_fixtures import IMAGE_PX, train_tiny

W, H = 160, 90
BOX = CropBox(x=40, y=10, width=64, height=64)


def _info() -> SessionInfo:
    geometry = RigGeometry(
        camera_pose=Pose(position_m=[0.0, 0.0, 0.2], orientation_xyzw=[1.0, 0.0, 0.0, 0.0]),
        image_width=W,
        image_height=H,
        robot_base_offset_m=[0.0, 0.0, 0.0],
        stage_drop_m=0.0,
        tissue_crop_box=BOX,
    )
    return SessionInfo(
        clip=ClipName.parse("C_M1_T1_01"), start_time_ns=0, rig=geometry, software_version="t"
    )


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("tiny-runs")


@pytest.mark.parametrize("kind", [ModelKind.S, ModelKind.V, ModelKind.RNN])
def test_each_kind_predicts_a_force_per_frame(root: Path, kind: ModelKind) -> None:
    ablate = "kinematic" if kind is ModelKind.S else None
    run_dir = train_tiny(root, kind, ablate)
    live = load_live_predictor(run_dir, _info(), "onnx")
    assert live.label == f"{kind.value} {run_dir.name}" and live.image_size == IMAGE_PX
    rng = np.random.default_rng(0)
    for _ in range(3):  # the RNN keeps its window between frames
        frame = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        state = rng.normal(size=54).astype(np.float32)
        force = live.predict(frame, live.prepare_state(state))
        assert force.shape == (3,) and np.all(np.isfinite(force))
    state = np.ones(54, np.float32)
    prepared = live.prepare_state(state)
    cols = list(ABLATION_INDICES[Ablation.KINEMATIC])
    if ablate is None:
        assert prepared is state
    else:  # ablated features at their training mean: z-scored to the 0 the network saw
        mean = load_run(run_dir, device="cpu").normalisation.state_mean
        np.testing.assert_array_equal(prepared[cols], mean[cols])
        assert np.all(np.delete(prepared, cols) == 1.0)


def test_live_panel_shows_estimate_sensor_error_and_counts() -> None:
    from rich.console import Console

    from cli.live.display import render_estimate
    from cli.live.engine import LiveEstimator

    est = LiveEstimator(lambda f, s: np.zeros(3, np.float32), model="vs run", runtime="onnx")
    est.frames, est.estimated, est.skipped = 10, 8, 2
    est.latencies_s = [0.02, 0.03, 0.04]
    est.errors.add(np.array([1.0, 2.0, 3.0], np.float32), np.array([1.5, 2.0, 2.0], np.float32))
    console = Console(width=120, record=True)
    console.print(render_estimate(est))
    text = console.export_text()
    assert "+1.000" in text and "+1.500" in text  # estimate beside the sensor
    assert "+0.500" in text and "+1.000" in text  # RMSE per axis
    assert "8/10 estimated, 2 skipped" in text and "p50 30.0 ms" in text
