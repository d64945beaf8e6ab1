"""``acq export``: write runs and sessions in formats other tools take as they are.

A typer group; each format is one command in it (``acq export onnx``, ``acq export rosbag2``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from cli.errors import domain_errors, fail

export_app = typer.Typer(
    name="export",
    help="Write a run or sessions in a format other tools read (ONNX, ROS 2 bags).",
    no_args_is_help=True,
)

_SPLITS = ("train", "val", "test_seen", "test_unseen")


def onnx(
    run: Annotated[Path, typer.Argument(help="A run directory (acq train).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The .onnx file to write.")],
    dataset: Annotated[
        Path | None,
        typer.Option(
            "--dataset", "-d", help="Check on rows of this dataset (default: the run's own)."
        ),
    ] = None,
    split: Annotated[
        str | None,
        typer.Option(help="Split to check on (default: test_seen, else val, test_unseen)."),
    ] = None,
    rows: Annotated[int, typer.Option(help="Real rows to compare ONNX with torch on.")] = 64,
    tolerance: Annotated[
        float, typer.Option(help="Largest accepted |torch - onnx| in N; above it, no file.")
    ] = 1e-3,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing file.")] = False,
) -> None:
    """Export a trained estimator to one ONNX file (dynamic batch, normalisation inside).

    Inputs are raw: state (N, 54) in SI units; image (N, S, S, 3) uint8 RGB for V and V+S; for
    the RNN space_time (N, T, 3, S, S) and state (N, T, 54). Output force_n (N, 3) in newtons.
    The file is checked against the run's torch pipeline on real rows and the largest
    difference is printed and stored in its metadata.

    Example: acq export onnx runs/vs --out vs.onnx
    """
    from estimators.onnx_export import export_onnx

    if split is not None and split not in _SPLITS:
        raise fail(f"--split {split!r}: expected one of {', '.join(_SPLITS)}")
    if rows < 1:
        raise fail(f"--rows {rows}: expected at least 1")
    with domain_errors():
        result = export_onnx(
            run,
            out,
            dataset_root=dataset,
            split=split,
            n_rows=rows,
            tolerance_n=tolerance,
            overwrite=force,
        )
    shapes = ", ".join(
        f"{n} ({', '.join(str(d) for d in shape)})" for n, shape in result.inputs.items()
    )
    console = Console()
    console.print(f"{result.path}: {result.kind} estimator, {result.size_bytes / 1e6:.1f} MB")
    console.print(f"inputs: {shapes}")
    console.print("output: force_n (batch, 3), N, sensor frame")
    console.print(
        f"max |torch - onnx| = {result.max_abs_diff_n:.3g} N over {result.rows_checked} rows "
        f"of {result.split}"
    )


def rosbag2(
    sessions: Annotated[list[Path], typer.Argument(help="Session files (.mcap).")],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Folder for the bags (one folder each).")
    ],
    arm: Annotated[str, typer.Option(help="Arm namespace of the CRTK topics.")] = "PSM1",
) -> None:
    """Write each session as a ROS 2 bag (MCAP storage, CRTK names, standard messages).

    Example: acq export rosbag2 sessions/C_M1_T1_03.mcap --out bags/
    """
    from acquisition.importers.export import export_sessions

    console = Console(stderr=True)
    with domain_errors():
        outs = export_sessions(list(sessions), out, arm=arm)
    for o in outs:
        console.print(f"wrote {o}")


export_app.command("onnx")(onnx)
export_app.command("rosbag2")(rosbag2)


def register(app: typer.Typer) -> None:
    """Add the ``export`` group to ``app``."""
    app.add_typer(export_app, name="export")
