"""The demo's modes (quick, default, full): every size and training budget a mode changes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from cli.demo.errors import DemoError

Mode = Literal["quick", "default", "full"]

#: The models trained, in the order of the study's Table I.
MODELS: tuple[str, ...] = ("s", "v", "vs", "rnn")
MODEL_TITLES: dict[str, str] = {"s": "S", "v": "V", "vs": "V+S", "rnn": "RNN"}


@dataclass(frozen=True)
class TrainBudget:
    """One model's training budget; ``None`` leaves ``acq train``'s own default."""

    max_steps: int | None
    epochs: int | None
    batch_size: int | None


#: The study's training: 100 epochs, every model, at ``acq train``'s default batch.
STUDY_BUDGET = TrainBudget(max_steps=None, epochs=100, batch_size=None)


@dataclass(frozen=True)
class DemoParams:
    """Everything a mode changes. Sizes are ``WIDTHxHEIGHT`` strings as the commands take them."""

    mode: Mode
    budget_s: float
    """Wall-clock target of the whole demo, s."""
    record_s: float
    """Length of the live recording, s of real time."""
    record_size: str
    clip_s: float
    """Length of each simulated clip, s; test clips lose the paper preset's trims from it."""
    sim_size: str
    curate_px: int
    """Side of the curated square images, px."""
    image_px: int
    """Network input side, px."""
    backbone: str
    backbone_width: int
    seq_len: int
    """RNN sequence length, steps."""
    s: TrainBudget
    image: TrainBudget
    """V's and V+S's: one budget, so that Table I compares the two at equal training."""
    rnn: TrainBudget
    s_seeds: int
    """S runs with seeds 0, 1, … (the first is Table I's S): their range is the run-to-run
    spread the findings are judged against; 1 measures no spread."""
    loop_iterations: int
    """Timed iterations per model of the loop-rate benchmark (same backbone and input size)."""
    loader_workers: int
    """DataLoader worker processes of ``acq train``."""
    torch_threads: int | None
    """``OMP_NUM_THREADS`` of the torch steps (train, score, bench); ``None`` leaves torch's."""

    def budget(self, model: str) -> TrainBudget:
        """The training budget of model ``s``, ``v``, ``vs`` or ``rnn``."""
        budgets = {"s": self.s, "v": self.image, "vs": self.image, "rnn": self.rnn}
        if model not in budgets:
            raise DemoError(f"unknown model {model!r}: expected one of {', '.join(MODELS)}")
        return budgets[model]


# Why these numbers (measured on a 2-core machine while other work kept its load at 5-9, so a
# step's time varied up to 4x between runs):
# - Simulating costs about 0.3 CPU-s per simulated second of a clip for the 1 kHz / 200 Hz
#   streams alone, whatever the image size, so clip length is the simulate step's main knob.
#   Every mode simulates all the clips of the paper preset, each longer than the test trims.
# - Each `acq train` costs 10-40 s before its first step (imports, reading the split) and
#   validates on every val row per epoch (the RNN: rows x seq_len images, its slowest part), and
#   `acq score` runs every test row through every model: so the image networks get 10-900 steps
#   in 1-6 epochs and the RNN a short sequence; S is cheap (an epoch in about 1 s) and gets
#   hundreds of steps. At the default sizes S reaches its best validation epoch within its
#   first few epochs (66 steps each; the learning rate is constant, so a shorter budget keeps the
#   same best epoch) and the image networks within 900 steps, and more data (longer clips)
#   helps more than more steps.
# - S is trained 2 + s_seeds - 1 more times for the findings (the two ablations, the extra
#   seeds): each S run costs about 12 s of start-up plus 40 ms per step on a quiet machine, so
#   the default's 600 steps (about 9 epochs; it was 1500) keep its five S runs near 3 min, where
#   one run of 1500 steps took 72 s.
# - torch_threads=1: two torch threads make small-batch work several times slower than one
#   whenever another process holds a core (same minute, load 2-5: `acq score` of the quick demo
#   24.5 s vs 4.6 s; `acq bench loop-rate` 456 ms vs 2.3 ms per V+S iteration), so the CPU modes
#   pin the torch steps to one thread; the command lines show it, so a rerun by hand times the
#   same.
MODES: dict[Mode, DemoParams] = {
    # <= 3 min: 6 s clips at 160x90, 48 px images, ResNet-18 at 1/4 width, a few steps. 6 s is
    # the shortest clip in which the simulated operator reliably fits a palpation (4 s clips
    # hold no contact at all).
    "quick": DemoParams(
        mode="quick",
        budget_s=180.0,
        record_s=2.0,
        record_size="160x90",
        clip_s=6.0,
        sim_size="160x90",
        curate_px=48,
        image_px=48,
        backbone="resnet18",
        backbone_width=16,
        seq_len=2,
        s=TrainBudget(max_steps=30, epochs=1, batch_size=64),
        image=TrainBudget(max_steps=10, epochs=1, batch_size=16),
        rnn=TrainBudget(max_steps=5, epochs=1, batch_size=4),
        s_seeds=2,
        loop_iterations=50,
        loader_workers=0,
        torch_threads=1,
    ),
    # <= 15 min: 20 s clips at 320x180, 64 px images, ResNet-18 at 1/2 width.
    "default": DemoParams(
        mode="default",
        budget_s=900.0,
        record_s=5.0,
        record_size="320x180",
        clip_s=20.0,
        sim_size="320x180",
        curate_px=64,
        image_px=64,
        backbone="resnet18",
        backbone_width=32,
        seq_len=3,
        s=TrainBudget(max_steps=600, epochs=80, batch_size=128),
        image=TrainBudget(max_steps=900, epochs=6, batch_size=32),
        rnn=TrainBudget(max_steps=40, epochs=1, batch_size=4),
        s_seeds=3,
        loop_iterations=200,
        loader_workers=0,
        torch_threads=1,
    ),
    # The study's sizes, for a GPU (--device cuda): hours, not minutes.
    "full": DemoParams(
        mode="full",
        budget_s=12 * 3600.0,
        record_s=120.0,
        record_size="960x540",
        clip_s=120.0,
        sim_size="960x540",
        curate_px=224,
        image_px=224,
        backbone="resnet50",
        backbone_width=64,
        seq_len=60,
        s=STUDY_BUDGET,
        image=STUDY_BUDGET,
        rnn=STUDY_BUDGET,
        s_seeds=3,
        loop_iterations=1000,
        loader_workers=4,
        torch_threads=None,
    ),
}


def params_for(quick: bool, full: bool, device: str) -> DemoParams:
    """The mode's parameters; ``--full`` needs CUDA, and excludes ``--quick``."""
    if device not in ("cpu", "cuda"):
        raise DemoError(f"--device {device!r}: expected cpu or cuda")
    if quick and full:
        raise DemoError("--quick and --full exclude each other")
    if full and device != "cuda":
        raise DemoError("--full runs the study's sizes (hours even on a GPU): use --device cuda")
    return MODES["full" if full else "quick" if quick else "default"]
