"""Choosing each role's topic: profiles, auto detection, ``--map``, names without a slash."""

from __future__ import annotations

import pytest

from acquisition.importers.errors import MissingRoleError, ProfileError, WrongTypeError
from acquisition.importers.export import LAYOUTS
from acquisition.importers.profiles import parse_maps, resolve
from schemas import topics as tp

_TYPES = {
    tp.FORCE: "geometry_msgs/msg/WrenchStamped",
    tp.PSM_MEASURED_JS: "sensor_msgs/msg/JointState",
    tp.PSM_SETPOINT_JS: "sensor_msgs/msg/JointState",
    tp.JAW_MEASURED_JS: "sensor_msgs/msg/JointState",
    tp.JAW_SETPOINT_JS: "sensor_msgs/msg/JointState",
    tp.PSM_MEASURED_CP: "geometry_msgs/msg/PoseStamped",
    tp.PSM_MEASURED_CV: "geometry_msgs/msg/TwistStamped",
    tp.PSM_MEASURED_CF: "geometry_msgs/msg/WrenchStamped",
    tp.PSM_JACOBIAN: "std_msgs/msg/Float64MultiArray",
    tp.CAMERA_IMAGE: "sensor_msgs/msg/CompressedImage",
}


def _bag(layout: str, arm: str, slashless: bool = False) -> dict[str, str]:
    out = {}
    for topic, msgtype in _TYPES.items():
        name = LAYOUTS[layout][topic].format(arm=arm)
        out[name.lstrip("/") if slashless else name] = msgtype
    return out


def test_auto_picks_study_or_crtk_from_the_topics() -> None:
    study = resolve("b", _bag("study", "PSM3"))
    assert (study.profile, study.arm, study.auto) == ("study", "PSM3", True)
    assert study.topics["base_twist"] == "/dvrk/PSM3/twist_body_current"
    crtk = resolve("b", _bag("crtk", "PSM1"))
    assert (crtk.profile, crtk.arm) == ("crtk", "PSM1")
    assert crtk.topics["body_twist"] == "/PSM1/local/measured_cv"
    assert "base_twist" not in crtk.topics


def test_names_without_the_leading_slash_resolve_as_written() -> None:
    r = resolve("b", _bag("study", "PSM2", slashless=True))
    assert r.topics["camera"] == "camera/left/image_color/compressed"


def test_the_wrong_profile_names_the_missing_role() -> None:
    with pytest.raises(MissingRoleError, match=r"role 'force'.*profile crtk"):
        resolve("b", _bag("study", "PSM2"), profile="crtk")


def test_map_overrides_and_is_type_checked() -> None:
    types = _bag("crtk", "PSM1")
    types["/ati/ft"] = "geometry_msgs/msg/WrenchStamped"
    assert resolve("b", types, maps=parse_maps(["force=ati/ft"])).topics["force"] == "/ati/ft"
    with pytest.raises(WrongTypeError, match="role force"):
        resolve("b", types, maps=parse_maps(["force=/PSM1/measured_js"]))
    with pytest.raises(ProfileError, match="unknown role 'forces'"):
        parse_maps(["forces=/x"])
    with pytest.raises(ProfileError, match="expected ROLE=TOPIC"):
        parse_maps(["force"])


def test_unknown_profile_and_arm() -> None:
    with pytest.raises(ProfileError, match="unknown profile"):
        resolve("b", _bag("crtk", "PSM1"), profile="dvrk3")
    with pytest.raises(ProfileError, match="unknown arm"):
        resolve("b", _bag("crtk", "PSM1"), arm="ECM")
