"""Online force estimation: a camera frame and a state row in, the force in N out.

A predictor is an object called once per camera frame::

    predictor = VsPredictor(net, normalisation, frame_width=960, frame_height=540)
    force_n = predictor(frame_bgr, state)   # (H, W, 3) uint8, (54,) raw SI → (3,) N

:class:`VsPredictor` wraps V+S; :class:`estimators.online_rnn.RnnPredictor` the RNN. Both
keep whatever state they need between frames, so a live command can feed them a recorder's
samples as they arrive; ``estimators.looprate`` times them.

Per frame the host only crops the tissue box (a view, no copy) and resizes it once
(:class:`FramePrep`, area interpolation); the colour flip and ImageNet normalisation run
inside the network's graph (:class:`estimators.imageinput.ImageInput`), the state is
z-scored and the force brought back to N with the training statistics.

Runtimes (:func:`make_infer`), chosen by name:

- ``onnx``: the per-step graph exported with ``torch.onnx.export`` and run by ONNX Runtime
  on the CPU with all graph optimisations, one session per model, ``intra_op`` threads = the
  cores this process may use, and **no spinning** (``session.intra_op.allow_spinning = 0``):
  a spinning pool burns its cores between calls, so several sessions, or other jobs on a
  shared machine, starve each other; without it ORT holds its rate under load.
- ``torch``: eager PyTorch (any device).
- ``bf16``: TorchScript traced and frozen under bfloat16 autocast, channels last, on the CPU:
  oneDNN's AMX / AVX-512-BF16 kernels. Only where the CPU has them (:func:`bf16_supported`).
- ``auto``: ``bf16`` where supported, else ``onnx`` (``torch`` on a GPU).
"""

from __future__ import annotations

import io
import os
import warnings
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor, nn

from estimators.errors import EstimatorError
from estimators.imageinput import ImageInput
from schemas.features import N_STATE

Runtime = Literal["torch", "onnx", "bf16", "auto"]
RUNTIMES: tuple[str, ...] = ("torch", "onnx", "bf16", "auto")
F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]
Infer = Callable[..., list[F32]]

#: The study's crop side (px) around the tissue.
CROP_PX = 300

#: CPU flags (``/proc/cpuinfo``) that give oneDNN fast bfloat16 matrix kernels.
BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def crop_box(width: int, height: int, side: int = CROP_PX) -> tuple[int, int, int]:
    """(x0, y0, side) of a centred square crop no larger than the frame."""
    s = min(side, width, height)
    return (width - s) // 2, (height - s) // 2, s


class FramePrep:
    """Crop the tissue box of a camera frame and resize it to the network's input, one pass.

    The crop is a view of the frame; ``cv2.resize`` writes the (1, S, S, 3) uint8 BGR batch
    straight into a buffer this object owns (area interpolation when shrinking, as the
    curator's). Returns that buffer: copy it to keep it past the next call.

    ``box`` (x, y, width, height, recorded pixels): the session's tissue crop box, as curation
    crops it; default a centred ``side`` square.
    """

    def __init__(
        self,
        frame_width: int,
        frame_height: int,
        size: int,
        side: int = CROP_PX,
        box: tuple[int, int, int, int] | None = None,
    ):
        self.frame_shape = (frame_height, frame_width)
        if box is None:
            x0, y0, s = crop_box(frame_width, frame_height, side)
            box = (x0, y0, s, s)
        x0, y0, w, h = box
        if w <= 0 or h <= 0 or x0 < 0 or y0 < 0 or x0 + w > frame_width or y0 + h > frame_height:
            raise EstimatorError(
                f"crop box {x0},{y0},{w},{h} does not fit a {frame_width}x{frame_height} frame"
            )
        self.box = box
        self.size = size
        self.interp = cv2.INTER_AREA if max(w, h) > size else cv2.INTER_LINEAR
        self.out: U8 = np.zeros((1, size, size, 3), np.uint8)

    def __call__(self, frame_bgr: U8) -> U8:
        if frame_bgr.shape[:2] != self.frame_shape or frame_bgr.dtype != np.uint8:
            raise EstimatorError(
                f"frame {frame_bgr.shape} {frame_bgr.dtype}: expected uint8 "
                f"({self.frame_shape[0]}, {self.frame_shape[1]}, 3) BGR"
            )
        x0, y0, w, h = self.box
        crop = frame_bgr[y0 : y0 + h, x0 : x0 + w]
        cv2.resize(crop, (self.size, self.size), dst=self.out[0], interpolation=self.interp)
        return self.out


# --------------------------------------------------------------------------------------------
# Runtimes


@cache
def cpu_flags(cpuinfo: Path = Path("/proc/cpuinfo")) -> frozenset[str]:
    """The CPU's feature flags (empty where ``/proc/cpuinfo`` is not readable)."""
    try:
        text = cpuinfo.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return frozenset()
    for line in text.splitlines():
        if line.startswith("flags"):
            return frozenset(line.partition(":")[2].split())
    return frozenset()


def bf16_supported() -> bool:
    """Whether this CPU runs bfloat16 matrix kernels natively (AMX or AVX-512-BF16)."""
    mkldnn = bool(torch.backends.mkldnn.is_available())  # type: ignore[no-untyped-call]
    return mkldnn and any(f in cpu_flags() for f in BF16_FLAGS)


def resolve_runtime(runtime: str, device: str = "cpu") -> str:
    """The runtime that will run: ``auto`` resolved; refuses what this machine cannot do."""
    if runtime not in RUNTIMES:
        raise EstimatorError(f"runtime {runtime!r}: expected one of {', '.join(RUNTIMES)}")
    if runtime == "auto" and device != "cpu":
        return "torch"
    if runtime in ("onnx", "bf16") and device != "cpu":
        raise EstimatorError(f"the {runtime} runtime runs on the CPU: use --device cpu")
    if runtime == "auto":
        return "bf16" if bf16_supported() else "onnx"
    if runtime == "bf16" and not bf16_supported():
        raise EstimatorError(
            f"runtime bf16: this CPU lacks {' and '.join(BF16_FLAGS)} (see /proc/cpuinfo)"
        )
    return runtime


def cpu_threads() -> int:
    """Cores this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _as_tensors(arrays: tuple[npt.NDArray[np.generic], ...], device: torch.device) -> list[Tensor]:
    return [torch.from_numpy(a).to(device) for a in arrays]


def _outputs(outs: Tensor | tuple[Tensor, ...]) -> list[F32]:
    if isinstance(outs, Tensor):
        outs = (outs,)
    return [np.asarray(o.float().cpu().numpy(), dtype=np.float32) for o in outs]


def _torch_infer(module: nn.Module, device: torch.device) -> Infer:
    module.to(device).eval()

    def run(*arrays: npt.NDArray[np.generic]) -> list[F32]:
        with torch.inference_mode():
            return _outputs(module(*_as_tensors(arrays, device)))

    return run


def _bf16_infer(module: nn.Module, examples: tuple[npt.NDArray[np.generic], ...]) -> Infer:
    module = module.cpu().eval().to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    ex = _as_tensors(examples, torch.device("cpu"))
    with (
        torch.inference_mode(),
        torch.autocast("cpu", dtype=torch.bfloat16),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(module, tuple(ex))  # type: ignore[no-untyped-call]
        frozen = torch.jit.freeze(traced)
        for _ in range(2):  # the first calls let the profiling executor specialise
            frozen(*ex)

    def run(*arrays: npt.NDArray[np.generic]) -> list[F32]:
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
            return _outputs(frozen(*_as_tensors(arrays, torch.device("cpu"))))

    return run


def onnx_session_options(threads: int | None = None) -> object:
    """ONNX Runtime session options for a shared CPU: all graph optimisations, sequential
    execution, ``threads`` intra-op threads (default: this process's cores), no spinning."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.intra_op_num_threads = threads or cpu_threads()
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
    return opts


def _onnx_infer(
    module: nn.Module,
    examples: tuple[npt.NDArray[np.generic], ...],
    inputs: list[str],
    outputs: list[str],
    threads: int | None = None,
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
    session = ort.InferenceSession(
        buf.getvalue(),
        sess_options=onnx_session_options(threads),
        providers=["CPUExecutionProvider"],
    )

    # The exporter drops inputs the graph never reads (V's state): feed only what it kept.
    kept = {i.name for i in session.get_inputs()}

    def run(*arrays: npt.NDArray[np.generic]) -> list[F32]:
        feed = {n: a for n, a in zip(inputs, arrays, strict=True) if n in kept}
        outs = session.run(None, feed)
        return [np.asarray(o, dtype=np.float32) for o in outs]

    return run


def make_infer(
    module: nn.Module,
    examples: tuple[npt.NDArray[np.generic], ...],
    inputs: list[str],
    outputs: list[str],
    runtime: str,
    device: torch.device | None = None,
    threads: int | None = None,
) -> Infer:
    """``module`` as a function of numpy arrays shaped like ``examples``, on a *resolved*
    runtime (:func:`resolve_runtime`): ``torch``, ``onnx`` or ``bf16``. ``threads``: ONNX
    Runtime's intra-op threads (default: this process's cores; 1 runs on the caller's thread,
    so the caller's scheduling priority applies to the model too)."""
    if runtime == "onnx":
        return _onnx_infer(module, examples, inputs, outputs, threads)
    if runtime == "bf16":
        return _bf16_infer(module, examples)
    if runtime == "torch":
        return _torch_infer(module, device or torch.device("cpu"))
    raise EstimatorError(f"runtime {runtime!r}: resolve it first (torch, onnx or bf16)")


# --------------------------------------------------------------------------------------------
# V+S


class VsStep(nn.Module):
    """V+S from the host's uint8 BGR crop: (1, S, S, 3) uint8, (1, 54) z-scored → (1, 3) z."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.input = ImageInput()
        self.net = net

    def forward(self, image: Tensor, state: Tensor) -> Tensor:
        return self.net(self.input(image), state)  # type: ignore[no-any-return]


class VsPredictor:
    """The V+S online estimator: ``predictor(frame_bgr, state) → force (3,) in N``.

    ``frame_bgr``: a camera frame (H, W, 3) uint8 BGR as a driver delivers it; ``state``: the
    54 raw features (contract 2, SI units) at that frame. ``state_mean``/``state_std`` and
    ``force_mean``/``force_std``: the run's training statistics (identity when None).
    """

    def __init__(
        self,
        net: nn.Module,
        *,
        frame_width: int,
        frame_height: int,
        image_size: int,
        runtime: str = "auto",
        device: str = "cpu",
        stats: tuple[F32, F32, F32, F32] | None = None,
        box: tuple[int, int, int, int] | None = None,
        threads: int | None = None,
    ) -> None:
        self.runtime = resolve_runtime(runtime, device)
        self.prep = FramePrep(frame_width, frame_height, image_size, box=box)
        mean_s, std_s, mean_f, std_f = stats or (
            np.zeros(N_STATE, np.float32),
            np.ones(N_STATE, np.float32),
            np.zeros(3, np.float32),
            np.ones(3, np.float32),
        )
        self.state_mean, self.state_std = mean_s, std_s
        self.force_mean, self.force_std = mean_f, std_f
        examples = (self.prep.out, np.zeros((1, N_STATE), np.float32))
        self.infer = make_infer(
            VsStep(net.eval()),
            examples,
            ["image", "state"],
            ["force"],
            self.runtime,
            torch.device(device),
            threads,
        )

    def __call__(self, frame_bgr: U8, state: F32) -> F32:
        image = self.prep(frame_bgr)
        z = ((np.asarray(state, np.float32) - self.state_mean) / self.state_std)[None]
        force = self.infer(image, z.astype(np.float32))[0]
        if force.shape != (1, 3):
            raise EstimatorError(f"V+S returned shape {force.shape}, expected (1, 3)")
        return np.asarray(force[0] * self.force_std + self.force_mean, dtype=np.float32)
