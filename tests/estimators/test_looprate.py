"""The loop-rate benchmark runs both online loops on both runtimes (no timing asserted)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimators import looprate, online
from estimators.errors import EstimatorError

SMALL = {
    "backbone": "resnet18",
    "backbone_width": 8,
    "image_size": 32,
    "frame_width": 96,
    "frame_height": 64,
    "iterations": 3,
    "warmup": 1,
}


@pytest.mark.parametrize(
    ("runtime", "mode"),
    [
        ("torch", "window"),
        ("onnx", "window"),
        ("torch", "stream"),
        ("onnx", "stream"),
        pytest.param(
            "bf16",
            "window",
            marks=pytest.mark.skipif(not online.bf16_supported(), reason="no bf16 on this CPU"),
        ),
    ],
)
def test_both_loops_report_positive_rates(runtime: str, mode: str) -> None:
    settings = looprate.LoopSettings(
        runtime=runtime,  # type: ignore[arg-type]
        rnn_mode=mode,  # type: ignore[arg-type]
        seq_len=4,
        **SMALL,  # type: ignore[arg-type]
    )
    report = looprate.run_loops(settings)
    assert report.rnn.model == f"RNN ({mode})"
    for result in (report.vs, report.rnn):
        assert result.iterations == 3
        assert result.median_hz > 0
        assert result.p95_hz > 0
        assert result.p95_hz <= result.median_hz
        assert result.runtime == runtime
    assert report.ratio == pytest.approx(report.vs.median_hz / report.rnn.median_hz)
    assert report.to_dict()["ratio_vs_over_rnn"] == pytest.approx(report.ratio)
    assert report.runtime == runtime and report.floor.iterations == 3
    assert report.floor_ratio == pytest.approx(report.vs.median_ms / report.floor.median_ms)
    assert report.to_dict()["ratio_vs_over_floor"] == pytest.approx(report.floor_ratio)


def test_onnx_step_matches_torch() -> None:
    import torch

    settings = looprate.LoopSettings(**SMALL)  # type: ignore[arg-type]
    _, rnn = looprate.build_models(settings)
    step = looprate.RecurrentStep(rnn).eval()
    layers, hidden = looprate.lstm_shape(step)
    rng = np.random.default_rng(0)
    args = (
        rng.normal(size=(1, 3, 32, 32)).astype(np.float32),
        rng.normal(size=(1, 54)).astype(np.float32),
        rng.normal(size=(layers, 1, hidden)).astype(np.float32),
        rng.normal(size=(layers, 1, hidden)).astype(np.float32),
    )
    names = (["image", "state", "h", "c"], ["f", "h2", "c2"])
    onnx_out = online.make_infer(step, args, *names, "onnx")(*args)
    torch_out = online.make_infer(step, args, *names, "torch", torch.device("cpu"))(*args)
    for a, b in zip(onnx_out, torch_out, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-4)


def test_window_head_equals_the_trained_sequence_model() -> None:
    import torch

    settings = looprate.LoopSettings(**SMALL)  # type: ignore[arg-type]
    _, rnn = looprate.build_models(settings)
    encoder = looprate.RecurrentEncoder(rnn).eval()
    head = looprate.RecurrentHead(rnn).eval()
    g = torch.Generator().manual_seed(3)
    images = torch.randn(6, 3, 32, 32, generator=g)
    states = torch.randn(6, 54, generator=g)
    with torch.inference_mode():
        enc = encoder(images)
        window = looprate.StepWindow(4, enc.shape[1] + 54)
        for i in range(6):
            last = window.push(torch.cat([enc[i], states[i]]).numpy())
        online = head(torch.from_numpy(last))
        trained = rnn(images[2:].unsqueeze(0), states[2:].unsqueeze(0))
    torch.testing.assert_close(online, trained, atol=1e-5, rtol=1e-4)


def test_space_time_running_mean_and_offsets() -> None:
    st = looprate.SpaceTime(4)
    frames = [np.full((4, 4, 3), v, np.uint8) for v in range(0, 250, 10)]  # 25 frames
    out = None
    for f in frames:
        out = st.push(f)
    assert out is not None
    grey = np.asarray([float(f[0, 0, 0]) for f in frames])
    mean = grey.mean()
    expected = [(grey[-21] - mean) / 255, (grey[-11] - mean) / 255, (grey[-1] - mean) / 255]
    np.testing.assert_allclose(out[0, :, 0, 0], expected, atol=1e-5)
    first = looprate.SpaceTime(4).push(frames[3])
    np.testing.assert_allclose(first, 0.0, atol=1e-6)


def test_onnx_on_cuda_is_refused() -> None:
    settings = looprate.LoopSettings(runtime="onnx", device="cuda", **SMALL)  # type: ignore[arg-type]
    with pytest.raises(EstimatorError, match="CPU"):
        looprate.run_loops(settings)


def test_auto_runtime_follows_the_cpu_flags(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(online, "bf16_supported", lambda: False)
    assert online.resolve_runtime("auto") == "onnx"
    with pytest.raises(EstimatorError, match="bf16"):
        online.resolve_runtime("bf16")
    monkeypatch.setattr(online, "bf16_supported", lambda: True)
    assert online.resolve_runtime("auto") == "bf16"
    assert online.resolve_runtime("auto", device="cuda") == "torch"


def test_cpu_flags_read_from_cpuinfo(tmp_path: Path) -> None:
    info = tmp_path / "cpuinfo"
    info.write_text("processor : 0\nflags\t\t: fpu sse2 avx512_bf16 amx_tile\n")
    assert {"avx512_bf16", "amx_tile"} <= online.cpu_flags(info)
    assert online.cpu_flags(tmp_path / "absent") == frozenset()


def test_vs_predictor_equals_the_reference_pre_processing() -> None:
    """The in-graph colour flip and normalisation give what crop, cvtColor, /255, z-score did."""
    import torch

    settings = looprate.LoopSettings(**SMALL)  # type: ignore[arg-type]
    vs, _ = looprate.build_models(settings)
    rng = np.random.default_rng(5)
    frame = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    state = rng.normal(size=54).astype(np.float32)
    stats = (
        rng.normal(size=54).astype(np.float32),
        rng.uniform(0.5, 2, 54).astype(np.float32),
        np.array([1.0, -2.0, 0.5], np.float32),
        np.array([2.0, 3.0, 0.1], np.float32),
    )
    predictor = online.VsPredictor(
        vs, frame_width=96, frame_height=64, image_size=32, runtime="onnx", stats=stats
    )
    got = predictor(frame, state)
    x = looprate.normalise_rgb(looprate.crop_resize(frame, looprate.crop_box(96, 64), 32))
    z = ((state - stats[0]) / stats[1])[None]
    with torch.inference_mode():
        ref = vs(torch.from_numpy(x), torch.from_numpy(z)).numpy()[0] * stats[3] + stats[2]
    np.testing.assert_allclose(got, ref, atol=1e-4, rtol=1e-4)
    with pytest.raises(EstimatorError, match="frame"):
        predictor(frame[:10], state)
