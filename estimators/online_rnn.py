"""The RNN's online estimator: per frame, one ResNet pass on the new space-time image, its
encoding cached with the state, and the LSTM over the cached window.

Per frame: crop and resize as V+S (:class:`estimators.online.FramePrep`), convert to grey,
update the running mean grey image (incremental mean over the frames seen), push the frame
into a ring buffer of the last 21, build the space-time image (frames t-20, t-10, t minus the
running mean, /255, as in ``estimators.data``), encode it once (ResNet → tanh) and keep the
last 60 steps (encoding and z-scored state). Then, ``mode="window"`` (default): run the LSTM
over those 60 steps from a zero state, exactly as the network was trained (until 60 frames
have arrived the first step repeats, as training sequences do at a clip's start);
``mode="stream"``: advance the LSTM by one step from the carried (h, c), the cheapest online
form (its state then reaches back further than the 60 steps it was trained on);
``mode="reencode"``: run the trained network whole on the last 60 space-time images and
states each frame (no cached encodings: 60 ResNet passes per frame, the naive online use).

Because the encodings are cached, the RNN's per-frame cost is the V+S's ResNet pass plus a
small LSTM: the two loops run level at the study's sizes.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
import torch
from torch import Tensor, nn

from estimators.errors import EstimatorError
from estimators.online import F32, U8, FramePrep, make_infer, resolve_runtime
from schemas.features import N_STATE

RnnMode = Literal["window", "stream", "reencode"]
#: Space-time offsets (frames back from t) and the ring buffer they need.
OFFSETS: tuple[int, int, int] = (20, 10, 0)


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


def lstm_shape(step: RecurrentStep) -> tuple[int, int]:
    """(layers, hidden) of the step's LSTM."""
    return int(step.lstm.num_layers), int(step.lstm.hidden_size)


class RnnPredictor:
    """The RNN online estimator: ``predictor(frame_bgr, state) → force (3,) in N``, keeping
    the space-time buffers and the window of cached encodings between calls (one clip)."""

    def __init__(
        self,
        net: nn.Module,
        *,
        frame_width: int,
        frame_height: int,
        image_size: int,
        mode: RnnMode = "window",
        seq_len: int = 60,
        runtime: str = "auto",
        device: str = "cpu",
        stats: tuple[F32, F32, F32, F32] | None = None,
        box: tuple[int, int, int, int] | None = None,
        threads: int | None = None,
    ) -> None:
        if mode not in ("window", "stream", "reencode") or seq_len < 1:
            raise EstimatorError(
                f"rnn_mode {mode!r} (window, stream or reencode), seq_len {seq_len} (>= 1)"
            )
        self.runtime = resolve_runtime(runtime, device)
        self.mode = mode
        self.prep = FramePrep(frame_width, frame_height, image_size, box=box)
        size = image_size
        net = net.eval()
        step = RecurrentStep(net).eval()
        layers, hidden = lstm_shape(step)
        self.state_mean, self.state_std, self.force_mean, self.force_std = stats or (
            np.zeros(N_STATE, np.float32),
            np.ones(N_STATE, np.float32),
            np.zeros(3, np.float32),
            np.ones(3, np.float32),
        )
        img0 = np.zeros((1, 3, size, size), np.float32)
        st0 = np.zeros((1, N_STATE), np.float32)
        h0 = np.zeros((layers, 1, hidden), np.float32)
        with torch.inference_mode():
            enc_width = int(RecurrentEncoder(net).eval()(torch.from_numpy(img0)).shape[1])
        dev = torch.device(device)
        rt = self.runtime
        if mode == "stream":
            ins, outs = ["image", "state", "h", "c"], ["force", "h_out", "c_out"]
            self.infers = [make_infer(step, (img0, st0, h0, h0), ins, outs, rt, dev, threads)]
        elif mode == "window":
            window0 = np.zeros((1, seq_len, enc_width + N_STATE), np.float32)
            self.infers = [
                make_infer(
                    RecurrentEncoder(net), (img0,), ["image"], ["encoding"], rt, dev, threads
                ),
                make_infer(RecurrentHead(net), (window0,), ["steps"], ["force"], rt, dev, threads),
            ]
        else:
            seq_images0 = np.zeros((1, seq_len, 3, size, size), np.float32)
            seq_states0 = np.zeros((1, seq_len, N_STATE), np.float32)
            ins = ["images", "states"]
            self.infers = [
                make_infer(net, (seq_images0, seq_states0), ins, ["force"], rt, dev, threads)
            ]
        self.size = size
        self.space_time = SpaceTime(size)
        self.carry = [h0.copy(), h0.copy()]
        self.window = StepWindow(seq_len, enc_width + N_STATE)
        self.image_window = StepWindow(seq_len, 3 * size * size)
        self.state_window = StepWindow(seq_len, N_STATE)

    def __call__(self, frame_bgr: U8, state: F32) -> F32:
        x = self.space_time.push(self.prep(frame_bgr)[0])
        s = ((np.asarray(state, np.float32) - self.state_mean) / self.state_std)[None]
        s = s.astype(np.float32)
        if self.mode == "stream":
            force, self.carry[0], self.carry[1] = self.infers[0](x, s, *self.carry)
        elif self.mode == "window":
            enc = self.infers[0](x)[0]
            force = self.infers[1](self.window.push(np.concatenate([enc[0], s[0]])))[0]
        else:
            size = self.size
            images = self.image_window.push(x.reshape(-1)).reshape(1, -1, 3, size, size)
            force = self.infers[0](images, self.state_window.push(s[0]))[0]
        if force.shape != (1, 3):
            raise EstimatorError(f"RNN returned shape {force.shape}, expected (1, 3)")
        return np.asarray(force[0] * self.force_std + self.force_mean, dtype=np.float32)
