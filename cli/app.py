"""The ``acq`` application: one typer app; each command lives in ``cli/commands/NAME.py``."""

from __future__ import annotations

import typer

from cli.commands import (
    bench,
    curate,
    demo,
    explain,
    export,
    inspect,
    live,
    manifest,
    record,
    report,
    score,
    simulate,
    train,
    verify,
)

app = typer.Typer(
    name="acq",
    help="forcekit: record, curate and learn from surgical-robot force-estimation sessions.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

#: In the order ``acq --help`` lists them: the stages of the study, first to last.
for module in (
    simulate,
    inspect,
    record,
    live,
    manifest,
    verify,
    curate,
    train,
    score,
    explain,
    export,
    report,
    bench,
    demo,
):
    module.register(app)


def main() -> None:
    """Console-script entry point."""
    app()
