"""Grad-CAM: heatmaps of layer4 per force axis, the right shape, responsive to the input."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from estimators import explain
from estimators.errors import EstimatorError
from estimators.models import ModelConfig, ModelKind, build_model
from tests.estimators import fixtures_physics as fx


def _model(kind: ModelKind) -> torch.nn.Module:
    torch.manual_seed(0)
    cfg = ModelConfig(kind=kind, backbone="resnet18", backbone_width=8, image_size=32)
    return build_model(cfg).eval()


@pytest.mark.parametrize("kind", [ModelKind.V, ModelKind.VS])
def test_heatmaps_have_the_image_shape_and_respond(kind: ModelKind) -> None:
    model = _model(kind)
    layer = explain.target_layer(model)
    g = torch.Generator().manual_seed(1)
    a = torch.randn(1, 3, 32, 48, generator=g)
    b = torch.randn(1, 3, 32, 48, generator=g)
    state = torch.randn(1, 54, generator=g)
    maps_a = explain.grad_cam(model, a, state, layer)
    maps_b = explain.grad_cam(model, b, state, layer)
    assert maps_a.shape == (3, 32, 48)
    assert maps_a.min() >= 0.0
    assert maps_a.max() <= 1.0 + 1e-6
    assert maps_a.max() > 0.0
    assert not np.allclose(maps_a, maps_b)
    # Grad-CAM leaves the weights' gradients alone.
    assert all(p.grad is None for p in model.parameters())


def test_heatmap_follows_a_moved_pattern() -> None:
    # A network whose output is a bright spot's response: the heatmap peaks where the spot is.
    model = _model(ModelKind.V)
    layer = explain.target_layer(model)
    peaks = []
    for x0 in (4, 40):
        img = torch.full((1, 3, 64, 64), -1.0)
        img[..., 24:40, x0 : x0 + 16] = 3.0
        maps = explain.grad_cam(model, img, torch.zeros(1, 54), layer)
        total = maps.sum(axis=0)
        peaks.append(np.unravel_index(np.argmax(total), total.shape)[1])
    assert peaks[0] != peaks[1]


def test_state_model_has_no_layer4() -> None:
    with pytest.raises(EstimatorError, match="layer4"):
        explain.target_layer(_model(ModelKind.S))


def test_explain_run_writes_overlays(tmp_path: Path) -> None:
    params = fx.true_parameters(seed=2)
    root = fx.write_dataset(
        tmp_path / "ds",
        {
            "train": fx.clips_for(["C_M1_T1_00"], 30, params, 1),
            "test_seen": fx.clips_for(["C_M1_T1_05"], 12, params, 2),
        },
        image_size=32,
    )
    run = fx.make_run(root, tmp_path / "run", "vs")
    out = tmp_path / "cam"
    frames = explain.explain_run(run, root, out, frames=2)
    assert len(frames) == 2
    for f in frames:
        assert f.heatmaps.shape == (3, 32, 32)
        for path in f.files:
            img = cv2.imread(str(path))
            assert img is not None
        strip = cv2.imread(str(f.files[-1]))
        assert strip is not None
        assert strip.shape == (32, 4 * 32, 3)
    one = explain.explain_run(run, root, out, clip="C_M1_T1_05", frame_index=7)
    assert [(f.clip, f.frame_index) for f in one] == [("C_M1_T1_05", 7)]
    with pytest.raises(EstimatorError, match="frame_index 99"):
        explain.explain_run(run, root, out, clip="C_M1_T1_05", frame_index=99)
