"""Cameras project a known object to the expected box, and the rasteriser draws it there (and only there)."""

from __future__ import annotations

import numpy as np
import pytest

from autodrive_p3.world.camera import matrix_quaternion, navsim_rig, nuscenes_front, project_box
from autodrive_p3.world.render import Obj, StaticScene, render

EMPTY = StaticScene(np.zeros((0, 4, 2)), np.zeros((0, 3), np.uint8), [])
EGO = np.array([0.0, 0.0, 0.0])


def test_known_box_projects_to_the_hand_computed_pixels():
    cam = nuscenes_front(448, 252)
    f = 1266.4 / 1600 * 448
    # A 4 x 2 x 1.5 m car whose centre is 20 m in front of the lens (lens at x = 1.70, y = 0.016, z = 1.51).
    box = project_box(cam, EGO, (21.70, 0.016, 0.0, 4.0, 2.0, 1.5))
    # Near face at depth 18 m, far face at 22 m; sides at +-1 m; top 1.5 m, bottom 0 m.
    expected = (224 - f / 18, 126 + f * 0.01 / 22, 224 + f / 18, 126 + f * 1.51 / 18)
    assert box == pytest.approx(expected, abs=1e-6)


def test_box_behind_the_camera_or_outside_the_image_is_none():
    cam = nuscenes_front(448, 252)
    assert project_box(cam, EGO, (-10.0, 0.0, 0.0, 4.0, 2.0, 1.5)) is None  # behind
    assert project_box(cam, EGO, (10.0, 40.0, 0.0, 4.0, 2.0, 1.5)) is None  # far to the left, out of view


@pytest.mark.parametrize("cls", ["car", "bus", "truck", "bicycle", "motorcycle", "pedestrian"])
def test_rendered_object_changes_pixels_inside_its_box_only(cls):
    cam = nuscenes_front(448, 252)
    dims = {"car": (4.5, 1.9, 1.6), "bus": (11, 2.9, 3.4), "truck": (7.5, 2.6, 3.2), "bicycle": (1.8, 0.6, 1.7),
            "motorcycle": (2.1, 0.8, 1.5), "pedestrian": (0.6, 0.6, 1.75)}[cls]  # fmt: skip
    pose = (15.0, 0.0, 0.3)
    x1, y1, x2, y2 = (int(round(v)) for v in project_box(cam, EGO, (*pose, *dims)))
    bg = np.asarray(render(cam, EGO, EMPTY, []), dtype=int)
    img = np.asarray(render(cam, EGO, EMPTY, [Obj(cls, *pose, *dims, key="k")]), dtype=int)
    diff = np.abs(img - bg).sum(-1) > 0
    inside = diff[y1:y2, x1:x2]
    assert inside.mean() > 0.3  # the object covers a good part of its box
    outside = diff.copy()
    outside[max(0, y1 - 1) : y2 + 1, max(0, x1 - 1) : x2 + 1] = False
    assert not outside.any()  # and nothing outside it


def test_classes_look_different():
    cam = nuscenes_front(448, 252)
    imgs = {c: np.asarray(render(cam, EGO, EMPTY, [Obj(c, 12.0, 0.0, 0.0, 4.5, 2.0, 2.0, key="k")]), dtype=int)
            for c in ("car", "bus", "truck")}  # fmt: skip
    assert np.abs(imgs["car"] - imgs["bus"]).sum() > 0 and np.abs(imgs["bus"] - imgs["truck"]).sum() > 0


def test_nearer_object_occludes_farther_one():
    cam = nuscenes_front(448, 252)
    near = Obj("truck", 12.0, 0.0, 0.0, 7.5, 2.6, 3.2, key="a")
    far = Obj("car", 30.0, 0.0, 0.0, 4.5, 1.9, 1.6, key="b")
    x1, y1, x2, y2 = (int(v) for v in project_box(cam, EGO, (30.0, 0.0, 0.0, 4.5, 1.9, 1.6)))
    both = np.asarray(render(cam, EGO, EMPTY, [far, near]))  # input order must not matter
    only_near = np.asarray(render(cam, EGO, EMPTY, [near]))
    assert np.array_equal(both[y1 + 1 : y2 - 1, x1 + 1 : x2 - 1], only_near[y1 + 1 : y2 - 1, x1 + 1 : x2 - 1])


def test_navsim_rig_looks_left_front_right():
    rig = navsim_rig(480, 270)
    assert set(rig) == {"CAM_L0", "CAM_F0", "CAM_R0"}
    car_left = (5.0, 8.0, 0.0, 4.5, 1.9, 1.6)
    assert project_box(rig["CAM_L0"], EGO, car_left) is not None
    assert project_box(rig["CAM_R0"], EGO, car_left) is None


def test_matrix_quaternion_round_trip():
    from autodrive_p3.frames import quaternion_matrix

    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        assert np.allclose(quaternion_matrix(matrix_quaternion(quaternion_matrix(q))), quaternion_matrix(q))
