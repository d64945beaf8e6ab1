"""The demo's modes: the options that choose one, and the combinations refused."""

from __future__ import annotations

import pytest

from cli import demo
from cli.demo import DemoError


@pytest.mark.parametrize(
    ("quick", "full", "device", "message"),
    [
        (True, True, "cuda", "exclude"),
        (False, True, "cpu", "--device cuda"),
        (False, False, "tpu", "cpu or cuda"),
    ],
)
def test_bad_mode_combinations(quick: bool, full: bool, device: str, message: str) -> None:
    with pytest.raises(DemoError, match=message):
        demo.params_for(quick, full, device)
