"""The demo's errors: one root, and the failure of one step."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cli.demo.plan import Step


class DemoError(RuntimeError):
    """Root of the demo's errors (bad options, an unusable demo folder, a failed step)."""


class StepFailedError(DemoError):
    """A step's command exited non-zero; the demo stopped there."""

    def __init__(self, step: Step, returncode: int, log: Path, tail: str) -> None:
        self.step = step
        self.returncode = returncode
        self.log = log
        self.tail = tail
        super().__init__(
            f"step {step.name!r} failed (exit {returncode}): {step.command}\n"
            f"last lines of {log}:\n{tail}"
        )
