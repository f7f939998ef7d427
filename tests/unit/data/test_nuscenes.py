"""nuScenes builder on a hand-built dataroot: known box, known action, GT trajectory, speed, collision GT, errors."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from autodrive_p3.config import ActionRule, CommandRule, KeyObjectRule
from autodrive_p3.data.common import DatasetError, Rules
from autodrive_p3.data.images import ImageError
from autodrive_p3.data.nuscenes import build_nuscenes
from autodrive_p3.data.occupancy import read_occupancy, write_occupancy
from autodrive_p3.frames import answer_to_navsim, global_to_local, local_to_global, navsim_to_answer
from tests.fixtures import nuscenes_tiny as fx

RULES = Rules(
    command=CommandRule(lateral_m=2.0, stop_distance_m=1.0),
    keyobjects=KeyObjectRule(
        max_distance_m=40,
        min_visibility=2,
        min_box_px=2,
        corridor_half_width_m=5.0,
        corridor_ahead_m=15.0,
        approach_gap_m=3.0,
        vru_distance_m=10.0,
        max_objects=6,
    ),
    action=ActionRule(stop_distance_m=1.0, turn_yaw_rad=0.35, lateral_m=2.0),
)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return fx.make_nuscenes(tmp_path_factory.mktemp("nus"))


@pytest.fixture(scope="module")
def build(root, tmp_path_factory):
    return build_nuscenes(root, fx.VERSION, "mini_train", tmp_path_factory.mktemp("frames"), RULES)


def _copy(root, tmp_path):
    dst = tmp_path / "root"
    shutil.copytree(root, dst)
    return dst


def test_one_sample_per_key_frame_with_full_history_and_future(build):
    # 14 key frames: frames 6 and 7 have 6 before and 6 after.
    assert [s.sample_id for s in build.samples] == ["s06", "s07"]
    assert [o["metric_ref"] for o in build.occupancy] == ["s06", "s07"]
    s = build.samples[0]
    assert s.split == "train" and s.scene == fx.SCENE and s.image_size == (448, 252)


def test_gt_future_and_history_are_lidar_origins_in_the_current_lidar_frame(build):
    # Ego drives straight along +x at 5 m/s; LIDAR_TOP looks right (x) / forward (y): 2.5 m of y per key frame.
    s = build.samples[0]
    np.testing.assert_allclose(s.future, [(0.0, 2.5 * k) for k in range(1, 7)], atol=1e-9)
    np.testing.assert_allclose(s.history, [(0.0, -2.5 * k) for k in range(6, 0, -1)], atol=1e-9)
    assert s.command == "straight"


def test_known_box_and_action(build):
    s = build.samples[0]
    lead = min(s.key_objects, key=lambda o: abs(o.distance - 14.06))
    # Lead car: 15 m ahead of the ego = 14.06 m from LIDAR_TOP (0.94 m ahead of the ego origin); near face 15 - 1.7
    # (camera) - 2 (half length) = 11.3 m from the camera, 2 m wide and 1.6 m tall, centred on the optical axis.
    # f = 80 px on 160x90, resized x2.8 to 448x252: x = 224 +- 2.8 * 80 * 1 / 11.3, y = 126 +- 2.8 * 80 * 0.8 / 11.3
    half_w, half_h = 2.8 * 80 * 1.0 / 11.3, 2.8 * 80 * 0.8 / 11.3
    assert lead.label == "car" and lead.action == "straight"
    assert lead.distance == pytest.approx(14.06)
    assert lead.bbox_2d == pytest.approx((224 - half_w, 126 - half_h, 224 + half_w, 126 + half_h))


def test_turning_and_parked_objects_get_their_actions_and_filters_apply(build):
    s = build.samples[0]
    by_distance = sorted(s.key_objects, key=lambda o: o.distance)
    actions = {round(o.distance): o.action for o in by_distance}
    parked = math.hypot(3.0, 10.0 - 0.94)
    turner = math.hypot(4.0, 25.0 - 0.94)
    assert actions == {round(parked): "stop", 14: "straight", round(turner): "left"}
    # far truck (80 m), visibility-1 pedestrian and the cone are not key objects
    assert {o.label for o in s.key_objects} == {"car"}


def test_speed_from_can_bus_and_fallback_from_ego_poses(root, tmp_path):
    nocan = _copy(root, tmp_path)
    shutil.rmtree(nocan / "can_bus")
    b = build_nuscenes(nocan, fx.VERSION, "mini_train", tmp_path / "f", RULES)
    assert b.samples[0].speed == pytest.approx(fx.EGO_SPEED)
    assert b.stats["nuscenes_speed_fallback"] == 2
    with_can = build_nuscenes(root, fx.VERSION, "mini_train", tmp_path / "g", RULES)
    assert with_can.samples[0].speed == pytest.approx(fx.CAN_SPEED)
    assert "nuscenes_speed_fallback" not in with_can.stats


def test_parallel_build_gives_the_same_samples(root, build, tmp_path):
    par = build_nuscenes(root, fx.VERSION, "mini_train", tmp_path / "p", RULES, workers=2)
    strip = [dataclasses.replace(s, frames=tuple(Path(f).name for f in s.frames)) for s in build.samples]
    assert [dataclasses.replace(s, frames=tuple(Path(f).name for f in s.frames)) for s in par.samples] == strip
    assert par.occupancy == build.occupancy and par.stats == build.stats


def test_frames_are_six_front_images_resized(build):
    from PIL import Image

    s = build.samples[1]
    assert len(s.frames) == 6 and s.frames[-1].endswith("sdc07.jpg") and s.frames[0].endswith("sdc02.jpg")
    assert Image.open(s.frames[-1]).size == (448, 252)


def test_collision_gt_boxes_in_the_current_lidar_frame(build, tmp_path):
    row = build.occupancy[0]
    assert row["valid"] == [True] * 6
    lead = [b for b in row["boxes"] if b["category"] == "vehicle.car" and abs(b["x"]) < 1e-6]
    assert [b["step"] for b in lead] == [1, 2, 3, 4, 5, 6]
    # The lead car keeps 15 m to the ego, i.e. 14.06 m ahead of the current LIDAR_TOP plus the ego's 2.5 m per step.
    assert [b["y"] for b in lead] == pytest.approx([14.06 + 2.5 * k for k in range(1, 7)])
    assert lead[0]["yaw"] == pytest.approx(math.pi / 2)  # heading forward = +y = 90 deg CCW from +x (right)
    assert (lead[0]["length"], lead[0]["width"]) == (4.0, 2.0)
    seen = {b["category"]: b["seen"] for b in row["boxes"]}
    assert seen["human.pedestrian.adult"] is False  # only ever annotated at visibility 1
    assert seen["vehicle.truck"] is True
    assert "movable_object.trafficcone" not in seen  # neither protocol rasterises cones
    write_occupancy(build.occupancy, tmp_path / "occ.parquet")
    assert read_occupancy(tmp_path / "occ.parquet") == build.occupancy


@pytest.mark.parametrize("table", ["sample", "sample_annotation", "calibrated_sensor"])
def test_missing_table_names_the_file(root, tmp_path, table):
    bad = _copy(root, tmp_path)
    (bad / fx.VERSION / f"{table}.json").unlink()
    with pytest.raises(DatasetError, match=rf"{table}\.json: table file not found"):
        build_nuscenes(bad, fx.VERSION, "mini_train", tmp_path / "f", RULES)


@pytest.mark.parametrize(
    ("content", "message"),
    [("[{", "not valid JSON"), ('{"token": "x"}', "expected a JSON list"), ('[{"name": "x"}]', "record 0 has no")],
)
def test_malformed_table_names_the_file(root, tmp_path, content, message):
    bad = _copy(root, tmp_path)
    (bad / fx.VERSION / "ego_pose.json").write_text(content)
    with pytest.raises(DatasetError, match=rf"ego_pose\.json: {message}"):
        build_nuscenes(bad, fx.VERSION, "mini_train", tmp_path / "f", RULES)


def test_dangling_reference_names_the_table(root, tmp_path):
    bad = _copy(root, tmp_path)
    path = bad / fx.VERSION / "ego_pose.json"
    poses = json.loads(path.read_text())
    path.write_text(json.dumps([p for p in poses if p["token"] != "ep03"]))
    with pytest.raises(DatasetError, match=r"ego_pose"):
        build_nuscenes(bad, fx.VERSION, "mini_train", tmp_path / "f", RULES)


@pytest.mark.parametrize("damage", ["missing", "corrupt"])
def test_missing_or_corrupt_image_names_the_file(root, tmp_path, damage):
    bad = _copy(root, tmp_path)
    img = bad / "samples" / "CAM_FRONT" / "s03.jpg"
    if damage == "missing":
        img.unlink()
    else:
        img.write_bytes(b"not a jpeg")
    with pytest.raises(ImageError, match=r"CAM_FRONT/s03\.jpg"):
        build_nuscenes(bad, fx.VERSION, "mini_train", tmp_path / "f", RULES)


def test_malformed_can_file_names_the_file(root, tmp_path):
    bad = _copy(root, tmp_path)
    (bad / "can_bus" / f"{fx.SCENE}_pose.json").write_text("[")
    with pytest.raises(DatasetError, match=r"scene-0061_pose\.json: not valid JSON"):
        build_nuscenes(bad, fx.VERSION, "mini_train", tmp_path / "f", RULES)


def test_split_without_scenes_is_an_error(root, tmp_path):
    with pytest.raises(DatasetError, match="no scene of split 'mini_val'"):
        build_nuscenes(root, fx.VERSION, "mini_val", tmp_path / "f", RULES)


@pytest.mark.parametrize("seed", range(3))
def test_answer_frame_round_trip(seed):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(8, 3)) * [20, 20, 1]
    origin = tuple(rng.normal(size=3) * [100, 100, 3])
    local = global_to_local(pts, origin)
    np.testing.assert_allclose(local_to_global(local, origin)[:, :2], pts[:, :2], atol=1e-9)
    np.testing.assert_allclose(answer_to_navsim(navsim_to_answer(local)), local, atol=1e-12)
    # answer frame: a point ahead (navsim +x) is +y, a point to the left (navsim +y) is -x
    np.testing.assert_allclose(navsim_to_answer(np.array([[1.0, 0.0], [0.0, 1.0]])), [[0.0, 1.0], [-1.0, 0.0]])
