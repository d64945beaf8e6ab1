"""``acq train`` parses, trains a tiny run, and maps errors to exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from typer.testing import CliRunner

from cli.app import app

TINY = ["--backbone", "resnet18", "--backbone-width", "8", "--image-size", "32", "--workers", "0"]


def test_train_writes_a_run(tiny_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["train", "-d", str(tiny_dataset), "-m", "v", "-o", str(out), "--max-steps", "6"]
    result = CliRunner().invoke(app, [*args, "--device", "cpu", "-q", "--seed", "2", *TINY])
    assert result.exit_code == 0, result.output
    assert "6 steps" in result.output
    cfg = json.loads((out / "config.json").read_text())
    train = cfg["train"]
    assert train["lr"] == 1e-4 and train["batch_size"] == 32 and train["epochs"] == 30
    assert train["model"]["backbone"] == "resnet18" and train["seed"] == 2
    assert (out / "checkpoints" / "best.pt").is_file()
    again = CliRunner().invoke(app, [*args, "--device", "cpu", "-q", *TINY])
    assert again.exit_code == 5
    assert "not empty" in again.output


def test_train_rejects_bad_options(tiny_dataset: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    base = ["train", "-d", str(tiny_dataset), "-o", str(tmp_path / "r")]
    assert runner.invoke(app, [*base, "-m", "cnn"]).exit_code == 2
    assert runner.invoke(app, [*base, "-m", "s", "--ablate", "vision"]).exit_code == 2
    missing = runner.invoke(app, ["train", "-d", str(tmp_path / "nope"), "-m", "s", "-o", "x"])
    assert missing.exit_code == 5
    assert "info.json" in missing.output


def test_pretrained_weights_load_and_the_stem_stays_frozen(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    from estimators.backbone import resnet18

    src = resnet18(width=8)
    with torch.no_grad():
        for p in src.parameters():
            p.uniform_(-0.1, 0.1)
    weights = tmp_path / "resnet18-local.pth"
    torch.save(src.state_dict(), weights)
    out = tmp_path / "run"
    args = ["train", "-d", str(tiny_dataset), "-m", "vs", "-o", str(out), "--max-steps", "4"]
    result = CliRunner().invoke(
        app, [*args, "--pretrained", str(weights), "--device", "cpu", "-q", *TINY]
    )
    assert result.exit_code == 0, result.output
    ckpt = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    sd = ckpt["model"]
    assert torch.equal(sd["backbone.conv1.weight"], src.conv1.weight)
    assert torch.equal(sd["backbone.bn1.running_mean"], src.bn1.running_mean)
    assert not torch.equal(sd["backbone.layer1.0.conv1.weight"], src.layer1[0].conv1.weight)
    assert ckpt["model_config"]["freeze_stem"] is True
