"""``acq record``, ``acq fake``, ``acq recover`` through typer's CliRunner."""

from __future__ import annotations

from pathlib import Path

import psutil
import typer
from mcap.reader import make_reader
from typer.testing import CliRunner

from cli.commands import fake, record, recover
from schemas import topics

runner = CliRunner()


def app() -> typer.Typer:
    a = typer.Typer()
    for module in (record, fake, recover):
        module.register(a)
    return a


def test_help_shows_examples() -> None:
    for command in ("record", "fake", "recover"):
        result = runner.invoke(app(), [command, "--help"])
        assert result.exit_code == 0 and "Example" in result.output, command


def test_record_simulated_then_refuse_overwrite_then_recover(tmp_path: Path) -> None:
    args = [
        "record",
        "--simulated",
        "--clip",
        "C_M1_T1_02",
        "--duration",
        "1.2",
        "--out",
        str(tmp_path),
        "--size",
        "160x90",
        "--quiet",
        "--encoding",
        "jpeg",
    ]
    # Children of earlier tests (a curation pool's fork server, say) may outlive them.
    before = set(psutil.Process().children())
    result = runner.invoke(app(), args)
    assert result.exit_code == 0, result.output
    assert set(psutil.Process().children()) <= before  # the fakes' child process is gone
    session = tmp_path / "C_M1_T1_02.mcap"
    assert session.exists() and "wrote" in result.output
    with session.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    names = {c.topic for c in summary.channels.values()}
    assert {topics.SIM_CONTACT, topics.FORCE, topics.PSM_JACOBIAN, topics.CAMERA_IMAGE} <= names
    again = runner.invoke(app(), args)
    assert again.exit_code == 3 and "already there" in again.output
    data = session.read_bytes()
    partial = tmp_path / "cut" / "C_M1_T1_02.mcap.partial"
    partial.parent.mkdir()
    partial.write_bytes(data[: len(data) * 3 // 4])
    rec = runner.invoke(app(), ["recover", str(partial)])
    assert rec.exit_code == 0, rec.output
    assert "kept" in rec.output and (tmp_path / "cut" / "C_M1_T1_02.mcap").exists()


def test_record_needs_a_rig_or_simulated(tmp_path: Path) -> None:
    result = runner.invoke(app(), ["record", "--clip", "C_M1_T1_02", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "--rig" in result.output


def test_bad_clip_and_size_are_input_errors(tmp_path: Path) -> None:
    bad = runner.invoke(app(), ["record", "--simulated", "--clip", "nope", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "nope" in bad.output
    size = runner.invoke(
        app(),
        ["record", "--simulated", "--clip", "C_M1_T1_02", "--out", str(tmp_path), "--size", "big"],
    )
    assert size.exit_code == 2 and "WIDTHxHEIGHT" in size.output


def test_recover_missing_file_is_an_acquisition_error(tmp_path: Path) -> None:
    result = runner.invoke(app(), ["recover", str(tmp_path / "missing.mcap.partial")])
    assert result.exit_code == 3 and "missing.mcap.partial" in result.output


def test_fake_dvrk_runs_and_prints_its_port() -> None:
    result = runner.invoke(
        app(), ["fake", "dvrk", "--port", "48999", "--duration", "0.3", "--clip-seconds", "1"]
    )
    assert result.exit_code == 0, result.output
    assert "udp://127.0.0.1:48999" in result.output and "stopped" in result.output


def test_fake_netft_prints_its_ports() -> None:
    result = runner.invoke(
        app(),
        [
            "fake",
            "netft",
            "--port",
            "0",
            "--http-port",
            "0",
            "--tcp-port",
            "0",
            "--duration",
            "0.3",
            "--clip-seconds",
            "1",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "RDT udp" in result.output and "HTTP" in result.output
