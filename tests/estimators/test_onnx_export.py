"""``export_onnx``: one file per run, dynamic batch, normalisation in the graph, matching torch
on real rows, served by a plain ``onnxruntime.InferenceSession`` at batch 1 and 32."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from estimators.models import ModelConfig, ModelKind
from estimators.onnx_export import (
    META_PREFIX,
    OnnxExportError,
    check_rows,
    export_onnx,
    exported_normalisation,
)
from estimators.runs import TrainConfig, load_run
from estimators.train import train
from schemas.manifest import Split


def _train(root: Path, out: Path, kind: str, ablate: str | None = None) -> Path:
    model = ModelConfig(
        kind=ModelKind(kind),
        backbone="resnet18",
        backbone_width=8,
        image_size=32,
        s_hidden=(32, 16),
        vs_hidden=(16,),
        seq_len=4,
        rnn_encoding=8,
        rnn_hidden=8,
    )
    cfg = TrainConfig(
        dataset=str(root),
        out=str(out),
        model=model,
        epochs=1,
        max_steps=3,
        batch_size=16,
        lr=1e-3,
        seed=2,
        ablate=ablate,
    )
    train(cfg, show_progress=False)
    return out


@pytest.fixture(scope="module")
def vs_run(tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _train(tiny_dataset, tmp_path_factory.mktemp("runs") / "vs", "vs")


def test_vs_export_serves_batch_1_and_32_and_matches_torch(
    vs_run: Path, tiny_dataset: Path, tmp_path: Path
) -> None:
    out = tmp_path / "vs.onnx"
    result = export_onnx(vs_run, out, split=Split.VAL)
    assert out.is_file() and result.size_bytes == out.stat().st_size
    assert result.max_abs_diff_n < 1e-3
    assert result.rows_checked == 64
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    ins = {i.name: i for i in session.get_inputs()}
    assert set(ins) == {"image", "state"}
    assert ins["image"].type == "tensor(uint8)" and ins["image"].shape[1:] == [32, 32, 3]
    assert isinstance(ins["state"].shape[0], str)  # the dynamic batch axis
    # Fresh rows of another split, with the run's torch pipeline as the reference.
    rows = check_rows(load_run(vs_run, device="cpu"), tiny_dataset, Split.TRAIN, n_rows=40)
    for batch in (1, 32):
        feed = {k: v[:batch] for k, v in rows.inputs.items()}
        (got,) = session.run(["force_n"], feed)
        assert got.shape == (batch, 3)
        np.testing.assert_allclose(got, rows.torch_force_n[:batch], atol=1e-3, rtol=0)
    props = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert props[META_PREFIX + "model_kind"] == "vs"
    assert json.loads(props[META_PREFIX + "check"])["max_abs_diff_n"] == result.max_abs_diff_n
    norm = exported_normalisation(out)
    assert norm.state_mean.shape == (54,)


@pytest.mark.parametrize(("kind", "ablate"), [("s", "force"), ("v", None), ("rnn", None)])
def test_every_kind_exports_and_matches(
    tiny_dataset: Path, tmp_path: Path, kind: str, ablate: str | None
) -> None:
    run = _train(tiny_dataset, tmp_path / kind, kind, ablate)
    result = export_onnx(run, tmp_path / f"{kind}.onnx", n_rows=32)
    assert result.max_abs_diff_n < 1e-3, result
    session = ort.InferenceSession(str(result.path), providers=["CPUExecutionProvider"])
    rows = check_rows(load_run(run, device="cpu"), tiny_dataset, result.split, n_rows=32)
    (got,) = session.run(["force_n"], {k: v[:1] for k, v in rows.inputs.items()})
    np.testing.assert_allclose(got, rows.torch_force_n[:1], atol=1e-3, rtol=0)


def test_an_existing_file_is_kept_and_a_missing_dataset_named(vs_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "vs.onnx"
    out.write_bytes(b"keep")
    with pytest.raises(OnnxExportError, match="already exists"):
        export_onnx(vs_run, out)
    assert out.read_bytes() == b"keep"
    with pytest.raises(OnnxExportError, match="no-dataset"):
        export_onnx(vs_run, tmp_path / "x.onnx", dataset_root=tmp_path / "no-dataset")
    assert not (tmp_path / "x.onnx").exists()


def test_acq_export_onnx_writes_the_file_and_reports_the_difference(
    vs_run: Path, tmp_path: Path
) -> None:
    from typer.testing import CliRunner

    from cli.app import app

    runner = CliRunner()
    listed = runner.invoke(app, ["export", "--help"], env={"COLUMNS": "200"})
    assert listed.exit_code == 0 and "onnx" in listed.output
    helped = runner.invoke(app, ["export", "onnx", "--help"], env={"COLUMNS": "200"})
    assert "Example" in helped.output
    out = tmp_path / "vs.onnx"
    result = runner.invoke(app, ["export", "onnx", str(vs_run), "--out", str(out), "--rows", "8"])
    assert result.exit_code == 0, result.output
    assert "max |torch - onnx|" in result.output and "over 8 rows of test_seen" in result.output
    assert out.is_file()
    again = runner.invoke(app, ["export", "onnx", str(vs_run), "--out", str(out)])
    assert again.exit_code == 5 and "already exists" in again.output
    bad = runner.invoke(app, ["export", "onnx", str(vs_run), "-o", str(out), "--split", "nope"])
    assert bad.exit_code == 2
