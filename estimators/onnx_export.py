"""Exporting a trained run to one ONNX file that a plain ``onnxruntime.InferenceSession`` serves.

The graph takes what a robot-side program has at hand and returns force in newtons, so it needs
nothing of forcekit to run:

- ``state`` (N, 54) float32: the raw state row in contract 2's order, SI units. The graph
  z-scores it with the run's training statistics and zeroes the ablated features, as training
  did.
- ``image`` (N, S, S, 3) uint8: the curated frame, RGB, resized to the network's input side S
  (``forcekit.image_size`` in the metadata). The graph scales it to [0, 1], moves channels
  first and applies the ImageNet normalisation. V and V+S only.
- For the RNN: ``space_time`` (N, T, 3, S, S) float32, T = the run's sequence length, the
  space-time images exactly as ``estimators.data.SequenceDataset`` builds them (grey frames
  t-20, t-10, t minus the clip's mean grey image, / 255: that mean depends on the clip, so it
  cannot live in the graph), and ``state`` (N, T, 54) raw.
- Output ``force_n`` (N, 3): the estimated sensor force, N, sensor frame (de-normalised).

The batch axis N is dynamic. The metadata (``metadata_props``) carries the model config, the
normalisation, the ablation, the inputs' description and the check against torch.

Exporter: the TorchScript-based ``torch.onnx.export(..., dynamo=False)``, the same one the
loop-rate benchmark uses. The default (dynamo) exporter needs ``onnxscript``, which the project
does not otherwise depend on; torch is pinned exactly, so the legacy path stays available, and
every op of these networks (convolutions, batch norm, LSTM) has a long-standing translation.

The check: the run's own torch pipeline (``estimators.data`` pre-processing, the model,
de-normalisation) and the ONNX graph on the same real rows of a dataset split; the largest
absolute difference in newtons is reported and stored in the file.
"""

from __future__ import annotations

import io
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

from estimators.data import (
    FrameDataset,
    Normalisation,
    SequenceDataset,
    _resize,
    decode_png,
)
from estimators.errors import EstimatorError
from estimators.imageinput import IMAGENET_MEAN, IMAGENET_STD, prepare_images
from estimators.models import ModelKind
from estimators.runs import LoadedRun, load_run, make_dataset
from schemas.features import ABLATION_INDICES, N_STATE, Ablation
from schemas.files import write_bytes_atomic
from schemas.manifest import Split

#: ONNX opset of the exported graph (onnxruntime >= 1.14 runs it).
OPSET = 17
#: Rows of the dataset the export is checked on, spread evenly over the split.
CHECK_ROWS = 64
#: Largest accepted |torch - onnx| in newtons before the export is refused.
DEFAULT_TOLERANCE_N = 1e-3
#: Metadata key prefix in the ONNX file.
META_PREFIX = "forcekit."


class OnnxExportError(EstimatorError):
    """A run cannot be exported, or its export does not match torch."""


class _Exported(nn.Module):
    """The run's model wrapped with its pre-processing and de-normalisation."""

    state_mean: Tensor
    state_inv_std: Tensor
    state_keep: Tensor
    force_mean: Tensor
    force_std: Tensor
    image_mean: Tensor
    image_inv_std: Tensor

    def __init__(self, run: LoadedRun) -> None:
        super().__init__()
        self.model = run.model.cpu().eval()
        self.kind = run.kind
        norm = run.normalisation
        keep = np.ones(N_STATE, np.float32)
        if run.config.train.ablate is not None:
            keep[list(ABLATION_INDICES[Ablation(run.config.train.ablate)])] = 0.0
        self.register_buffer("state_mean", torch.from_numpy(norm.state_mean.copy()))
        self.register_buffer("state_inv_std", torch.from_numpy(1.0 / norm.state_std))
        self.register_buffer("state_keep", torch.from_numpy(keep))
        self.register_buffer("force_mean", torch.from_numpy(norm.force_mean.copy()))
        self.register_buffer("force_std", torch.from_numpy(norm.force_std.copy()))
        mean = torch.from_numpy(IMAGENET_MEAN.astype(np.float32)).view(1, 3, 1, 1)
        std = torch.from_numpy(IMAGENET_STD.astype(np.float32)).view(1, 3, 1, 1)
        self.register_buffer("image_mean", mean)
        self.register_buffer("image_inv_std", 1.0 / std)

    def _state(self, state: Tensor) -> Tensor:
        return (state - self.state_mean) * self.state_inv_std * self.state_keep

    def _image(self, image: Tensor) -> Tensor:
        x = image.permute(0, 3, 1, 2).to(torch.float32) / 255.0
        return (x - self.image_mean) * self.image_inv_std

    def _force(self, z: Tensor) -> Tensor:
        return z * self.force_std + self.force_mean

    def forward(self, *inputs: Tensor) -> Tensor:
        if self.kind is ModelKind.S:
            (state,) = inputs
            z = self.model(torch.empty(0), self._state(state))
        elif self.kind is ModelKind.V:
            (image,) = inputs
            x = self._image(image)
            z = self.model(x, torch.empty(0))
        elif self.kind is ModelKind.VS:
            image, state = inputs
            z = self.model(self._image(image), self._state(state))
        else:
            space_time, state = inputs
            z = self.model(space_time, self._state(state))
        return self._force(z)


def input_names(kind: ModelKind) -> list[str]:
    """The graph's input names for a model kind, in order."""
    return {
        ModelKind.S: ["state"],
        ModelKind.V: ["image"],
        ModelKind.VS: ["image", "state"],
        ModelKind.RNN: ["space_time", "state"],
    }[kind]


@dataclass(frozen=True)
class CheckRows:
    """Real rows for the check: the graph's inputs and the torch pipeline's force (N)."""

    inputs: dict[str, NDArray[Any]]
    torch_force_n: NDArray[np.float32]
    split: Split
    rows: NDArray[np.int64]


def _pick_rows(n: int, want: int) -> NDArray[np.int64]:
    if n <= want:
        return np.arange(n, dtype=np.int64)
    return np.unique(np.linspace(0, n - 1, want).round().astype(np.int64))


def _torch_force(run: LoadedRun, images: Tensor, state_z: Tensor) -> NDArray[np.float32]:
    with torch.inference_mode():
        z = run.model(images.to(run.device), state_z.to(run.device)).float().cpu().numpy()
    return run.normalisation.force_n(z)


def check_rows(
    run: LoadedRun, dataset_root: Path, split: Split | str, n_rows: int = CHECK_ROWS
) -> CheckRows:
    """Up to ``n_rows`` rows of ``split``, evenly spread, as the graph's inputs, and what the
    run's torch pipeline (the pre-processing training used) estimates on them."""
    split = Split(split)
    train = run.config.train
    ds = make_dataset(
        train.model,
        Path(dataset_root),
        split,
        ablate=train.ablate,
        normalisation=run.normalisation,
    )
    rows = _pick_rows(len(ds), n_rows)
    samples = [ds[int(r)] for r in rows]
    images = torch.stack([torch.as_tensor(s["image"]) for s in samples])
    if images.dtype == torch.uint8:  # frames come as uint8 BGR; the run's pipeline normalises
        images = prepare_images(images, torch.device("cpu"))
    state_z = torch.stack([s["state"] for s in samples])
    expected = _torch_force(run, images, state_z)
    inputs: dict[str, NDArray[Any]] = {}
    if isinstance(ds, SequenceDataset):
        inputs["space_time"] = images.numpy().astype(np.float32)
        inputs["state"] = np.stack([ds.rows.state[ds.steps(int(r))] for r in rows])
    else:
        if run.kind.uses_images:
            inputs["image"] = np.stack([_raw_image(ds, int(r)) for r in rows])
        if run.kind is not ModelKind.V:
            inputs["state"] = ds.rows.state[rows].astype(np.float32)
    return CheckRows(inputs, expected, split, rows)


def _raw_image(ds: FrameDataset, row: int) -> NDArray[np.uint8]:
    """The frame as the graph takes it: RGB uint8 (S, S, 3) at the network's input side."""
    return _resize(decode_png(ds.encoded_image(row), f"row {row}"), ds.image_size)


def _export_bytes(module: _Exported, examples: dict[str, NDArray[Any]]) -> bytes:
    names = list(examples)
    args = tuple(torch.from_numpy(np.ascontiguousarray(examples[n])) for n in names)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notices
        torch.onnx.export(
            module,
            args,
            buf,  # type: ignore[arg-type]  # the TorchScript exporter writes to file objects
            dynamo=False,
            input_names=names,
            output_names=["force_n"],
            dynamic_axes={**{n: {0: "batch"} for n in names}, "force_n": {0: "batch"}},
            opset_version=OPSET,
            do_constant_folding=True,
        )
    return buf.getvalue()


def _metadata(run: LoadedRun, inputs: dict[str, NDArray[Any]]) -> dict[str, str]:
    model = run.config.train.model
    described = {
        n: {"shape": ["batch", *a.shape[1:]], "dtype": str(a.dtype)} for n, a in inputs.items()
    }
    return {
        "model_kind": str(run.kind),
        "model_config": model.model_dump_json(),
        "image_size": "" if model.image_size is None else str(model.image_size),
        "ablate": "" if run.config.train.ablate is None else str(run.config.train.ablate),
        "normalisation": json.dumps(run.normalisation.to_dict()),
        "inputs": json.dumps(described),
        "output": "force_n (batch, 3): sensor force, N, sensor frame",
        "run": run.run_dir.name,
        "epoch": str(run.epoch),
        "dataset_info_sha256": run.config.dataset.info_sha256,
    }


def onnx_session(data: bytes | Path) -> Any:
    """A plain CPU ``onnxruntime.InferenceSession`` over an ONNX file or its bytes."""
    import onnxruntime as ort

    src = str(data) if isinstance(data, Path) else data
    return ort.InferenceSession(src, providers=["CPUExecutionProvider"])


def run_onnx(session: Any, inputs: dict[str, NDArray[Any]]) -> NDArray[np.float32]:
    """``force_n`` of an exported graph for a batch of inputs."""
    (out,) = session.run(["force_n"], inputs)
    return np.asarray(out, dtype=np.float32)


@dataclass(frozen=True)
class ExportResult:
    """What ``export_onnx`` wrote and how well it matches torch."""

    path: Path
    kind: ModelKind
    inputs: dict[str, tuple[int | str, ...]]
    split: Split
    rows_checked: int
    max_abs_diff_n: float
    """Largest |torch - onnx| over the checked rows and axes, N."""
    size_bytes: int


def _default_split(root: Path) -> Split:
    from estimators.info import load_info

    info = load_info(root)
    for split in (Split.TEST_SEEN, Split.VAL, Split.TEST_UNSEEN, Split.TRAIN):
        if split in info.splits and info.shards_of(split):
            return split
    raise OnnxExportError(f"{root / 'info.json'}: no split has rows to check the export on")


def export_onnx(
    run_dir: Path,
    out: Path,
    *,
    dataset_root: Path | None = None,
    split: Split | str | None = None,
    n_rows: int = CHECK_ROWS,
    tolerance_n: float = DEFAULT_TOLERANCE_N,
    overwrite: bool = False,
) -> ExportResult:
    """Export the best checkpoint of ``run_dir`` to ``out`` and check it against torch on real
    rows of ``dataset_root`` (default: the dataset the run was trained on), ``split`` (default:
    test_seen, else val, test_unseen, train). Refuses when the difference exceeds
    ``tolerance_n``; nothing is written then. The file appears only when whole."""
    import onnx

    out = Path(out)
    if out.exists() and not overwrite:
        raise OnnxExportError(f"{out}: already exists (pass overwrite to replace it)")
    run = load_run(Path(run_dir), device="cpu")
    root = Path(dataset_root) if dataset_root is not None else Path(run.config.train.dataset)
    if not (root / "info.json").is_file():
        raise OnnxExportError(
            f"{root}: no dataset to check the export on (info.json missing); pass a dataset"
        )
    chosen = Split(split) if split is not None else _default_split(root)
    rows = check_rows(run, root, chosen, n_rows)
    module = _Exported(run).eval()
    data = _export_bytes(module, {k: v[:1] for k, v in rows.inputs.items()})
    got = run_onnx(onnx_session(data), rows.inputs)
    diff = float(np.abs(got - rows.torch_force_n).max())
    if not np.isfinite(diff) or diff > tolerance_n:
        raise OnnxExportError(
            f"{run_dir}: the ONNX graph differs from torch by {diff:.3g} N on {len(rows.rows)} "
            f"rows of {chosen} (tolerance {tolerance_n:g} N); nothing written"
        )
    proto = onnx.load_from_string(data)
    meta = _metadata(run, rows.inputs)
    meta["check"] = json.dumps(
        {"split": str(chosen), "rows": len(rows.rows), "max_abs_diff_n": diff}
    )
    onnx.helper.set_model_props(proto, {META_PREFIX + k: v for k, v in meta.items()})
    proto.doc_string = (
        f"forcekit {run.kind} estimator from run {run.run_dir.name}: inputs "
        + ", ".join(rows.inputs)
        + " (raw; normalisation is in the graph), output force_n (N, sensor frame)"
    )
    onnx.checker.check_model(proto)
    blob = proto.SerializeToString()
    try:
        write_bytes_atomic(out, blob)
    except OSError as exc:
        raise OnnxExportError(f"{out}: cannot write: {exc.strerror or exc}") from exc
    return ExportResult(
        path=out,
        kind=run.kind,
        inputs={n: ("batch", *a.shape[1:]) for n, a in rows.inputs.items()},
        split=chosen,
        rows_checked=len(rows.rows),
        max_abs_diff_n=diff,
        size_bytes=len(blob),
    )


def exported_normalisation(path: Path) -> Normalisation:
    """The normalisation stored in an exported file's metadata."""
    import onnx

    proto = onnx.load(str(path), load_external_data=False)
    props = {p.key: p.value for p in proto.metadata_props}
    try:
        return Normalisation.from_dict(json.loads(props[META_PREFIX + "normalisation"]))
    except (KeyError, ValueError) as exc:
        raise OnnxExportError(f"{path}: no forcekit normalisation in its metadata") from exc
