from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from schemas.rig import NetCANSettings, NetFTSettings, RigConfigError, load_rig_config
from schemas.session import CropBox, Pose, RigGeometry, SessionInfo

GOOD_RIG = """
name = "bench rig"

[force_sensor]
driver = "netft"
host = "192.168.1.1"
rate_hz = 1000

[psm]
driver = "dvrk"
port = 48051

[camera]
driver = "opencv"
source = 0
encoding = "png"
"""


def _geometry(**over: object) -> RigGeometry:
    base: dict[str, object] = {
        "camera_pose": Pose(position_m=[0, -0.1, 0.2], orientation_xyzw=[0, 0, 0, 1]),
        "image_width": 960,
        "image_height": 540,
        "robot_base_offset_m": [0.0, 0.0, 0.0],
        "stage_drop_m": 0.0,
        "tissue_crop_box": CropBox(x=330, y=120, width=300, height=300),
    }
    base.update(over)
    return RigGeometry.model_validate(base)


def test_session_info_parses_the_clip() -> None:
    info = SessionInfo(
        clip="C_M2_T1_02",  # type: ignore[arg-type]
        start_time_ns=1,
        rig=_geometry(),
        software_version="1",
    )
    assert info.condition == "unseen_material"
    again = SessionInfo.model_validate_json(info.model_dump_json())
    assert again == info


def test_crop_box_must_fit_the_image() -> None:
    with pytest.raises(ValidationError, match="does not fit"):
        _geometry(tissue_crop_box=CropBox(x=800, y=0, width=300, height=300))


def test_crop_box_parse() -> None:
    assert CropBox.parse("1,2,3,4") == CropBox(x=1, y=2, width=3, height=4)
    with pytest.raises(ValueError, match="X,Y,W,H"):
        CropBox.parse("1,2,3")


def test_good_rig_config_loads(tmp_path: Path) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(GOOD_RIG)
    rig = load_rig_config(path)
    assert isinstance(rig.force_sensor, NetFTSettings)
    assert rig.force_sensor.rdt_port == 49152
    assert rig.camera.width == 960
    assert rig.recorder.chunk_seconds == 1.0


def test_can_force_sensor_is_chosen_by_driver(tmp_path: Path) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(
        GOOD_RIG.replace(
            'driver = "netft"\nhost = "192.168.1.1"', 'driver = "netcan"\nchannel = "vcan0"'
        )
    )
    assert isinstance(load_rig_config(path).force_sensor, NetCANSettings)


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (("rate_hz = 1000", "rate_hz = 9000"), "force_sensor.rate_hz"),
        (("rate_hz = 1000", 'rate_hz = "fast"'), "force_sensor.rate_hz"),
        (('encoding = "png"', 'encoding = "bmp"'), "camera.encoding"),
        (("port = 48051", "port = 48051\nbogus = 1"), "psm.bogus"),
        (('driver = "dvrk"', 'driver = "ros"'), "psm.driver"),
        (('driver = "netft"', 'driver = "netbox"'), "force_sensor"),
    ],
)
def test_wrong_rig_config_names_file_and_key(
    tmp_path: Path, edit: tuple[str, str], expect: str
) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(GOOD_RIG.replace(*edit, 1))
    with pytest.raises(RigConfigError) as info:
        load_rig_config(path)
    assert str(path) in str(info.value)
    assert expect in str(info.value)


def test_missing_section_and_bad_toml(tmp_path: Path) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(GOOD_RIG.split("[camera]", maxsplit=1)[0])
    with pytest.raises(RigConfigError, match="camera: Field required"):
        load_rig_config(path)
    path.write_text("[force_sensor\n")
    with pytest.raises(RigConfigError, match="not valid TOML"):
        load_rig_config(path)
    with pytest.raises(RigConfigError, match="cannot read"):
        load_rig_config(tmp_path / "absent.toml")


@pytest.mark.parametrize(("width", "height"), [(960, 540), (320, 180), (64, 36), (200, 600)])
def test_placeholder_geometry_centres_a_scaled_tissue_box(width: int, height: int) -> None:
    geometry = RigGeometry.placeholder(width, height)
    box = geometry.tissue_crop_box
    assert box.width == box.height == max(1, min(round(300 * width / 960), width, height))
    assert abs((box.x + box.width / 2) - width / 2) <= 1
    assert abs((box.y + box.height / 2) - height / 2) <= 1
    assert geometry.camera_focal_px is None
    assert RigGeometry.placeholder(width, height, focal_px=5.0).camera_focal_px == 5.0
