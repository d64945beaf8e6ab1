"""The ``acq`` application: one typer app; each stage's commands live in their own module."""

from __future__ import annotations

import typer

from cli import (
    curate_cmd,
    dataset_cmd,
    demo_cmd,
    export_cmd,
    import_cmd,
    inspect_cmd,
    record_cmd,
    score_cmd,
    simulate_cmd,
    train_cmd,
)

app = typer.Typer(
    name="acq",
    help="forcekit: record, curate and learn from surgical-robot force-estimation sessions.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for module in (
    simulate_cmd,
    inspect_cmd,
    record_cmd,
    dataset_cmd,
    curate_cmd,
    train_cmd,
    score_cmd,
    demo_cmd,
    import_cmd,
    export_cmd,
):
    module.register(app)


def main() -> None:
    """Console-script entry point."""
    app()
