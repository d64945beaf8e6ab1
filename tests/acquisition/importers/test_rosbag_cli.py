"""``acq import rosbag`` and ``acq export rosbag2`` through the CLI: the round trip, ROS 2
storage back ends, the unindexed ``.bag.active``, several bags, and each bad input's one-line
error with nothing left in ``--out``."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader, AnyReaderError
from typer.testing import CliRunner

from acquisition.importers import ros1_active
from cli.app import app
from schemas import topics as tp
from schemas.session import SessionInfo
from sessions.arrays import SessionArrays
from tests.acquisition.importers import fixtures_bags as fb


def _run(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(app, list(args))
    return result.exit_code, result.output


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # Small chunks (64 KiB), so that cutting the file leaves several whole ones.
    return fb.study_bag(
        fb.CLIP_A, tmp_path_factory.mktemp("bags") / "C_M1_T1_2.bag", chunk_bytes=1 << 16
    )


def _same_signals(a: SessionArrays, b: SessionArrays) -> None:
    for name in ("force", "psm_wrench"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(x.log_time_ns, y.log_time_ns)
        np.testing.assert_allclose(x.device_time_s, y.device_time_s, atol=1e-8)
        np.testing.assert_allclose(x.force_n, y.force_n, atol=1e-12)
        np.testing.assert_allclose(x.torque_nm, y.torque_nm, atol=1e-12)
    for name in ("measured_js", "setpoint_js", "jaw_measured_js", "jaw_setpoint_js"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(x.log_time_ns, y.log_time_ns)
        np.testing.assert_allclose(x.device_time_s, y.device_time_s, atol=1e-8)
        for field in ("position", "velocity", "effort"):
            np.testing.assert_allclose(getattr(x, field), getattr(y, field), atol=1e-12)
    np.testing.assert_allclose(a.pose.position_m, b.pose.position_m, atol=1e-12)
    np.testing.assert_allclose(a.pose.orientation_xyzw, b.pose.orientation_xyzw, atol=1e-12)
    np.testing.assert_allclose(a.twist.linear_mps, b.twist.linear_mps, atol=1e-12)
    np.testing.assert_allclose(a.twist.angular_radps, b.twist.angular_radps, atol=1e-12)
    np.testing.assert_allclose(a.jacobian.data, b.jacobian.data, atol=1e-12)
    assert a.camera.images == b.camera.images
    np.testing.assert_array_equal(a.camera.log_time_ns, b.camera.log_time_ns)
    np.testing.assert_allclose(a.camera.device_time_s, b.camera.device_time_s, atol=1e-8)


def test_export_then_import_gives_back_the_same_signals(tmp_path: Path) -> None:
    code, out = _run("export", "rosbag2", str(fb.CLIP_A), "--out", str(tmp_path / "bags"))
    assert code == 0, out
    bag = tmp_path / "bags" / "C_M1_T1_02"
    topics = fb.bag_topics(bag)
    assert topics["/PSM1/local/measured_cv"] == "geometry_msgs/msg/TwistStamped"
    assert topics["/force_torque_sensor_broadcaster/wrench"] == "geometry_msgs/msg/WrenchStamped"
    assert any(p.suffix == ".mcap" for p in bag.iterdir())
    code, out = _run("import", "rosbag", str(bag), "--out", str(tmp_path / "sessions"))
    assert code == 0, out
    assert "profile crtk" in out and "picked from its topics" in out
    back = tmp_path / "sessions" / "C_M1_T1_02.mcap"
    _same_signals(fb.arrays(fb.CLIP_A), fb.arrays(back))
    original, again = fb.metadata(fb.CLIP_A), fb.metadata(back)
    # Compared as session info: a fixture written before a field with a default existed
    # serialises without it, the re-imported session with it.
    assert SessionInfo.model_validate_json(
        original[tp.SESSION_METADATA]["json"]
    ) == SessionInfo.model_validate_json(again[tp.SESSION_METADATA]["json"])


def test_ros2_sqlite3_bags_import(study: Path, tmp_path: Path) -> None:
    bag = fb.rewrite_ros2(study, tmp_path / "C_M1_T1_2", storage="sqlite3")
    assert any(p.suffix == ".db3" for p in bag.iterdir())
    code, out = _run("import", "rosbag", str(bag), "--out", str(tmp_path / "s"))
    assert code == 0, out
    s, truth = fb.arrays(tmp_path / "s" / "C_M1_T1_02.mcap"), fb.arrays(fb.CLIP_A)
    np.testing.assert_allclose(s.force.force_n, truth.force.force_n, atol=1e-12)
    np.testing.assert_allclose(s.measured_js.position, truth.measured_js.position, atol=1e-12)
    np.testing.assert_allclose(s.twist.linear_mps, truth.twist.linear_mps, atol=1e-12)
    assert s.camera.images == truth.camera.images


def test_topics_without_a_leading_slash_and_a_mapped_force(study: Path, tmp_path: Path) -> None:
    bag = fb.rewrite_ros2(
        study,
        tmp_path / "C_M1_T1_2",
        rename={
            "/force_sensor": "ati/wrench",
            "/dvrk/PSM2/state_jaw_current": "dvrk/PSM2/state_jaw_current",
        },
    )
    code, out = _run(
        "import", "rosbag", str(bag), "--out", str(tmp_path / "s"), "--map", "force=ati/wrench"
    )
    assert code == 0, out
    s = fb.arrays(tmp_path / "s" / "C_M1_T1_02.mcap")
    np.testing.assert_allclose(s.force.force_n, fb.arrays(fb.CLIP_A).force.force_n, atol=1e-12)


def test_an_unindexed_bag_imports_up_to_its_last_whole_chunk(study: Path, tmp_path: Path) -> None:
    # What a killed ``rosbag record`` leaves: chunks, then a chunk cut off, and no index.
    data = study.read_bytes()
    offsets = _chunk_offsets(data)
    assert len(offsets) >= 3
    cut = offsets[-2] + 100  # inside the second-to-last chunk
    active = tmp_path / "C_M1_T1_2.bag.active"
    active.write_bytes(data[:cut])
    with pytest.raises(AnyReaderError), AnyReader([active]):
        pass
    code, out = _run("import", "rosbag", str(active), "--out", str(tmp_path / "s"))
    assert code == 0, out
    assert "warning:" in out and "unindexed" in out
    s = fb.arrays(tmp_path / "s" / "C_M1_T1_02.mcap")
    truth = fb.arrays(fb.CLIP_A)
    n = s.force.force_n.shape[0]
    assert 0 < n < truth.force.force_n.shape[0]
    np.testing.assert_allclose(s.force.force_n, truth.force.force_n[:n], atol=1e-12)
    k = s.measured_js.position.shape[0]
    np.testing.assert_allclose(s.measured_js.position, truth.measured_js.position[:k])


def _chunk_offsets(data: bytes) -> list[int]:
    """Start of each top-level chunk record of a ROS 1 bag."""
    pos, out = len(ros1_active.MAGIC), []
    while pos < len(data):
        header, _data, end = ros1_active.read_record(data, pos)
        if header["op"][0] == ros1_active.OP_CHUNK:
            out.append(pos)
        pos = end
    return out


def test_a_folder_of_bags_with_workers(study: Path, tmp_path: Path) -> None:
    folder = tmp_path / "bags"
    folder.mkdir()
    shutil.copy(study, folder / "C_M1_T1_2.bag")
    fb.study_bag(fb.CLIP_B, folder / "C_M1_T1_03.bag")
    code, out = _run(
        "import", "rosbag", str(folder), "--out", str(tmp_path / "s"), "--workers", "2"
    )
    assert code == 0, out
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == [
        "C_M1_T1_02.mcap",
        "C_M1_T1_03.mcap",
    ]


def _fails(tmp_path: Path, *args: str) -> str:
    out_dir = tmp_path / "out"
    code, out = _run("import", "rosbag", *args, "--out", str(out_dir))
    assert code != 0
    lines = [line for line in out.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), out
    assert not out_dir.exists() or not any(out_dir.iterdir()), list(out_dir.iterdir())
    return lines[0]


def test_not_a_bag(tmp_path: Path) -> None:
    junk = tmp_path / "notes.bag"
    junk.write_text("hello")
    assert "not a ROS 1 bag" in _fails(tmp_path, str(junk))
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no ROS 1 bags or ROS 2 bag folders" in _fails(tmp_path, str(empty))


def test_unknown_profile(study: Path, tmp_path: Path) -> None:
    assert "unknown profile 'ros3'" in _fails(tmp_path, str(study), "--profile", "ros3")


def test_missing_role_names_it_and_lists_the_topics(study: Path, tmp_path: Path) -> None:
    bag = fb.rewrite_ros2(
        study, tmp_path / "C_M1_T1_2", drop=frozenset({"/dvrk/PSM2/wrench_body_current"})
    )
    line = _fails(tmp_path, str(bag))
    assert "role 'wrench'" in line
    assert "/dvrk/PSM2/state_joint_current (sensor_msgs/msg/JointState)" in line


def test_wrong_message_type_for_a_role(study: Path, tmp_path: Path) -> None:
    line = _fails(tmp_path, str(study), "--map", "force=/dvrk/PSM2/state_joint_current")
    assert "role force" in line and "sensor_msgs/msg/JointState" in line


def test_a_failure_mid_stream_leaves_nothing(study: Path, tmp_path: Path) -> None:
    # The jaw topic is a JointState, so it passes the type check, but has one joint, not six.
    line = _fails(tmp_path, str(study), "--map", "measured_js=/dvrk/PSM2/state_jaw_current")
    assert "1 positions; expected 6" in line


def test_several_arms_need_arm(tmp_path: Path) -> None:
    bag = tmp_path / "C_M1_T1_2.bag"
    fb.study_bag(fb.CLIP_A, tmp_path / "a.bag")
    two = fb.rewrite_ros2(
        tmp_path / "a.bag",
        tmp_path / "C_M1_T1_2",
        rename={"/dvrk/PSM2/state_joint_desired": "/dvrk/PSM1/state_joint_current"},
    )
    del bag
    assert "several arms (PSM1, PSM2)" in _fails(tmp_path, str(two))
    _code, out = _run("import", "rosbag", str(two), "--arm", "PSM2", "--out", str(tmp_path / "ok"))
    assert "role 'setpoint_js'" in out  # PSM2's desired joints were renamed away


def test_two_bags_of_one_clip_are_refused_before_writing(study: Path, tmp_path: Path) -> None:
    folder = tmp_path / "bags"
    folder.mkdir()
    shutil.copy(study, folder / "C_M1_T1_2.bag")
    shutil.copy(study, folder / "C_M1_T1_02.bag")
    assert "are both clip C_M1_T1_02" in _fails(tmp_path, str(folder))
