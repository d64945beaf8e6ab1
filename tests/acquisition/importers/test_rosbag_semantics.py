"""Each semantic rule of the bag importer, checked against the simulated session the bag was
made from (the simulated truth)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from acquisition.importers import conversion as cv
from acquisition.importers.rosbag_import import ImportOptions, clip_from_name, import_bag
from acquisition.kinematics import body_jacobian, tool_kinematics
from schemas import topics as tp
from schemas.conditions import Tool
from sessions.arrays import SessionArrays
from tests.acquisition.importers import fixtures_bags as fb


@pytest.fixture(scope="module")
def truth() -> SessionArrays:
    return fb.arrays(fb.CLIP_A)


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A study-layout ROS 1 bag with an unpadded index, and the session imported from it."""
    root = tmp_path_factory.mktemp("study")
    bag = fb.study_bag(fb.CLIP_A, root / "C_M1_T1_2.bag")
    result = import_bag(bag, root / "sessions")
    return bag, result.session


@pytest.fixture(scope="module")
def imported(study: tuple[Path, Path]) -> SessionArrays:
    return fb.arrays(study[1])


def test_clip_names_with_and_without_zero_padding() -> None:
    assert clip_from_name("C_M1_T1_3").name == "C_M1_T1_03"
    assert clip_from_name("C_M1_T1_03").name == "C_M1_T1_03"
    assert clip_from_name("L2_M2_T1_12_extra").name == "L2_M2_T1_12"


def test_session_metadata_names_the_clip_source_profile_and_mapping(
    study: tuple[Path, Path],
) -> None:
    bag, session = study
    assert session.name == "C_M1_T1_02.mcap"
    meta = fb.metadata(session)
    imp = meta[tp.IMPORT_METADATA]
    assert imp["source_path"] == str(bag.resolve())
    assert imp["source_sha256"] == hashlib.sha256(bag.read_bytes()).hexdigest()
    assert imp["profile"] == "study" and imp["profile_chosen"] == "auto"
    assert imp["arm"] == "PSM2"
    mapping = json.loads(imp["mapping"])
    assert mapping["force"] == "/force_sensor"
    assert mapping["base_twist"] == "/dvrk/PSM2/twist_body_current"
    info = json.loads(meta[tp.SESSION_METADATA]["json"])
    assert info["clip"] == "C_M1_T1_02"
    assert info["devices"]["force_sensor"]["address"] == "/force_sensor"
    assert info["devices"]["psm"]["address"] == "PSM2"


def test_clip_option_overrides_the_bag_name(study: tuple[Path, Path], tmp_path: Path) -> None:
    r = import_bag(study[0], tmp_path, ImportOptions(clip="R3_M1_T2_7"))
    assert r.session.name == "R3_M1_T2_07.mcap"


def test_zero_force_stamp_means_no_device_clock(
    truth: SessionArrays, imported: SessionArrays
) -> None:
    assert np.all(np.isnan(imported.force.device_time_s))
    np.testing.assert_array_equal(imported.force.log_time_ns, truth.force.log_time_ns)
    np.testing.assert_allclose(imported.force.force_n, truth.force.force_n, atol=1e-12)
    # The dVRK's stamps are kept as its clock.
    np.testing.assert_allclose(
        imported.measured_js.device_time_s, truth.measured_js.device_time_s, atol=1e-8
    )


def test_base_oriented_twist_becomes_the_body_twist(
    study: tuple[Path, Path], truth: SessionArrays, imported: SessionArrays
) -> None:
    # The bag holds the base-oriented twist: R · v_body with R of the pose at that instant.
    msgs = fb.bag_messages(study[0], "/dvrk/PSM2/twist_body_current")
    base = np.array([cv.twist_parts(m)[0] for _t, m in msgs])
    rot = np.stack([cv.quat_to_matrix(list(q)) for q in truth.pose.orientation_xyzw])
    expected_base = np.einsum("nij,nj->ni", rot, truth.twist.linear_mps)
    np.testing.assert_allclose(base, expected_base, atol=1e-12)
    assert not np.allclose(base, truth.twist.linear_mps, atol=1e-6)  # the rule matters here
    np.testing.assert_allclose(imported.twist.linear_mps, truth.twist.linear_mps, atol=1e-12)
    np.testing.assert_allclose(imported.twist.angular_radps, truth.twist.angular_radps, atol=1e-12)


def test_local_measured_cv_is_taken_as_is(truth: SessionArrays, tmp_path: Path) -> None:
    bag = fb.study_bag(fb.CLIP_A, tmp_path / "C_M1_T1_02.bag", layout="crtk", arm="PSM1")
    s = fb.arrays(import_bag(bag, tmp_path / "out").session)
    np.testing.assert_allclose(s.twist.linear_mps, truth.twist.linear_mps, atol=1e-12)


def test_joint_names_map_by_order_onto_the_contract(
    study: tuple[Path, Path], truth: SessionArrays, imported: SessionArrays
) -> None:
    names = fb.bag_messages(study[0], "/dvrk/PSM2/state_joint_current")[0][1].name  # type: ignore[attr-defined]
    assert names[2] == "outer_insertion" and names[5] == "outer_wrist_yaw"
    assert imported.measured_js.names == tp.PSM_JOINT_NAMES
    assert imported.jaw_measured_js.names == tp.JAW_JOINT_NAMES
    np.testing.assert_allclose(imported.measured_js.position, truth.measured_js.position)
    np.testing.assert_allclose(imported.setpoint_js.effort, truth.setpoint_js.effort)


def test_jacobian_topic_is_read_row_major(truth: SessionArrays, imported: SessionArrays) -> None:
    np.testing.assert_allclose(imported.jacobian.data, truth.jacobian.data, atol=1e-12)
    j = imported.jacobian.data[0].reshape(6, 6)
    assert not np.allclose(j, j.T)  # a transposed read would differ


def test_jacobian_is_computed_from_joints_when_the_bag_has_none(
    truth: SessionArrays, tmp_path: Path
) -> None:
    bag = fb.study_bag(fb.CLIP_A, tmp_path / "C_M1_T1_02.bag", jacobian=False)
    s = fb.arrays(import_bag(bag, tmp_path / "out").session)
    assert s.jacobian.data.shape[0] == truth.measured_js.position.shape[0]
    model = body_jacobian(tool_kinematics(Tool.T1), truth.measured_js.position[:, :6])
    np.testing.assert_allclose(s.jacobian.data.reshape(-1, 36), model.reshape(-1, 36), atol=1e-12)
    # The simulator's own Jacobian (from the same model at the true joints) agrees closely.
    np.testing.assert_allclose(s.jacobian.data, truth.jacobian.data, atol=1e-3)
    np.testing.assert_allclose(s.jacobian.device_time_s, truth.measured_js.device_time_s, atol=1e-8)


def test_jpeg_frames_are_kept_byte_for_byte(truth: SessionArrays, imported: SessionArrays) -> None:
    assert truth.camera.formats[0] == "jpeg"
    assert imported.camera.images == truth.camera.images
    np.testing.assert_array_equal(imported.camera.frame_index, np.arange(len(truth.camera.images)))
    np.testing.assert_allclose(imported.camera.device_time_s, truth.camera.device_time_s, atol=1e-8)
    assert int(imported.camera.width[0]) == 160 and int(imported.camera.height[0]) == 90


def test_right_camera_is_kept_as_its_own_topic(study: tuple[Path, Path], tmp_path: Path) -> None:
    left = "/camera/left/image_color/compressed"
    bag = fb.rewrite_ros2(
        study[0], tmp_path / "C_M1_T1_02", copy_as={left: "camera/right/image_color/compressed"}
    )
    session = import_bag(bag, tmp_path / "out").session
    from sessions.reader import SessionReader

    with SessionReader(session) as r:
        right = list(r.iter_raw([tp.CAMERA_RIGHT_IMAGE]))
        left_msgs = list(r.iter_raw([tp.CAMERA_IMAGE]))
        infos = list(r.iter_decoded(tp.CAMERA_RIGHT_FRAME_INFO))
    assert len(right) == len(left_msgs) > 0
    assert [m.data for m in right] != []
    assert len(infos) == len(right)


def test_hundred_hz_streams_import_at_their_rate(truth: SessionArrays, tmp_path: Path) -> None:
    bag = fb.study_bag(fb.CLIP_A, tmp_path / "C_M1_T1_02.bag", psm_every=2)
    s = fb.arrays(import_bag(bag, tmp_path / "out").session)
    np.testing.assert_allclose(s.measured_js.position, truth.measured_js.position[::2])
    np.testing.assert_allclose(s.twist.linear_mps, truth.twist.linear_mps[::2], atol=1e-12)
