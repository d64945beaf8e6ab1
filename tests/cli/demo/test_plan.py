"""The demo's plan: the chain of ``acq`` commands each mode runs."""

from __future__ import annotations

from cli import demo
from cli.demo import MODES


def test_plan_is_the_documented_chain() -> None:
    steps = demo.plan_steps(MODES["default"], "cpu", 2)
    assert [s.name for s in steps] == [
        "record", "simulate", "manifest", "curate", "verify", "dataset-report",
        "train-s", "train-v", "train-vs", "train-rnn",
        "train-s-nokin", "train-s-noforce", "train-s-seed1", "train-s-seed2",
        "score", "looprate",
    ]  # fmt: skip
    by_name = {s.name: s for s in steps}
    assert by_name["dataset-report"].command == (
        "acq report dataset --sessions sessions --out dataset-report.html"
    )
    assert by_name["dataset-report"].needs == ("curate",)
    assert by_name["simulate"].command.startswith("acq simulate --preset paper --clip-seconds 20 ")
    assert "--workers 2" in by_name["curate"].command
    assert by_name["score"].command == (
        "OMP_NUM_THREADS=1 acq score --dataset dataset runs/s runs/v runs/vs runs/rnn"
        " runs/s-nokin runs/s-noforce runs/s-seed1 runs/s-seed2 --physics --device cpu --out score"
    )
    # The score step reruns when any run it reads was trained again.
    assert {n for n in by_name["score"].needs if n.startswith("train-")} == {
        n for n in by_name if n.startswith("train-")
    }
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


def test_ablation_and_seed_runs_differ_from_s_in_one_option_each() -> None:
    """S's extra runs are the study's ablation and other seeds with S's own budget."""
    for mode, seeds in (("quick", 2), ("default", 3)):
        by_name = {s.name: s for s in demo.plan_steps(MODES[mode], "cpu", 2)}
        s_args = by_name["train-s"].args
        extra = {n: by_name[n].args for n in by_name if n.startswith("train-s-")}
        assert sorted(extra) == sorted(
            ["train-s-nokin", "train-s-noforce", *(f"train-s-seed{k}" for k in range(1, seeds))]
        )
        for name, args in extra.items():
            run = name.removeprefix("train-")
            base = [a if a != "runs/s" else f"runs/{run}" for a in s_args]
            added = {
                "s-nokin": ["--ablate", "kinematic"],
                "s-noforce": ["--ablate", "force"],
            }.get(run, ["--seed", run.removeprefix("s-seed")])
            assert list(args) == base[:7] + added + base[7:], name
            assert args[args.index("--out") + 1] == f"runs/{run}"


def test_train_runs_titles_are_the_score_rows() -> None:
    runs = demo.train_runs(MODES["default"])
    assert [r.title for r in runs] == [
        "S", "V", "V+S", "RNN", "S (no kinematics)", "S (no force)", "S (seed 1)", "S (seed 2)",
    ]  # fmt: skip
    assert [r.seed for r in runs if r.title.startswith("S (seed")] == [1, 2]


def test_v_and_v_plus_s_train_alike_but_for_the_model() -> None:
    """Table I compares V with V+S: both get the same budget, backbone and image size."""
    for mode in ("quick", "default"):
        by_name = {s.name: s for s in demo.plan_steps(MODES[mode], "cpu", 2)}
        v, vs = list(by_name["train-v"].args), list(by_name["train-vs"].args)
        assert [a for a in v if a not in ("v", "runs/v")] == [
            a for a in vs if a not in ("vs", "runs/vs")
        ], mode
        assert "--max-steps" in v and "--batch-size" in v
