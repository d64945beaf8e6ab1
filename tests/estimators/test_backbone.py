"""Package ResNets match torchvision's state-dict layout, load local weights, freeze the stem."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from estimators.backbone import ResNet, load_pretrained, resnet18
from estimators.errors import CheckpointError

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


@pytest.mark.parametrize(("name", "n_params"), [("resnet18", 11_689_512), ("resnet50", 25_557_032)])
def test_state_dict_equals_torchvision_keys_shapes_and_order(name: str, n_params: int) -> None:
    doc = json.loads((FIXTURES / f"{name}_keys.json").read_text(encoding="utf-8"))
    want = [(e["key"], tuple(e["shape"]), e["dtype"]) for e in doc["entries"]]
    net = ResNet(name)
    got = [
        (k, tuple(v.shape), str(v.dtype).removeprefix("torch."))
        for k, v in net.state_dict().items()
    ]
    assert got == want
    assert sum(p.numel() for p in net.parameters()) == n_params


def test_load_pretrained_round_trips_all_but_the_head(tmp_path: Path) -> None:
    src = resnet18(width=8)
    with torch.no_grad():
        for p in src.parameters():
            p.normal_()
    path = tmp_path / "weights.pth"
    torch.save(src.state_dict(), path)
    dst = resnet18(num_classes=3, width=8)
    skipped = load_pretrained(dst, path)
    assert skipped == ["fc.weight", "fc.bias"]
    for k, v in dst.state_dict().items():
        if not k.startswith("fc."):
            assert torch.equal(v, src.state_dict()[k]), k


def test_load_pretrained_refuses_wrong_shapes_and_missing_keys(tmp_path: Path) -> None:
    path = tmp_path / "wide.pth"
    torch.save(resnet18(width=16).state_dict(), path)
    with pytest.raises(CheckpointError, match=r"wide\.pth: conv1\.weight has shape"):
        load_pretrained(resnet18(width=8), path)
    sd = resnet18(width=8).state_dict()
    del sd["layer2.0.downsample.1.running_var"]
    torch.save(sd, path)
    with pytest.raises(CheckpointError, match="missing"):
        load_pretrained(resnet18(width=8), path)
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"wide\.pth"):
        load_pretrained(resnet18(width=8), path)


def test_frozen_stem_gets_no_gradient_and_keeps_its_statistics() -> None:
    net = resnet18(num_classes=3, width=8)
    net.freeze_stem()
    net.train()
    assert not net.bn1.training and net.layer1[0].bn1.training
    before = net.bn1.running_mean.clone(), net.conv1.weight.clone()
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=0.1)
    net(torch.randn(4, 3, 32, 32)).sum().backward()
    opt.step()
    assert net.conv1.weight.grad is None
    assert torch.equal(net.bn1.running_mean, before[0])
    assert torch.equal(net.conv1.weight, before[1])
    assert not torch.equal(net.layer1[0].bn1.running_mean, torch.zeros(8))
