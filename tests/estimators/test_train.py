"""Training lowers validation loss, keeps its best epoch, records its run, and loads back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from estimators.errors import RunDirError
from estimators.models import ModelConfig, ModelKind, build_model
from estimators.runs import (
    RunPaths,
    TrainConfig,
    load_run,
    make_dataset,
    predict,
)
from estimators.train import train
from estimators.train_setup import make_loader
from schemas.files import sha256_file


def _config(root: Path, out: Path, kind: str, **over: object) -> TrainConfig:
    model = ModelConfig(
        kind=ModelKind(kind),
        backbone="resnet18",
        backbone_width=8,
        image_size=32,
        s_hidden=(64, 64, 32),
        seq_len=6,
        rnn_encoding=8,
        rnn_hidden=16,
    )
    fields: dict[str, object] = {
        "dataset": str(root),
        "out": str(out),
        "model": model,
        "epochs": 4,
        "batch_size": 16,
        "lr": 1e-3,
        "seed": 1,
    }
    fields.update(over)
    return TrainConfig.model_validate(fields)


@pytest.mark.parametrize(("kind", "steps"), [("s", 300), ("vs", 120)])
def test_a_few_hundred_steps_lower_validation_loss(
    tiny_dataset: Path, tmp_path: Path, kind: str, steps: int
) -> None:
    cfg = _config(tiny_dataset, tmp_path / kind, kind, epochs=100, max_steps=steps)
    result = train(cfg, show_progress=False)
    assert result.steps == steps
    assert result.best_val_loss < 0.6 * result.first_val_loss
    rows = [json.loads(line) for line in RunPaths(tmp_path / kind).metrics.read_text().splitlines()]
    assert len(rows) == result.epochs_run
    assert rows[-1]["step"] == steps
    best = min(rows, key=lambda r: r["val_loss"])
    assert best["epoch"] == result.best_epoch and best["best"]
    assert len(best["val_rmse_n"]) == 3


def test_checkpoint_round_trips_with_weights_only(tiny_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "v"
    train(_config(tiny_dataset, out, "v", epochs=2), show_progress=False)
    paths = RunPaths(out)
    ckpt = torch.load(paths.best, map_location="cpu", weights_only=True)
    assert set(ckpt) >= {"model", "optimizer", "epoch", "model_config", "normalisation"}
    model = build_model(ModelConfig.model_validate(ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    model.eval()
    run = load_run(out, device="cpu")
    assert not run.model.training
    x, s = torch.randn(3, 3, 32, 32), torch.randn(3, 54)
    with torch.no_grad():
        assert torch.equal(model(x, s), run.model(x, s))
    torch.load(paths.last, map_location="cpu", weights_only=True)


def test_run_config_records_the_dataset_hashes(tiny_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "s"
    train(_config(tiny_dataset, out, "s", epochs=1, ablate="force"), show_progress=False)
    cfg = json.loads(RunPaths(out).config.read_text())
    assert cfg["dataset"]["info_sha256"] == sha256_file(tiny_dataset / "info.json")
    info = json.loads((tiny_dataset / "info.json").read_text())
    assert cfg["dataset"]["shard_sha256"] == {s["path"]: s["sha256"] for s in info["shards"]}
    assert cfg["train"]["ablate"] == "force" and cfg["train"]["model"]["kind"] == "s"
    assert len(cfg["normalisation"]["state_mean"]) == 54


@pytest.mark.parametrize("kind", ["s", "rnn"])
def test_predict_gives_one_denormalised_row_per_dataset_row(
    tiny_dataset: Path, tmp_path: Path, kind: str
) -> None:
    out = tmp_path / kind
    train(_config(tiny_dataset, out, kind, epochs=1), show_progress=False)
    run = load_run(out, device="cpu")
    pred = predict(run, tiny_dataset, "test_seen", batch_size=20)
    assert pred.force_n.shape == pred.target_n.shape == (64, 3)
    assert set(pred.clip) == {"C_M1_T1_02"} and set(pred.condition) == {"C"}
    np.testing.assert_array_equal(np.sort(pred.frame_index), np.arange(64))
    # De-normalised: on the sensor's scale (fz pressing, up to about -2 N), not z-scores.
    assert np.all(np.isfinite(pred.force_n))
    assert abs(float(np.mean(pred.force_n[:, 2]))) > 0.2


def test_run_dir_is_refused_unless_resume_or_force(tiny_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    train(_config(tiny_dataset, out, "s", epochs=1), show_progress=False)
    with pytest.raises(RunDirError, match="not empty"):
        train(_config(tiny_dataset, out, "s", epochs=1), show_progress=False)
    resumed = train(_config(tiny_dataset, out, "s", epochs=3), resume=True, show_progress=False)
    assert resumed.epochs_run == 2
    rows = RunPaths(out).metrics.read_text().splitlines()
    assert [json.loads(r)["epoch"] for r in rows] == [0, 1, 2]
    with pytest.raises(RunDirError, match="changed option"):
        train(_config(tiny_dataset, out, "s", epochs=4, lr=0.5), resume=True, show_progress=False)
    fresh = train(_config(tiny_dataset, out, "s", epochs=1), force=True, show_progress=False)
    assert fresh.epochs_run == 1 and len(RunPaths(out).metrics.read_text().splitlines()) == 1
    other = tmp_path / "notarun"
    other.mkdir()
    (other / "thesis.tex").write_text("keep me")
    with pytest.raises(RunDirError, match=r"thesis\.tex"):
        train(_config(tiny_dataset, other, "s", epochs=1), force=True, show_progress=False)
    assert (other / "thesis.tex").exists()


@pytest.mark.parametrize("kind", ["s", "vs", "rnn"])
def test_training_batches_mix_the_clips_of_the_split(
    tiny_dataset: Path, tmp_path: Path, kind: str
) -> None:
    # Batches of one clip train BatchNorm on that clip's statistics alone.
    cfg = _config(tiny_dataset, tmp_path / kind, kind, batch_size=32)
    ds = make_dataset(cfg.model, tiny_dataset, "train", ablate=None, normalisation=None)
    loader, _ = make_loader(ds, cfg, True, torch.device("cpu"))
    clips = {str(c) for c in next(iter(loader))["clip"]}
    assert clips == set(ds.rows.clip)
    assert len(clips) == 3
