"""The ``acq`` application: one typer app; each command lives in ``cli/commands/NAME.py``."""

from __future__ import annotations

from typing import Annotated

import typer

from cli import logs
from cli.commands import (
    bench,
    curate,
    demo,
    explain,
    export,
    fake,
    import_,
    inspect,
    live,
    manifest,
    record,
    recover,
    report,
    score,
    simulate,
    train,
    verify,
)
from cli.errors import fail

app = typer.Typer(
    name="acq",
    help="forcekit: record, curate and learn from surgical-robot force-estimation sessions.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _options(
    log_format: Annotated[
        str | None,
        typer.Option(
            "--log-format",
            metavar="auto|rich|plain|json",
            help="Progress and logs: live displays (rich), one line per step or few seconds "
            "(plain) or JSON lines (json); auto: rich on a terminal, else plain. "
            f"Default: ${logs.ENV_VAR} or auto.",
        ),
    ] = None,
) -> None:
    try:
        logs.setup(log_format)
    except logs.LogFormatError as exc:
        raise fail(str(exc)) from exc


#: In the order ``acq --help`` lists them: the stages of the study, first to last.
for module in (
    simulate,
    inspect,
    record,
    fake,
    recover,
    import_,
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
