"""The demo's plan: the chain of ``acq`` commands each mode runs."""

from __future__ import annotations

from cli import demo
from cli.demo import MODES


def test_plan_is_the_documented_chain() -> None:
    steps = demo.plan_steps(MODES["default"], "cpu", 2)
    assert [s.name for s in steps] == [
        "record", "simulate", "manifest", "curate", "verify",
        "train-s", "train-v", "train-vs", "train-rnn", "score", "looprate",
    ]  # fmt: skip
    by_name = {s.name: s for s in steps}
    assert by_name["simulate"].command.startswith("acq simulate --preset paper --clip-seconds 20 ")
    assert "--workers 2" in by_name["curate"].command
    assert by_name["score"].command == (
        "OMP_NUM_THREADS=1 acq score --dataset dataset runs/s runs/v runs/vs runs/rnn --physics"
        " --device cpu --out score"
    )
    assert by_name["score"].env == (("OMP_NUM_THREADS", "1"),)
    assert by_name["simulate"].env == ()
    assert "--backbone resnet18" in by_name["train-vs"].command
    assert "--backbone" not in by_name["train-s"].command
    assert "--seq-len 3" in by_name["train-rnn"].command
    # Every step that reads another's outputs names it, and only steps before it.
    seen: set[str] = set()
    for s in steps:
        assert set(s.needs) <= seen, s.name
        seen.add(s.name)


def test_full_mode_uses_the_study_sizes() -> None:
    steps = {s.name: s for s in demo.plan_steps(demo.params_for(False, True, "cuda"), "cuda", 16)}
    assert "--clip-seconds 120 --size 960x540" in steps["simulate"].command
    assert "--backbone resnet50 --image-size 224" in steps["train-v"].command
    assert "--epochs 100" in steps["train-rnn"].command
    assert "--max-steps" not in steps["train-rnn"].command
    assert "--device cuda" in steps["score"].command
    assert "OMP_NUM_THREADS" not in steps["score"].command
