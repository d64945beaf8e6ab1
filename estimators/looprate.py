"""The study's online loop, timed: how fast V+S and the RNN turn camera frames into force.

Per iteration, from a raw camera frame (BGR uint8, as a driver delivers it) and a raw state row:

- **V+S**: crop the tissue box (the study's 300×300 around the tissue; centred here, and no
  larger than the frame), resize to the network's input, BGR→RGB, ImageNet-normalise, z-score
  the state, infer.
- **RNN**: crop and resize as V+S, convert to grey, update the running mean grey image
  (incremental mean over the frames seen), push the frame into a ring buffer of the last 21,
  build the space-time image (frames t-20, t-10, t minus the running mean, /255, as in
  ``estimators.data``), encode it once (ResNet → tanh) and keep the last 60 steps (encoding
  and z-scored state). Then, ``rnn_mode="window"`` (default): run the LSTM over those 60 steps
  from a zero state, exactly as the network was trained (until 60 frames have arrived the
  first step repeats, as training sequences do at a clip's start); ``rnn_mode="stream"``:
  advance the LSTM by one step from the carried (h, c), the cheapest online form (its state
  then reaches back further than the 60 steps it was trained on); ``rnn_mode="reencode"``:
  run the trained network whole on the last 60 space-time images and states each frame (no
  cached encodings: 60 ResNet passes per frame, the naive online use of the sequence model).

Latency is wall time per iteration, frame in to force out on the host. The two loops run
interleaved (one V+S iteration, then one RNN iteration, each with its own state), so a drift
in the machine's load affects both alike and their ratio stays meaningful. Rates:
``median_hz`` = 1 / median latency; ``p95_hz`` = 1 / 95th-percentile latency (the rate 95 %
of iterations meet). The ONNX Runtime path exports the per-step models with
``torch.onnx.export`` (TorchScript exporter): V+S, and the RNN's encoder and LSTM head (or
its one-step cell), and runs them in ``onnxruntime.InferenceSession`` on the CPU; the
pre-processing is the same numpy/OpenCV code for both runtimes. Untrained weights time the
same as trained ones.
"""

from __future__ import annotations

import io
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Literal

import cv2
import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor, nn

from estimators.errors import EstimatorError
from schemas.features import N_STATE

Runtime = Literal["torch", "onnx"]
RnnMode = Literal["window", "stream", "reencode"]
F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
#: The study's crop side (px) around the tissue.
CROP_PX = 300
#: Space-time offsets (frames back from t) and the ring buffer they need.
OFFSETS: tuple[int, int, int] = (20, 10, 0)


@dataclass(frozen=True)
class LoopSettings:
    """What to time."""

    iterations: int = 1000
    warmup: int = 10
    runtime: Runtime = "torch"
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
    """V+S against the RNN under the same settings."""

    settings: LoopSettings
    vs: LoopResult
    rnn: LoopResult

    @property
    def ratio(self) -> float:
        """V+S median rate over the RNN's."""
        return self.vs.median_hz / self.rnn.median_hz

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {
            "settings": asdict(self.settings),
            "vs": asdict(self.vs),
            "rnn": asdict(self.rnn),
            "ratio_vs_over_rnn": self.ratio,
        }


# --------------------------------------------------------------------------------------------
# Pre-processing (numpy / OpenCV, the same for both runtimes)


def crop_box(width: int, height: int, side: int = CROP_PX) -> tuple[int, int, int]:
    """(x0, y0, side) of a centred square crop no larger than the frame."""
    s = min(side, width, height)
    return (width - s) // 2, (height - s) // 2, s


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


class SpaceTime:
    """The RNN's image input, kept up online: running mean grey image and the last 21 frames.

    Before 20 frames have arrived the missing ones repeat the first frame, as the training
    sequences do at a clip's start.
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self.count = 0
        self.mean = np.zeros((size, size), np.float32)
        self.ring = np.zeros((max(OFFSETS) + 1, size, size), np.float32)

    def push(self, crop_bgr: U8) -> F32:
        """Add a frame (cropped, resized BGR); return the space-time image (1, 3, S, S)."""
        grey = cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
        self.count += 1
        self.mean += (grey - self.mean) / np.float32(self.count)
        n = len(self.ring)
        if self.count == 1:
            self.ring[:] = grey
        self.ring[(self.count - 1) % n] = grey
        chans = []
        for o in OFFSETS:
            back = min(o, self.count - 1)
            chans.append(self.ring[(self.count - 1 - back) % n])
        st = (np.stack(chans) - self.mean) / np.float32(255.0)
        return np.ascontiguousarray(st[None], dtype=np.float32)


# --------------------------------------------------------------------------------------------
# Per-step models


class RecurrentStep(nn.Module):
    """One online step of the RNN: (space-time image, state, h, c) → (force, h, c)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        for name in ("backbone", "lstm", "out"):
            if not isinstance(getattr(net, name, None), nn.Module):
                raise EstimatorError(f"{type(net).__name__} lacks .{name}: not the RNN model")
        self.backbone: nn.Module = getattr(net, "backbone")  # noqa: B009
        self.lstm: nn.LSTM = getattr(net, "lstm")  # noqa: B009
        self.out: nn.Module = getattr(net, "out")  # noqa: B009

    def forward(self, image: Tensor, state: Tensor, h: Tensor, c: Tensor) -> tuple[Tensor, ...]:
        enc = torch.tanh(self.backbone(image))
        seq, (h2, c2) = self.lstm(torch.cat([enc, state], dim=1).unsqueeze(1), (h, c))
        return self.out(seq[:, -1]), h2, c2


class RecurrentEncoder(nn.Module):
    """The RNN's per-frame encoder: space-time image (1, 3, S, S) → tanh(ResNet) (1, E)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.backbone: nn.Module = RecurrentStep(net).backbone

    def forward(self, image: Tensor) -> Tensor:
        return torch.tanh(self.backbone(image))


class RecurrentHead(nn.Module):
    """The RNN's sequence head: steps (1, T, E + 54) → force at the last step (1, 3)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        step = RecurrentStep(net)
        self.lstm = step.lstm
        self.out = step.out

    def forward(self, steps: Tensor) -> Tensor:
        seq, _ = self.lstm(steps)
        return self.out(seq[:, -1])  # type: ignore[no-any-return]


class StepWindow:
    """The last ``length`` RNN inputs (encoding ⊕ state), oldest first; the first repeats
    until the window is full."""

    def __init__(self, length: int, width: int) -> None:
        self.steps = np.zeros((length, width), np.float32)
        self.count = 0

    def push(self, step: F32) -> F32:
        """Add one step (width,); return the window (1, length, width)."""
        if self.count == 0:
            self.steps[:] = step
        else:
            self.steps[:-1] = self.steps[1:]
            self.steps[-1] = step
        self.count += 1
        return self.steps[None]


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


def lstm_shape(step: RecurrentStep) -> tuple[int, int]:
    """(layers, hidden) of the step's LSTM."""
    return int(step.lstm.num_layers), int(step.lstm.hidden_size)


Infer = Callable[..., list[F32]]


def _torch_infer(module: nn.Module, device: torch.device) -> Infer:
    module.to(device).eval()

    def run(*arrays: F32) -> list[F32]:
        with torch.inference_mode():
            outs = module(*(torch.from_numpy(a).to(device) for a in arrays))
        if isinstance(outs, Tensor):
            outs = (outs,)
        return [o.float().cpu().numpy() for o in outs]

    return run


def _onnx_infer(
    module: nn.Module, examples: tuple[F32, ...], inputs: list[str], outputs: list[str]
) -> Infer:
    import onnxruntime as ort

    module = module.cpu().eval()
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module,
            tuple(torch.from_numpy(e) for e in examples),
            buf,  # type: ignore[arg-type]  # the TorchScript exporter writes to file objects
            dynamo=False,
            input_names=inputs,
            output_names=outputs,
            opset_version=17,
        )
    session = ort.InferenceSession(buf.getvalue(), providers=["CPUExecutionProvider"])

    def run(*arrays: F32) -> list[F32]:
        outs = session.run(None, dict(zip(inputs, arrays, strict=True)))
        return [np.asarray(o, dtype=np.float32) for o in outs]

    return run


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


def run_loops(
    settings: LoopSettings,
    models: tuple[nn.Module, nn.Module] | None = None,
    progress: Callable[[str, int], None] | None = None,
) -> LoopRateReport:
    """Time the V+S and RNN online loops; ``models`` defaults to :func:`build_models`."""
    if settings.iterations < 1 or settings.warmup < 0:
        raise EstimatorError(
            f"iterations {settings.iterations} must be >= 1 and warmup {settings.warmup} >= 0"
        )
    if settings.runtime not in ("torch", "onnx"):
        raise EstimatorError(f"runtime {settings.runtime!r}: expected torch or onnx")
    if settings.rnn_mode not in ("window", "stream", "reencode") or settings.seq_len < 1:
        raise EstimatorError(
            f"rnn_mode {settings.rnn_mode!r} (window, stream or reencode), "
            f"seq_len {settings.seq_len} (>= 1)"
        )
    if settings.runtime == "onnx" and settings.device != "cpu":
        raise EstimatorError("the ONNX Runtime path runs on the CPU: use --device cpu")
    try:
        device = torch.device(settings.device)
    except RuntimeError as exc:
        raise EstimatorError(f"device {settings.device!r}: {exc}") from exc
    if device.type == "cuda" and not torch.cuda.is_available():
        raise EstimatorError("device cuda requested but no CUDA device is available")
    vs_net, rnn_net = models if models is not None else build_models(settings)
    step = RecurrentStep(rnn_net).eval()
    layers, hidden = lstm_shape(step)
    size = settings.image_size
    frames = _frames(settings)
    box = crop_box(settings.frame_width, settings.frame_height)
    rng = np.random.default_rng(settings.seed + 1)
    raw_state = rng.normal(size=(len(frames), N_STATE)).astype(np.float32)
    state_mean = np.zeros(N_STATE, np.float32)
    state_std = np.ones(N_STATE, np.float32)
    img0 = np.zeros((1, 3, size, size), np.float32)
    st0 = np.zeros((1, N_STATE), np.float32)
    h0 = np.zeros((layers, 1, hidden), np.float32)

    with torch.inference_mode():
        enc_width = int(RecurrentEncoder(rnn_net).eval()(torch.from_numpy(img0)).shape[1])
    window0 = np.zeros((1, settings.seq_len, enc_width + N_STATE), np.float32)
    mode = settings.rnn_mode
    seq_images0 = np.zeros((1, settings.seq_len, 3, size, size), np.float32)
    seq_states0 = np.zeros((1, settings.seq_len, N_STATE), np.float32)
    rnn_parts: list[tuple[nn.Module, tuple[F32, ...], list[str], list[str]]]
    if mode == "stream":
        rnn_parts = [
            (step, (img0, st0, h0, h0), ["image", "state", "h", "c"], ["force", "h_out", "c_out"])
        ]
    elif mode == "window":
        rnn_parts = [
            (RecurrentEncoder(rnn_net), (img0,), ["image"], ["encoding"]),
            (RecurrentHead(rnn_net), (window0,), ["steps"], ["force"]),
        ]
    else:
        rnn_parts = [(rnn_net, (seq_images0, seq_states0), ["images", "states"], ["force"])]
    parts = [(vs_net, (img0, st0), ["image", "state"], ["force"]), *rnn_parts]
    if settings.runtime == "onnx":
        infers = [_onnx_infer(m, ex, ins, outs) for m, ex, ins, outs in parts]
    else:
        infers = [_torch_infer(m, device) for m, _, _, _ in parts]
    vs_infer = infers[0]

    total = settings.warmup + settings.iterations
    space_time = SpaceTime(size)
    carry = [h0.copy(), h0.copy()]
    window = StepWindow(settings.seq_len, enc_width + N_STATE)
    image_window = StepWindow(settings.seq_len, 3 * size * size)
    state_window = StepWindow(settings.seq_len, N_STATE)

    def vs_iteration(i: int) -> float:
        t0 = time.perf_counter()
        x = normalise_rgb(crop_resize(frames[i % len(frames)], box, size))
        s = ((raw_state[i % len(frames)] - state_mean) / state_std)[None]
        force = vs_infer(x, s)[0]
        dt = time.perf_counter() - t0
        if force.shape != (1, 3):
            raise EstimatorError(f"V+S returned shape {force.shape}, expected (1, 3)")
        return dt

    def rnn_iteration(i: int) -> float:
        t0 = time.perf_counter()
        x = space_time.push(crop_resize(frames[i % len(frames)], box, size))
        s = ((raw_state[i % len(frames)] - state_mean) / state_std)[None]
        if mode == "stream":
            force, carry[0], carry[1] = infers[1](x, s, carry[0], carry[1])
        elif mode == "window":
            enc = infers[1](x)[0]
            force = infers[2](window.push(np.concatenate([enc[0], s[0]])))[0]
        else:
            images = image_window.push(x.reshape(-1)).reshape(1, -1, 3, size, size)
            force = infers[1](images, state_window.push(s[0]))[0]
        dt = time.perf_counter() - t0
        if force.shape != (1, 3):
            raise EstimatorError(f"RNN returned shape {force.shape}, expected (1, 3)")
        return dt

    # Interleaved, so both loops see the same machine load (a shared machine's load drifts).
    vs_lat: list[float] = []
    rnn_lat: list[float] = []
    for i in range(total):
        for name, iteration, latencies in (
            ("vs", vs_iteration, vs_lat),
            ("rnn", rnn_iteration, rnn_lat),
        ):
            dt = iteration(i)
            if i >= settings.warmup:
                latencies.append(dt)
            if progress is not None:
                progress(name, i)

    return LoopRateReport(
        settings=settings,
        vs=_result("V+S", settings.runtime, vs_lat),
        rnn=_result(f"RNN ({settings.rnn_mode})", settings.runtime, rnn_lat),
    )
