"""The official nuscenes-devkit loads the world's nuScenes output and sees what the simulator put there."""

from __future__ import annotations

import numpy as np
import pytest

from autodrive_p3.frames import quaternion_yaw
from autodrive_p3.world.nuscenes_writer import TABLES, scene_names, visibility_fraction


@pytest.fixture(scope="module")
def nusc(tiny_world, tiny_cfg):
    from nuscenes.nuscenes import NuScenes

    root, _ = tiny_world
    return NuScenes(tiny_cfg.version, str(root / "nuscenes"), verbose=False)


def test_all_thirteen_tables_written(tiny_world, tiny_cfg):
    root, _ = tiny_world
    assert sorted(p.stem for p in (root / "nuscenes" / tiny_cfg.version).glob("*.json")) == sorted(TABLES)


def test_devkit_loads_and_sample_data_boxes_are_in_sensor_frames(nusc):
    sample = nusc.sample[len(nusc.sample) // 2]
    assert set(sample["data"]) == {"CAM_FRONT", "LIDAR_TOP"}
    path, boxes, k = nusc.get_sample_data(sample["data"]["CAM_FRONT"])
    assert path.endswith(".jpg") and k.shape == (3, 3)
    assert all(b.center[2] > 0 for b in boxes)  # camera frame: every box the devkit keeps is in front (z > 0)
    _, lidar_boxes, _ = nusc.get_sample_data(sample["data"]["LIDAR_TOP"])
    assert len(lidar_boxes) == len(sample["anns"]) > 0


def test_lidar_top_is_rotated_minus_90_deg_like_real_nuscenes(nusc):
    cs = nusc.calibrated_sensor[[c["sensor_token"] for c in nusc.calibrated_sensor].index(
        next(s["token"] for s in nusc.sensor if s["channel"] == "LIDAR_TOP"))]  # fmt: skip
    assert np.allclose(cs["translation"], [0.94, 0.0, 1.84], atol=0.01)
    assert quaternion_yaw(cs["rotation"]) == pytest.approx(-np.pi / 2)


def test_ego_future_in_lidar_frame_goes_forward_along_plus_y(nusc):
    # The ego drives forward, so the next lidar origin lies ahead: y > 0, |x| small (x right, y forward).
    from pyquaternion import Quaternion

    s0 = nusc.sample[2]
    s1 = nusc.get("sample", s0["next"])
    sd0, sd1 = (nusc.get("sample_data", s["data"]["LIDAR_TOP"]) for s in (s0, s1))
    cs = nusc.get("calibrated_sensor", sd0["calibrated_sensor_token"])
    p0, p1 = nusc.get("ego_pose", sd0["ego_pose_token"]), nusc.get("ego_pose", sd1["ego_pose_token"])
    world = np.array(p1["translation"]) + Quaternion(p1["rotation"]).rotate(cs["translation"])
    ego0 = Quaternion(p0["rotation"]).inverse.rotate(world - np.array(p0["translation"]))
    lidar = Quaternion(cs["rotation"]).inverse.rotate(ego0 - np.array(cs["translation"]))
    assert lidar[1] >= 0.0 and abs(lidar[0]) < max(0.5, 0.3 * lidar[1])


def test_can_bus_and_prediction_helper(nusc, tiny_world):
    from nuscenes.can_bus.can_bus_api import NuScenesCanBus
    from nuscenes.prediction import PredictHelper

    root, _ = tiny_world
    can = NuScenesCanBus(dataroot=str(root / "nuscenes"))
    name = nusc.scene[0]["name"]
    pose = can.get_messages(name, "pose")
    assert len(pose) > 40 and {"utime", "pos", "orientation", "vel", "accel", "rotation_rate"} <= set(pose[0])
    assert 45 < 1e6 * (len(pose) - 1) / (pose[-1]["utime"] - pose[0]["utime"]) < 55  # 50 Hz
    assert {"value", "utime"} <= set(can.get_messages(name, "steeranglefeedback")[0])
    assert "vehicle_speed" in can.get_messages(name, "vehicle_monitor")[0]
    helper = PredictHelper(nusc)
    # An instance annotated over the whole scene has a 3 s future from its first annotation.
    inst = max(nusc.instance, key=lambda i: i["nbr_annotations"])
    first = nusc.get("sample_annotation", inst["first_annotation_token"])
    fut = helper.get_future_for_agent(inst["token"], first["sample_token"], 3, in_agent_frame=True)
    assert fut.shape == (6, 2)


def test_scene_names_follow_the_devkit_splits(nusc):
    from nuscenes.utils.splits import create_splits_scenes

    splits = create_splits_scenes(verbose=False)
    names = [s["name"] for s in nusc.scene]
    assert sum(n in splits["train"] for n in names) == 1 and sum(n in splits["val"] for n in names) == 1


def test_scene_names_avoid_can_blacklist_and_reach_paper_size():
    train, val = scene_names(700, 150)
    assert len(set(train)) == 700 and len(set(val)) == 150
    assert "scene-0161" not in scene_names(100, 0)[0]


def test_visibility_fraction_nearer_box_hides_farther():
    # Two cars straight ahead, one behind the other: the far one is hidden, the near one fully visible.
    centres = np.array([[10.0, 0.0], [20.0, 0.0], [0.0, 15.0]])
    dims = np.array([[4.5, 1.9], [4.5, 1.9], [4.5, 1.9]])
    vis = visibility_fraction(centres, dims, np.zeros(3))
    assert vis[0] == 1.0 and vis[1] == 0.0 and vis[2] == 1.0
