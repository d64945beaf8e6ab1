"""``acq report``: the dataset and session pages hold their sections and inline images, need
no network, and render in a real browser (headless Chromium) without console errors."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from cli.app import app
from dataset.report.dataset_page import build_dataset_page, write_dataset_report
from dataset.report.html import ReportError
from dataset.report.session_page import find_gaps, rate_series, write_session_report
from forcekit_pytest.plugin import ForcekitFiles
from schemas.dataset import INFO_FILE, DatasetInfo, load_dataset_info
from tests.dataset import browser

DATASET_SECTIONS = ["clips", "force", "traces", "frames", "coverage", "alignment", "stats"]
SESSION_SECTIONS = ["streams", "gaps", "force", "frames"]
FIXTURE_SESSION = Path(__file__).parents[1] / "fixtures" / "sessions" / "C_M1_T2_01.mcap"


@pytest.fixture(scope="module")
def built(forcekit_files: ForcekitFiles) -> tuple[Path, DatasetInfo]:
    """The plugin's ``forcekit_dataset`` (shared, read-only) and its info."""
    out = forcekit_files.dataset()
    return out, load_dataset_info(out / INFO_FILE)


@pytest.fixture(scope="module")
def chromium() -> str:
    exe = browser.find_chromium()
    if exe is None:
        pytest.skip("no Chromium on this machine (Debian: apt-get install chromium)")
    return exe


def _self_contained(html: str) -> None:
    """Every image inline, nothing fetched, no script."""
    srcs = re.findall(r'<img src="([^"]*)"', html)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert not re.search(r'(src|href)="(https?:|//|file:)', html)
    assert "<script" not in html and "Content-Security-Policy" in html


def _screenshot_ok(png: bytes, path: Path) -> None:
    path.write_bytes(png)
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[1] >= 1000 and img.shape[0] > 1500
    assert float(img.std()) > 10.0  # not a blank page


def test_dataset_page_holds_every_section_and_inline_images(
    built: tuple[Path, DatasetInfo], tmp_path: Path
) -> None:
    root, info = built
    page = build_dataset_page(root)
    assert [s.id for s in page.sections] == DATASET_SECTIONS
    html = write_dataset_report(root, tmp_path / "r.html").read_text(encoding="utf-8")
    _self_contained(html)
    for src in info.sources:  # one coverage row per clip
        assert f'<td class="l">{src.clip.name}</td><td class="l">{src.split}</td>' in html
    assert "Whole source frames" in html  # the sessions were found from the manifest
    for feature in ("state.q3", "force.fz", "torque.tx"):
        assert f">{feature}<" in html
    assert not list(tmp_path.glob(".*.tmp"))


def test_without_the_sessions_the_curated_crops_are_shown_and_said(
    built: tuple[Path, DatasetInfo], tmp_path: Path
) -> None:
    root, _info = built
    html = build_dataset_page(root, sessions_root=tmp_path / "nowhere").render()
    assert "Sessions not found for" in html and "(curated)" in html
    _self_contained(html)


def test_a_folder_without_info_is_an_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match=r"empty.*info\.json"):
        build_dataset_page(tmp_path / "empty")


def test_rates_and_gaps_of_a_stream() -> None:
    t = np.concatenate([np.arange(0, 1.0, 0.005), np.arange(1.2, 2.5, 0.005)])
    gaps = find_gaps(t, 200.0)
    assert len(gaps) == 1
    assert gaps[0][0] == pytest.approx(0.995) and gaps[0][1] == pytest.approx(0.205)
    edges, rate = rate_series(t, float(t[-1]))
    assert edges.tolist() == [0.0, 1.0, 2.0]
    assert rate[0] == pytest.approx(200.0, abs=1) and rate[1] == pytest.approx(160.0, abs=1)
    assert rate[2] == pytest.approx(200.0, rel=0.02)  # the short last bin is not a drop


@pytest.mark.slow
def test_dataset_report_renders_in_chromium_without_console_errors(
    built: tuple[Path, DatasetInfo], chromium: str, tmp_path: Path
) -> None:
    root, info = built
    page = write_dataset_report(root, tmp_path / "dataset-report.html")
    seen = browser.visit(chromium, page, tmp_path / "profile")
    assert seen.errors == []
    assert seen.dom["sections"] == DATASET_SECTIONS
    images = seen.dom["images"]
    assert all(i["complete"] and i["width"] > 0 and i["data"] for i in images), images
    per_section: dict[str, int] = {}
    for i in images:
        per_section[i["section"]] = per_section.get(i["section"], 0) + 1
    conditions = {str(s.clip.condition) for s in info.sources}
    assert per_section == {
        "force": 1,
        "traces": 1,
        "frames": 3 * len(conditions),
        "alignment": 1,
    }
    assert seen.dom["resources"] == [] and seen.dom["scripts"] == 0
    _screenshot_ok(seen.screenshot_png, tmp_path / "dataset-report.png")


@pytest.mark.slow
def test_session_report_renders_in_chromium_even_for_a_damaged_file(
    chromium: str, tmp_path: Path
) -> None:
    page = write_session_report(FIXTURE_SESSION, tmp_path / "session.html")
    _self_contained(page.read_text(encoding="utf-8"))
    seen = browser.visit(chromium, page, tmp_path / "profile")
    assert seen.errors == []
    assert seen.dom["sections"] == SESSION_SECTIONS
    images = seen.dom["images"]
    assert all(i["complete"] and i["width"] > 0 for i in images)
    assert [i["section"] for i in images] == ["streams", "force"] + ["frames"] * 4
    _screenshot_ok(seen.screenshot_png, tmp_path / "session.png")

    data = FIXTURE_SESSION.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.warns(UserWarning, match="salvaged"):
        damaged = write_session_report(cut, tmp_path / "cut.html")
    html = damaged.read_text(encoding="utf-8")
    assert 'id="damage"' in html and "The file is damaged; kept" in html
    seen = browser.visit(chromium, damaged, tmp_path / "profile2")
    assert seen.errors == []
    assert seen.dom["sections"] == ["damage", *SESSION_SECTIONS]


def test_the_browser_check_does_catch_console_errors_and_broken_images(
    chromium: str, tmp_path: Path
) -> None:
    """The harness itself: a page with a console error and a missing image is reported."""
    page = tmp_path / "bad.html"
    page.write_text(
        "<!DOCTYPE html><html><body><section id='x'><img src='missing.png' alt='gone'>"
        "<script>console.error('control error')</script></section></body></html>",
        encoding="utf-8",
    )
    seen = browser.visit(chromium, page, tmp_path / "profile")
    assert any("control error" in e for e in seen.errors), seen.errors
    assert any("missing.png" in e or "ERR_FILE_NOT_FOUND" in e for e in seen.errors), seen.errors
    assert seen.dom["images"][0]["width"] == 0


def test_acq_report_writes_both_pages(
    built: tuple[Path, DatasetInfo], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root, _info = built
    runner = CliRunner()
    out = tmp_path / "r.html"
    result = runner.invoke(app, ["report", str(root), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.is_file() and 'id="stats"' in out.read_text(encoding="utf-8")
    session = tmp_path / "C_M1_T2_01.mcap"
    shutil.copy(FIXTURE_SESSION, session)
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["report", str(session)])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "C_M1_T2_01-report.html").is_file()
    missing = runner.invoke(app, ["report", str(tmp_path / "nope")])
    assert missing.exit_code == 2 and "no such dataset folder or session file" in missing.output
    helped = runner.invoke(app, ["report", "--help"])
    assert "Example" in helped.output
