"""A trained run as a live predictor: ``predict(frame_bgr, raw_state) → force (3,) N``.

S, V and V+S through ``estimators.online.VsPredictor`` (S on eager torch: a small MLP that
has no image input to export); the RNN through ``estimators.online_rnn.RnnPredictor`` over its
trained window (``seq_len`` steps, cached encodings). Frames are cropped with the session's
tissue box and resized to the run's input size in one step, as curation crops them; the run's
ablation is applied to the raw state (the ablated features set to their training mean, which
z-scores to the 0 the network was trained with).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch

from estimators.errors import EstimatorError
from estimators.info import load_info
from estimators.models import ModelKind
from estimators.online import VsPredictor
from estimators.online_rnn import RnnPredictor
from estimators.runs import load_run
from schemas.features import ABLATION_INDICES
from schemas.session import SessionInfo

F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]

#: Calls on a blank frame before recording (S, V, V+S; the RNN keeps state between calls).
WARM_UP_CALLS = 2


@dataclass(frozen=True)
class LivePredictor:
    """What ``acq live`` runs per frame, and how it names it."""

    predict: Callable[[U8, F32], F32]
    prepare_state: Callable[[F32], F32]
    label: str
    """``KIND RUN_NAME``, e.g. ``vs vs-run``."""
    runtime: str
    image_size: int


def load_live_predictor(
    run_dir: Path, info: SessionInfo, runtime: str, threads: int | None = 1
) -> LivePredictor:
    """Load ``run_dir`` (best checkpoint, CPU) for frames of the session ``info`` describes.

    ``threads``: the model's CPU threads (ONNX Runtime intra-op, torch's pool); 1 (default)
    runs it on the estimator's own thread, which runs at a lower priority than the recorder's,
    so on a machine short of cores the model yields to recording. None: all cores.
    """
    run = load_run(Path(run_dir), device="cpu")
    if threads is not None:
        torch.set_num_threads(threads)
    cfg = run.config.train.model
    norm = run.normalisation
    stats = (norm.state_mean, norm.state_std, norm.force_mean, norm.force_std)
    geometry = info.rig
    box_model = geometry.tissue_crop_box
    box = (box_model.x, box_model.y, box_model.width, box_model.height)
    size = cfg.image_size or _curated_side(run.config.dataset.root, box)
    width, height = geometry.image_width, geometry.image_height
    predictor: VsPredictor | RnnPredictor
    if run.kind is ModelKind.RNN:
        predictor = RnnPredictor(
            run.model,
            frame_width=width,
            frame_height=height,
            image_size=size,
            mode="window",
            seq_len=cfg.seq_len,
            runtime=runtime,
            stats=stats,
            box=box,
            threads=threads,
        )
    else:
        chosen = "torch" if run.kind is ModelKind.S else runtime
        predictor = VsPredictor(
            run.model,
            frame_width=width,
            frame_height=height,
            image_size=size,
            runtime=chosen,
            stats=stats,
            box=box,
            threads=threads,
        )
        blank = np.zeros((height, width, 3), np.uint8)
        for _ in range(WARM_UP_CALLS):  # first calls allocate and plan: before the first frame
            predictor(blank, np.asarray(norm.state_mean, np.float32))
    ablate = run.config.train.ablate
    mean = norm.state_mean.astype(np.float32)
    cols = list(ABLATION_INDICES[ablate]) if ablate is not None else []

    def prepare(state: F32) -> F32:
        if not cols:
            return state
        out = state.copy()
        out[cols] = mean[cols]
        return out

    return LivePredictor(
        predict=predictor,
        prepare_state=prepare,
        label=f"{run.kind.value} {run.name}",
        runtime=predictor.runtime,
        image_size=size,
    )


def _curated_side(dataset_root: str, box: tuple[int, int, int, int]) -> int:
    """The side a run without its own input size was trained at: its dataset's image size
    (``info.json``), else the crop box's larger side (curated without resizing)."""
    try:
        info = load_info(Path(dataset_root))
    except (EstimatorError, OSError):  # the dataset is not on this machine
        return max(box[2], box[3])
    if info.image_size is not None:
        return int(max(info.image_size))
    return max(box[2], box[3])
