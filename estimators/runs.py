"""A training run's directory and loading a run back for inference.

Layout::

    RUN/
      config.json            RunConfig: the full training config, model config, normalisation,
                             the dataset's info.json sha256 and its shards' sha256s
      metrics.jsonl          one JSON object per epoch (see estimators.train)
      checkpoints/best.pt    the best validation epoch so far
      checkpoints/last.pt    the latest epoch (what --resume continues from)

Checkpoints hold only tensors, numbers, strings, lists and dicts, so they load with
``torch.load(..., weights_only=True)``: keys ``format``, ``epoch``, ``step``, ``val_loss``,
``best_val_loss``, ``best_epoch``, ``model`` (state dict), ``optimizer``, ``scaler`` (or None),
``model_config`` and ``normalisation`` (plain dicts).
"""

from __future__ import annotations

import platform
import shutil
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import torch
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from torch import nn
from torch.utils.data import DataLoader

from estimators.data import (
    FrameDataset,
    Normalisation,
    SequenceDataset,
    collate_samples,
    loader_worker_init,
)
from estimators.errors import CheckpointError, RunDirError
from estimators.imageinput import prepare_images
from estimators.info import load_info
from estimators.models import ModelConfig, ModelKind, build_model
from estimators.samplers import ClipSampler
from schemas.dataset import INFO_FILE
from schemas.features import Ablation
from schemas.files import atomic_path, sha256_file, write_bytes_atomic
from schemas.manifest import Split
from schemas.version import software_version

RUN_FORMAT: Literal[1] = 1
CONFIG_NAME = "config.json"
METRICS_NAME = "metrics.jsonl"
CHECKPOINT_DIR = "checkpoints"
BEST_NAME = "best.pt"
LAST_NAME = "last.pt"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class TrainConfig(_Model):
    """Every training option (``acq train``'s flags after defaults are resolved)."""

    dataset: str
    out: str
    model: ModelConfig
    epochs: Annotated[int, Field(gt=0)]
    max_steps: Annotated[int, Field(gt=0)] | None = None
    batch_size: Annotated[int, Field(gt=0)]
    lr: Annotated[float, Field(gt=0)]
    l1_weight: Annotated[float, Field(ge=0)] = 1e-3
    """Weight of the mean absolute prediction error added to the MSE (z-scored force)."""
    weight_decay: Annotated[float, Field(ge=0)] = 0.0
    device: str = "cpu"
    amp: bool = False
    """Mixed precision (torch.autocast); only on CUDA."""
    seed: int = 0
    ablate: Ablation | None = None
    workers: Annotated[int, Field(ge=0)] = 0
    pretrained: str | None = None
    train_split: Split = Split.TRAIN
    val_split: Split = Split.VAL
    world_size: Annotated[int, Field(gt=0)] = 1
    """Training processes (``torchrun``); ``batch_size`` is per process. Set by training."""


class DatasetRef(_Model):
    """Which dataset a run was trained on, by content."""

    root: str
    info_sha256: str
    shard_sha256: dict[str, str]
    """Shard path (relative to the root) → sha256 as listed in info.json."""


class RunConfig(_Model):
    """``config.json``."""

    format: Literal[1] = RUN_FORMAT
    created_utc: str
    train: TrainConfig
    dataset: DatasetRef
    normalisation: dict[str, list[float]]
    software: dict[str, str]


@dataclass(frozen=True)
class RunPaths:
    """The files of a run directory."""

    root: Path

    @property
    def config(self) -> Path:
        """``config.json``."""
        return self.root / CONFIG_NAME

    @property
    def metrics(self) -> Path:
        """``metrics.jsonl``."""
        return self.root / METRICS_NAME

    @property
    def best(self) -> Path:
        """The best validation epoch's checkpoint."""
        return self.root / CHECKPOINT_DIR / BEST_NAME

    @property
    def last(self) -> Path:
        """The latest epoch's checkpoint."""
        return self.root / CHECKPOINT_DIR / LAST_NAME


def dataset_ref(root: Path) -> DatasetRef:
    """Hashes that identify a dataset: info.json's sha256 and its shards' listed sha256s."""
    info = load_info(root)
    return DatasetRef(
        root=str(root),
        info_sha256=sha256_file(root / INFO_FILE),
        shard_sha256={s.path: s.sha256 for s in info.shards},
    )


def software_versions() -> dict[str, str]:
    """Versions that change a run's numbers."""
    return {
        "forcekit": software_version(),
        "torch": torch.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }


def new_run_config(train: TrainConfig, normalisation: Normalisation) -> RunConfig:
    """The config of a new run of ``train`` (hashes the dataset's info.json)."""
    return RunConfig(
        created_utc=datetime.now(UTC).isoformat(timespec="seconds"),
        train=train,
        dataset=dataset_ref(Path(train.dataset)),
        normalisation=normalisation.to_dict(),
        software=software_versions(),
    )


def prepare_run_dir(run_dir: Path, *, resume: bool, force: bool) -> RunPaths:
    """Make ``run_dir`` ready. A non-empty directory is refused unless ``resume`` (it must hold
    a run with ``checkpoints/last.pt``) or ``force`` (it must be empty or hold a run: its
    config, metrics and checkpoints are deleted; any other content makes it refuse, so a
    mistyped path never wipes unrelated files)."""
    paths = RunPaths(run_dir)
    if resume and force:
        raise RunDirError(f"{run_dir}: choose --resume or --force, not both")
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirError(f"{run_dir}: exists and is not a directory")
    entries = sorted(p.name for p in run_dir.iterdir()) if run_dir.is_dir() else []
    if resume:
        if not paths.config.is_file() or not paths.last.is_file():
            raise RunDirError(
                f"{run_dir}: nothing to resume (needs {CONFIG_NAME} and {paths.last})"
            )
        return paths
    if entries:
        if not force:
            raise RunDirError(
                f"{run_dir}: not empty ({', '.join(entries[:5])}); "
                "pass --resume to continue it or --force to replace it"
            )
        ours = {CONFIG_NAME, METRICS_NAME, CHECKPOINT_DIR}
        if CONFIG_NAME not in entries or set(entries) - ours:
            raise RunDirError(
                f"{run_dir}: --force replaces only a run directory; it holds "
                f"{sorted(set(entries) - ours) or entries}"
            )
        paths.config.unlink()
        paths.metrics.unlink(missing_ok=True)
        shutil.rmtree(run_dir / CHECKPOINT_DIR, ignore_errors=True)
    (run_dir / CHECKPOINT_DIR).mkdir(parents=True, exist_ok=True)
    return paths


def write_run_config(paths: RunPaths, config: RunConfig) -> None:
    """Write ``config.json`` (via a temporary file and rename)."""
    write_bytes_atomic(paths.config, (config.model_dump_json(indent=2) + "\n").encode("utf-8"))


def read_run_config(run_dir: Path) -> RunConfig:
    """Read and validate ``RUN/config.json``."""
    path = RunPaths(run_dir).config
    try:
        return RunConfig.model_validate_json(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RunDirError(f"{path}: cannot read run config: {exc.strerror}") from exc
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(p) for p in first["loc"])
        raise RunDirError(f"{path}: invalid run config at {loc}: {first['msg']}") from exc


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """``torch.save`` via a temporary file and rename, so a crash never leaves half a file."""
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """``torch.load(path, weights_only=True)`` on CPU; errors name the file."""
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as exc:
        raise CheckpointError(f"{path}: checkpoint not found") from exc
    except Exception as exc:  # torch raises many types for damaged or unsafe files
        raise CheckpointError(f"{path}: cannot load checkpoint (weights only): {exc}") from exc
    if not isinstance(raw, dict) or raw.get("format") != RUN_FORMAT or "model" not in raw:
        raise CheckpointError(f"{path}: not a forcekit checkpoint (format {RUN_FORMAT})")
    return raw


@dataclass
class LoadedRun:
    """A trained run ready for inference: ``model`` is in eval mode on ``device``."""

    run_dir: Path
    config: RunConfig
    model: nn.Module
    normalisation: Normalisation
    device: torch.device
    checkpoint: Path
    epoch: int

    @property
    def kind(self) -> ModelKind:
        """S, V, V+S or RNN."""
        return self.config.train.model.kind

    @property
    def name(self) -> str:
        """A row label: the run directory's name."""
        return self.run_dir.name


def default_device() -> torch.device:
    """CUDA when available, else CPU."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def load_run(
    run_dir: Path, *, which: Literal["best", "last"] = "best", device: str | None = None
) -> LoadedRun:
    """Load ``RUN/config.json`` and a checkpoint (``best`` by default) into an eval-mode model."""
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    paths = RunPaths(run_dir)
    ckpt_path = paths.best if which == "best" else paths.last
    ckpt = load_checkpoint(ckpt_path)
    model = build_model(config.train.model)
    try:
        model.load_state_dict(ckpt["model"])
    except (RuntimeError, TypeError) as exc:
        raise CheckpointError(f"{ckpt_path}: weights do not fit the run's model: {exc}") from exc
    dev = torch.device(device) if device else default_device()
    model.to(dev).eval()
    return LoadedRun(
        run_dir=run_dir,
        config=config,
        model=model,
        normalisation=Normalisation.from_dict(config.normalisation),
        device=dev,
        checkpoint=ckpt_path,
        epoch=int(ckpt.get("epoch", 0)),
    )


@dataclass(frozen=True)
class Predictions:
    """A run's estimates on one split, one row per dataset row, in split (shard) order."""

    force_n: NDArray[np.float32]
    """Estimated force (n, 3), N, sensor frame (de-normalised)."""
    target_n: NDArray[np.float32]
    """The sensor's force (n, 3), N, as stored in the shards."""
    clip: NDArray[np.str_]
    condition: NDArray[np.str_]
    frame_index: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.clip)


def make_dataset(
    cfg: ModelConfig,
    root: Path,
    split: Split | str,
    *,
    ablate: Ablation | None,
    normalisation: Normalisation | None,
) -> FrameDataset | SequenceDataset:
    """The dataset a model of ``cfg`` reads: sequences for the RNN, frames otherwise."""
    if cfg.kind is ModelKind.RNN:
        return SequenceDataset(
            root,
            split,
            image_size=cfg.image_size,
            ablate=ablate,
            normalisation=normalisation,
            seq_len=cfg.seq_len,
        )
    return FrameDataset(
        root,
        split,
        image_size=cfg.image_size,
        ablate=ablate,
        normalisation=normalisation,
        load_images=cfg.kind.uses_images,
    )


def predict(
    run: LoadedRun,
    dataset_root: Path,
    split: Split | str,
    batch_size: int = 64,
    workers: int = 0,
) -> Predictions:
    """Run ``run``'s model over every row of ``split`` of the dataset at ``dataset_root``, with
    the run's own normalisation and ablation."""
    train = run.config.train
    ds = make_dataset(
        train.model, Path(dataset_root), split, ablate=train.ablate, normalisation=run.normalisation
    )
    sampler = (
        ClipSampler(ds.by_clip, shuffle=False, seed=0) if isinstance(ds, SequenceDataset) else None
    )
    loader = DataLoader(
        ds,
        batch_size=batch_size,
        shuffle=False,
        sampler=sampler,
        num_workers=workers,
        worker_init_fn=loader_worker_init,
        collate_fn=collate_samples,
        pin_memory=run.device.type == "cuda",
    )
    out = np.zeros((len(ds), 3), np.float32)
    use_amp = run.device.type == "cuda" and train.amp
    run.model.eval()
    with torch.inference_mode():
        for batch in loader:
            image = prepare_images(batch["image"], run.device)
            state = batch["state"].to(run.device, non_blocking=True)
            with torch.autocast(run.device.type, enabled=use_amp):
                z = run.model(image, state)
            out[batch["row"].numpy()] = z.float().cpu().numpy()
    rows = ds.rows
    return Predictions(
        force_n=run.normalisation.force_n(out),
        target_n=rows.force_n.copy(),
        clip=np.asarray(rows.clip, dtype=np.str_),
        condition=np.asarray(rows.condition, dtype=np.str_),
        frame_index=rows.frame_index.copy(),
    )
