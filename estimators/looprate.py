"""The study's online loop, timed: how fast V+S and the RNN turn camera frames into force.

Each loop is an online predictor (``estimators.online.VsPredictor``,
``estimators.online_rnn.RnnPredictor``) called with a raw camera frame (BGR uint8, as a
driver delivers it) and a raw state row; latency is wall time per call, frame in to force out
on the host. Beside them the bench times the **floor**: the bare ResNet forward of batch 1 on
an already-prepared float input, in the same runtime with the same settings. V+S's
``floor_ratio`` (its median latency over the floor's) is what the rest of the loop costs.

The three are timed in blocks (``block`` calls of one, then of the next, in turn, until each
has its ``iterations``): never two runtimes' calls interleaved call by call, which would evict
each other's caches, yet a drift in a shared machine's load still reaches all three alike.
Rates: ``median_hz`` = 1 / median latency; ``p95_hz`` = 1 / 95th-percentile latency (the rate
95 % of calls meet). Untrained weights time the same as trained ones.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn

from estimators.errors import EstimatorError
from estimators.imageinput import IMAGENET_MEAN, IMAGENET_STD
from estimators.online import (
    CROP_PX,
    F32,
    RUNTIMES,
    U8,
    Runtime,
    VsPredictor,
    crop_box,
    make_infer,
    resolve_runtime,
)
from estimators.online_rnn import (
    OFFSETS,
    RecurrentEncoder,
    RecurrentHead,
    RecurrentStep,
    RnnMode,
    RnnPredictor,
    SpaceTime,
    StepWindow,
    lstm_shape,
)
from schemas.features import N_STATE

__all__ = [
    "CROP_PX",
    "OFFSETS",
    "LoopRateReport",
    "LoopResult",
    "LoopSettings",
    "RecurrentEncoder",
    "RecurrentHead",
    "RecurrentStep",
    "SpaceTime",
    "StepWindow",
    "build_models",
    "crop_box",
    "crop_resize",
    "lstm_shape",
    "normalise_rgb",
    "run_loops",
]


@dataclass(frozen=True)
class LoopSettings:
    """What to time."""

    iterations: int = 1000
    warmup: int = 10
    runtime: Runtime = "auto"
    """torch, onnx, bf16 or auto (bf16 where the CPU has it, else onnx; torch on a GPU)."""
    backbone: str = "resnet50"
    backbone_width: int = 64
    image_size: int = 224
    frame_width: int = 960
    frame_height: int = 540
    device: str = "cpu"
    seed: int = 0
    rnn_mode: RnnMode = "window"
    seq_len: int = 60
    """Steps of the RNN's window (the study's 60)."""
    block: int = 25
    """Calls of one model timed back to back before the next model's turn."""


@dataclass(frozen=True)
class LoopResult:
    """One model's timing."""

    model: str
    runtime: str
    iterations: int
    median_hz: float
    p95_hz: float
    median_ms: float
    p95_ms: float


@dataclass(frozen=True)
class LoopRateReport:
    """V+S against the RNN and the bare ResNet forward, under the same settings."""

    settings: LoopSettings
    vs: LoopResult
    rnn: LoopResult
    floor: LoopResult
    runtime: str
    """The runtime that ran (``auto`` resolved)."""

    @property
    def ratio(self) -> float:
        """V+S median rate over the RNN's."""
        return self.vs.median_hz / self.rnn.median_hz

    @property
    def floor_ratio(self) -> float:
        """V+S median latency over the bare forward's (1.0 = nothing beyond the ResNet)."""
        return self.vs.median_ms / self.floor.median_ms

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {
            "settings": asdict(self.settings),
            "runtime": self.runtime,
            "vs": asdict(self.vs),
            "rnn": asdict(self.rnn),
            "floor": asdict(self.floor),
            "ratio_vs_over_rnn": self.ratio,
            "ratio_vs_over_floor": self.floor_ratio,
        }


# --------------------------------------------------------------------------------------------
# Reference pre-processing (the per-step form, kept for comparison and tests)


def crop_resize(frame_bgr: U8, box: tuple[int, int, int], size: int) -> U8:
    """Crop the box and resize to ``size``×``size`` (area interpolation when shrinking)."""
    x0, y0, s = box
    crop = frame_bgr[y0 : y0 + s, x0 : x0 + s]
    interp = cv2.INTER_AREA if s > size else cv2.INTER_LINEAR
    return np.asarray(cv2.resize(crop, (size, size), interpolation=interp), dtype=np.uint8)


def normalise_rgb(crop_bgr: U8) -> F32:
    """BGR uint8 (S, S, 3) → ImageNet-normalised RGB (1, 3, S, S) float32."""
    rgb = cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0
    x = (rgb - IMAGENET_MEAN) / IMAGENET_STD
    return np.ascontiguousarray(x.transpose(2, 0, 1)[None])


def build_models(settings: LoopSettings) -> tuple[nn.Module, nn.Module]:
    """Untrained V+S and RNN networks (eval mode) from ``estimators.models``."""
    from estimators.models import ModelConfig, ModelKind, build_model

    def make(kind: ModelKind) -> nn.Module:
        cfg = ModelConfig.model_validate(
            {
                "kind": kind,
                "backbone": settings.backbone,
                "backbone_width": settings.backbone_width,
                "image_size": settings.image_size,
            }
        )
        return build_model(cfg).eval()

    return make(ModelKind.VS), make(ModelKind.RNN)


# --------------------------------------------------------------------------------------------
# The loops


def _frames(settings: LoopSettings, n: int = 4) -> list[U8]:
    rng = np.random.default_rng(settings.seed)
    shape = (settings.frame_height, settings.frame_width, 3)
    return [rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(n)]


def _result(model: str, runtime: str, latencies_s: list[float]) -> LoopResult:
    lat = np.asarray(latencies_s)
    median, p95 = float(np.median(lat)), float(np.percentile(lat, 95))
    return LoopResult(
        model=model,
        runtime=runtime,
        iterations=len(lat),
        median_hz=1.0 / median,
        p95_hz=1.0 / p95,
        median_ms=1e3 * median,
        p95_ms=1e3 * p95,
    )


def _check(settings: LoopSettings) -> None:
    if settings.iterations < 1 or settings.warmup < 0 or settings.block < 1:
        raise EstimatorError(
            f"iterations {settings.iterations} and block {settings.block} must be >= 1 "
            f"and warmup {settings.warmup} >= 0"
        )
    if settings.runtime not in RUNTIMES:
        raise EstimatorError(f"runtime {settings.runtime!r}: expected one of {RUNTIMES}")
    if settings.rnn_mode not in ("window", "stream", "reencode") or settings.seq_len < 1:
        raise EstimatorError(
            f"rnn_mode {settings.rnn_mode!r} (window, stream or reencode), "
            f"seq_len {settings.seq_len} (>= 1)"
        )
    resolve_runtime(settings.runtime, settings.device)  # refuses onnx/bf16 off the CPU
    try:
        device = torch.device(settings.device)
    except RuntimeError as exc:
        raise EstimatorError(f"device {settings.device!r}: {exc}") from exc
    if device.type == "cuda" and not torch.cuda.is_available():
        raise EstimatorError("device cuda requested but no CUDA device is available")


def run_loops(
    settings: LoopSettings,
    models: tuple[nn.Module, nn.Module] | None = None,
    progress: Callable[[str, int], None] | None = None,
) -> LoopRateReport:
    """Time the V+S and RNN online loops and the bare forward; ``models`` defaults to
    :func:`build_models`. ``progress(name, calls_done)`` after each timed or warm-up call."""
    _check(settings)
    runtime = resolve_runtime(settings.runtime, settings.device)
    vs_net, rnn_net = models if models is not None else build_models(settings)
    size = settings.image_size
    dims = {
        "frame_width": settings.frame_width,
        "frame_height": settings.frame_height,
        "image_size": size,
        "runtime": runtime,
        "device": settings.device,
    }
    vs = VsPredictor(vs_net, **dims)  # type: ignore[arg-type]
    rnn = RnnPredictor(
        rnn_net,
        mode=settings.rnn_mode,
        seq_len=settings.seq_len,
        **dims,  # type: ignore[arg-type]
    )
    backbone = getattr(vs_net, "backbone", None)
    if not isinstance(backbone, nn.Module):
        raise EstimatorError(f"{type(vs_net).__name__} lacks .backbone: not an image model")
    img0 = np.zeros((1, 3, size, size), np.float32)
    bare = make_infer(
        backbone, (img0,), ["image"], ["features"], runtime, torch.device(settings.device)
    )
    frames = _frames(settings)
    rng = np.random.default_rng(settings.seed + 1)
    raw_state = rng.normal(size=(len(frames), N_STATE)).astype(np.float32)
    float_images = [np.ascontiguousarray(rng.normal(size=img0.shape), np.float32) for _ in frames]

    def call(name: str, i: int) -> float:
        k = i % len(frames)
        t0 = time.perf_counter()
        if name == "vs":
            vs(frames[k], raw_state[k])
        elif name == "rnn":
            rnn(frames[k], raw_state[k])
        else:
            bare(float_images[k])
        return time.perf_counter() - t0

    names = ("floor", "vs", "rnn")
    latencies: dict[str, list[float]] = {n: [] for n in names}
    done = dict.fromkeys(names, 0)
    for name in names:
        for i in range(settings.warmup):
            call(name, i)
            done[name] += 1
            if progress is not None:
                progress(name, done[name] - 1)
    while any(len(latencies[n]) < settings.iterations for n in names):
        for name in names:
            lat = latencies[name]
            for _ in range(min(settings.block, settings.iterations - len(lat))):
                lat.append(call(name, done[name]))
                done[name] += 1
                if progress is not None:
                    progress(name, done[name] - 1)
    return LoopRateReport(
        settings=settings,
        vs=_result("V+S", runtime, latencies["vs"]),
        rnn=_result(f"RNN ({settings.rnn_mode})", runtime, latencies["rnn"]),
        floor=_result(f"bare {settings.backbone} forward", runtime, latencies["floor"]),
        runtime=runtime,
    )
