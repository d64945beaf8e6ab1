"""The simulated camera: geometry, determinism, and the visual cues a network learns from."""

from __future__ import annotations

from dataclasses import replace
from itertools import pairwise

import numpy as np
import numpy.typing as npt
import pytest

from acquisition.sim.camera import SimCamera
from acquisition.sim.camera_placement import camera_view
from acquisition.sim.clip import SceneState
from acquisition.sim.errors import SimulationError
from schemas.conditions import Configuration, Material, Tool
from schemas.session import RigGeometry

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

#: The RCM in the stage frame as the rig puts it in configuration C (m); only the tool's
#: direction depends on it here.
RCM_M = np.array([-0.06, 0.0, 0.125])


def make_scene(
    configuration: Configuration = Configuration.C,
    material: Material = Material.M1,
    tool: Tool = Tool.T1,
    contact_m: tuple[float, float] = (0.01, 0.005),
    indentation_m: float = 0.0,
    tip_height_m: float | None = None,
    jaw_angle_rad: float = 0.3,
    drag_m: tuple[float, float] | None = None,
) -> SceneState:
    """A scene with the tool above ``contact_m``, pressing it by ``indentation_m`` (tip at the
    dimple's bottom unless ``tip_height_m`` says where), or dragging it by ``drag_m``."""
    contact = np.array(contact_m, np.float64)
    z = -indentation_m if tip_height_m is None else tip_height_m
    anchor = contact.copy()
    drag = np.zeros(2) if drag_m is None else np.array(drag_m, np.float64)
    tip = np.array([contact[0] + drag[0], contact[1] + drag[1], z])
    axis_z = tip - RCM_M
    axis_z /= np.linalg.norm(axis_z)
    axis_x = np.cross(axis_z, [0.0, 0.0, 1.0])
    axis_x /= np.linalg.norm(axis_x)
    axis_y = np.cross(axis_z, axis_x)
    return SceneState(
        time_s=0.0,
        configuration=configuration,
        material=material,
        tool=tool,
        tip_position_m=tip,
        tip_rotation=np.stack([axis_x, axis_y, axis_z], axis=1),
        rcm_position_m=RCM_M,
        jaw_angle_rad=0.0 if drag_m is not None else jaw_angle_rad,
        contact_point_m=tip[:2].copy(),
        indentation_m=indentation_m,
        grasped=drag_m is not None,
        grasp_anchor_m=anchor,
        grasp_displacement_m=drag,
        normal_force_n=0.0,
        tangential_force_n=np.zeros(2),
    )


def render(camera: SimCamera, scene: SceneState, frame_index: int = 0) -> npt.NDArray[np.float64]:
    return camera.render(scene, frame_index).astype(np.float64)


def crop(camera: SimCamera, image: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    b = camera.crop_box
    return image[b.y : b.y + b.height, b.x : b.x + b.width]


@pytest.mark.parametrize(("width", "height"), [(160, 90), (320, 180), (960, 540), (200, 150)])
def test_render_has_the_asked_size_and_type(width: int, height: int) -> None:
    camera = SimCamera(Configuration.C, Material.M1, Tool.T1, width, height, seed=3)
    image = camera.render(make_scene(indentation_m=0.004), 0)
    assert image.shape == (height, width, 3)
    assert image.dtype == np.uint8
    assert camera.crop_box.fits(width, height)
    # Not blank: the drape, the platform and the tissue are all there.
    assert float(image.std()) > 10.0


def test_render_is_deterministic_and_noise_changes_with_frame() -> None:
    scene = make_scene(indentation_m=0.005)
    a = SimCamera(Configuration.C, Material.M1, Tool.T1, 320, 180, seed=11)
    b = SimCamera(Configuration.C, Material.M1, Tool.T1, 320, 180, seed=11)
    first = a.render(scene, 7)
    assert np.array_equal(first, a.render(scene, 7))
    assert np.array_equal(first, b.render(scene, 7))
    other_frame = a.render(scene, 8).astype(np.float64)
    other_seed = SimCamera(Configuration.C, Material.M1, Tool.T1, 320, 180, seed=12).render(
        scene, 7
    )
    assert not np.array_equal(first, other_frame)
    assert not np.array_equal(first, other_seed)
    # Only noise and flicker differ between frames: a couple of grey levels, no more.
    residual = other_frame - first
    residual -= residual.mean()
    assert 1.5 < float(residual.std()) < 6.0


@pytest.mark.parametrize("configuration", list(Configuration))
@pytest.mark.parametrize(("width", "height"), [(960, 540), (320, 180)])
def test_crop_box_is_inside_and_holds_the_tissue_centre(
    configuration: Configuration, width: int, height: int
) -> None:
    camera = SimCamera(configuration, Material.M1, Tool.T1, width, height, seed=0)
    box = camera.crop_box
    assert box.fits(width, height)
    u, v = camera.project(np.zeros(3))
    assert box.x <= u < box.x + box.width
    assert box.y <= v < box.y + box.height
    # The area the operator touches is inside it (to a few pixels in L3, where the camera is
    # closest and the tissue largest).
    hx, hy = 0.0445, 0.025
    px = camera.project(np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]]))
    slack = 3 * width / 960 + 1  # and a pixel for the box's rounding
    assert np.all(px[:, 0] >= box.x - slack)
    assert np.all(px[:, 0] <= box.x + box.width + slack)
    assert np.all(px[:, 1] >= box.y - slack)
    assert np.all(px[:, 1] <= box.y + box.height + slack)
    # It goes straight into the session's rig geometry.
    RigGeometry(
        camera_pose=camera.pose,
        camera_focal_px=camera.focal_px,
        image_width=width,
        image_height=height,
        robot_base_offset_m=[0.0, 0.0, 0.0],
        stage_drop_m=0.0,
        tissue_crop_box=box,
    )


def test_crop_box_and_focal_length_scale_with_the_image() -> None:
    full = SimCamera(Configuration.C, Material.M1, Tool.T1, 960, 540, seed=0)
    assert (full.crop_box.width, full.crop_box.height) == (300, 300)
    assert full.focal_px == pytest.approx(800.0)
    small = SimCamera(Configuration.C, Material.M1, Tool.T1, 320, 180, seed=0)
    assert (small.crop_box.width, small.crop_box.height) == (100, 100)
    assert small.focal_px == pytest.approx(800.0 / 3)
    # The whole touchable area of the tissue (where the operator presses) is inside the crop.
    hx, hy = 0.045, 0.025
    corners = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
    px = full.project(corners)
    b = full.crop_box
    assert np.all(px[:, 0] >= b.x)
    assert np.all(px[:, 0] < b.x + b.width)
    assert np.all(px[:, 1] >= b.y)
    assert np.all(px[:, 1] < b.y + b.height)


def test_pose_is_the_optical_frame_looking_at_the_tissue() -> None:
    camera = SimCamera(Configuration.C, Material.M1, Tool.T1, 960, 540, seed=0)
    q = np.array(camera.pose.orientation_xyzw)
    assert float(np.linalg.norm(q)) == pytest.approx(1.0)
    position = np.array(camera.pose.position_m)
    distance = float(np.linalg.norm(position))
    assert 0.15 <= distance <= 0.26
    down_angle = np.degrees(np.arcsin(position[2] / distance))
    assert 40.0 <= down_angle <= 60.0
    assert position[0] < 0.0  # on the robot's side
    # The quaternion rotates the optical z axis onto the direction toward the tissue centre.
    x, y, z, w = q
    optical_z = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    np.testing.assert_allclose(optical_z, -position / distance, atol=1e-9)


def test_configurations_move_the_camera_and_change_the_view() -> None:
    views = {
        c: SimCamera(c, Material.M1, Tool.T1, 320, 180, seed=0)
        for c in (Configuration.C, Configuration.L3, Configuration.R3, Configuration.Z3)
    }
    pos = {c: np.array(cam.pose.position_m) for c, cam in views.items()}
    np.testing.assert_allclose(pos[Configuration.L3] - pos[Configuration.C], [0.04, 0, 0])
    np.testing.assert_allclose(pos[Configuration.R3] - pos[Configuration.C], [-0.04, 0, 0])
    np.testing.assert_allclose(pos[Configuration.Z3] - pos[Configuration.C], [0, 0, 0.01905])
    scene = make_scene(tip_height_m=0.02)
    images = {c: render(cam, replace(scene, configuration=c)) for c, cam in views.items()}
    keys = list(images)
    for i, a in enumerate(keys):
        for b in keys[i + 1 :]:
            assert float(np.abs(images[a] - images[b]).mean()) > 3.0, (a, b)
    # L and R turn to keep the tissue centred; Z keeps its aim, so the tissue drops and shrinks.
    for c in (Configuration.L3, Configuration.R3):
        u, v = views[c].project(np.zeros(3))
        assert abs(u - 159.5) < 1.0
        assert abs(v - 89.5) < 1.0

    def tissue_area_px(c: Configuration) -> float:
        hx, hy = 0.0625, 0.036
        corners = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        p = views[c].project(corners)
        d1, d2 = p[2] - p[0], p[3] - p[1]
        return 0.5 * abs(float(d1[0] * d2[1] - d1[1] * d2[0]))

    assert tissue_area_px(Configuration.Z3) < 0.95 * tissue_area_px(Configuration.C)


def test_a_deeper_press_changes_the_crop_more() -> None:
    camera = SimCamera(Configuration.C, Material.M1, Tool.T1, 320, 180, seed=5)
    # The tool stays put, so only the tissue's deformation differs.
    rest = crop(camera, render(camera, make_scene(indentation_m=0.0, tip_height_m=0.0)))
    changes = []
    for depth in (0.001, 0.002, 0.004, 0.008):
        image = crop(camera, render(camera, make_scene(indentation_m=depth, tip_height_m=0.0)))
        changes.append(float(np.abs(image - rest).mean()))
    assert changes[0] > 0.02, changes
    assert all(b > 1.15 * a for a, b in pairwise(changes)), changes


def test_a_longer_drag_changes_the_crop_more() -> None:
    camera = SimCamera(Configuration.C, Material.M1, Tool.T1, 320, 180, seed=5)
    rest = crop(camera, render(camera, make_scene(drag_m=(0.0, 0.0), tip_height_m=0.0)))
    changes = []
    for length in (0.003, 0.008, 0.016):
        scene = make_scene(drag_m=(0.0, 0.0), tip_height_m=0.0)
        pulled = replace(scene, grasp_displacement_m=np.array([length * 0.8, length * 0.6]))
        image = crop(camera, render(camera, pulled))
        changes.append(float(np.abs(image - rest).mean()))
    assert all(b > 1.15 * a for a, b in pairwise(changes)), changes


def _redness(image: npt.NDArray[np.float64]) -> float:
    b, g, r = image[..., 0].mean(), image[..., 1].mean(), image[..., 2].mean()
    return float(r / (0.5 * (b + g) + 1.0))


def test_m2_is_redder_than_m1() -> None:
    scene1 = make_scene(tip_height_m=0.03)
    scene2 = replace(scene1, material=Material.M2)
    m1 = SimCamera(Configuration.C, Material.M1, Tool.T1, 320, 180, seed=0)
    m2 = SimCamera(Configuration.C, Material.M2, Tool.T1, 320, 180, seed=0)
    # The middle of the tissue (away from the tool): the central third of the crop box.
    centre = np.s_[40:60, 40:60]
    red1 = _redness(crop(m1, render(m1, scene1))[centre])
    red2 = _redness(crop(m2, render(m2, scene2))[centre])
    assert red2 > 1.5 * red1
    assert red1 > 1.1  # M1 is pink, not grey


def test_the_two_tools_look_different() -> None:
    scene1 = make_scene(tip_height_m=0.004, jaw_angle_rad=0.5)
    scene2 = replace(scene1, tool=Tool.T2)
    t1 = SimCamera(Configuration.C, Material.M1, Tool.T1, 320, 180, seed=0)
    t2 = SimCamera(Configuration.C, Material.M1, Tool.T2, 320, 180, seed=0)
    a, b = render(t1, scene1), render(t2, scene2)
    u, v = (round(c) for c in t1.project(scene1.tip_position_m))
    around_tip = np.s_[max(0, v - 12) : v + 12, max(0, u - 12) : u + 12]
    assert float(np.abs(a[around_tip] - b[around_tip]).mean()) > 4.0


def test_the_tool_is_drawn_where_the_tip_projects() -> None:
    camera = SimCamera(Configuration.C, Material.M1, Tool.T1, 320, 180, seed=0)
    away = make_scene(tip_height_m=0.03)
    away = replace(
        away, tip_position_m=np.array([0.0, 0.0, 0.5]), rcm_position_m=np.array([0.0, 0.0, 0.9])
    )
    scene = make_scene(tip_height_m=0.01, contact_m=(-0.02, 0.01))
    u, v = (round(c) for c in camera.project(scene.tip_position_m))
    without = render(camera, away)
    with_tool = render(camera, scene)
    patch = np.s_[v - 3 : v + 4, u - 3 : u + 4]
    assert float(np.abs(with_tool[patch] - without[patch]).mean()) > 20.0


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(SimulationError, match="8x8"):
        SimCamera(Configuration.C, Material.M1, Tool.T1, 8, 8, seed=0)
    camera = SimCamera(Configuration.C, Material.M1, Tool.T1, 160, 90, seed=0)
    with pytest.raises(SimulationError, match="M2"):
        camera.render(make_scene(material=Material.M2), 0)


def test_camera_view_principal_point_is_the_image_centre() -> None:
    view = camera_view(Configuration.C, 960, 540)
    u, v = view.project(np.zeros(3))
    assert abs(u - 479.5) < 1e-6
    assert abs(v - 269.5) < 1e-6


def _tool_far_away(scene: SceneState) -> SceneState:
    """The same tissue state with the instrument lifted out of view."""
    return replace(
        scene, tip_position_m=np.array([0.0, 0.0, 0.5]), rcm_position_m=np.array([0.0, 0.0, 0.9])
    )


def test_a_press_under_a_clamp_leaves_the_clamp_alone() -> None:
    camera = SimCamera(Configuration.C, Material.M1, Tool.T1, 320, 180, seed=0)
    rest = render(camera, _tool_far_away(make_scene(tip_height_m=0.03)))
    pressed = render(
        camera, _tool_far_away(make_scene(contact_m=(0.055, 0.0), indentation_m=0.006))
    )
    clamp_u, clamp_v = (round(c) for c in camera.project(np.array([0.0625, 0.0, 0.003])))
    tissue_u, tissue_v = (round(c) for c in camera.project(np.array([0.048, 0.0, 0.0])))
    clamp = np.s_[clamp_v - 1 : clamp_v + 2, clamp_u - 1 : clamp_u + 2]
    tissue = np.s_[tissue_v - 1 : tissue_v + 2, tissue_u - 1 : tissue_u + 2]
    assert float(np.abs(pressed[clamp] - rest[clamp]).max()) <= 1.0
    assert float(np.abs(pressed[tissue] - rest[tissue]).mean()) > 3.0


def test_a_press_off_the_tissue_changes_nothing_but_the_noise() -> None:
    camera = SimCamera(Configuration.C, Material.M1, Tool.T1, 160, 90, seed=0)
    rest = render(camera, _tool_far_away(make_scene(tip_height_m=0.03)))
    off = render(camera, _tool_far_away(make_scene(contact_m=(0.2, 0.2), indentation_m=0.005)))
    assert np.array_equal(rest, off)


def test_per_frame_draws_are_standard_normal_flicker_and_uniform_offsets() -> None:
    from acquisition.sim.camera import _NOISE_MARGIN, frame_draws

    draws = [frame_draws(11, i) for i in range(20_000)]
    flicker = np.array([d[0] for d in draws])
    offsets = np.array([d[1:] for d in draws])
    assert abs(float(flicker.mean())) < 0.03 and abs(float(flicker.std()) - 1.0) < 0.03
    assert abs(float(np.mean(np.abs(flicker) > 1.96)) - 0.05) < 0.01  # normal tails
    assert offsets.min() == 0 and offsets.max() == _NOISE_MARGIN
    counts = np.bincount(offsets.ravel(), minlength=_NOISE_MARGIN + 1)
    assert counts.min() > 0.8 * counts.mean()
    assert abs(float(np.corrcoef(offsets[:, 0], offsets[:, 1])[0, 1])) < 0.03
    assert frame_draws(11, 5) == frame_draws(11, 5) != frame_draws(12, 5)
