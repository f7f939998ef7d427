"""NAVSIM logs are safe plain pickles in OpenScene's layout, and every metric case follows p3-metric-case/1."""

from __future__ import annotations

import io
import json
import math
import pickle

import numpy as np
import pytest
from PIL import Image

from autodrive_p3.world.navsim_writer import token_frames

FRAME_KEYS = {
    "token", "frame_idx", "timestamp", "log_name", "log_token", "scene_name", "scene_token", "map_location",
    "roadblock_ids", "vehicle_name", "can_bus", "lidar_path", "lidar2ego_translation", "lidar2ego_rotation",
    "ego2global_translation", "ego2global_rotation", "ego_dynamic_state", "traffic_lights", "driving_command", "cams",
    "sample_prev", "sample_next", "ego2global", "lidar2ego", "lidar2global", "anns",
}  # fmt: skip
MAP_LAYERS = {"ROADBLOCK", "ROADBLOCK_CONNECTOR", "LANE", "LANE_CONNECTOR", "INTERSECTION", "CARPARK_AREA"}
OBJECT_TYPES = {"VEHICLE", "PEDESTRIAN", "BICYCLE", "TRAFFIC_CONE", "BARRIER", "CZONE_SIGN", "GENERIC_OBJECT"}


class SafeUnpickler(pickle.Unpickler):
    """What a restricted reader allows: plain containers and numpy arrays, nothing else."""

    ALLOWED = {("numpy.core.multiarray", "_reconstruct"), ("numpy", "ndarray"), ("numpy", "dtype")}

    def find_class(self, module, name):
        if (module, name) in self.ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refused {module}.{name}")


@pytest.fixture(scope="module")
def logs(tiny_world):
    root, _ = tiny_world
    out = {}
    for p in sorted((root / "navsim" / "navsim_logs").glob("*/*.pkl")):
        out[(p.parent.name, p.stem)] = SafeUnpickler(io.BytesIO(p.read_bytes())).load()
    return out


@pytest.fixture(scope="module")
def cases(tiny_world):
    root, _ = tiny_world
    return {
        p.stem: [json.loads(line) for line in p.read_text().splitlines()]
        for p in (root / "navsim" / "metric_cases").glob("*.jsonl")
    }


def test_logs_per_split_load_with_a_restricted_unpickler(logs):
    assert {split for split, _ in logs} == {"trainval", "test"}
    for frames in logs.values():
        assert isinstance(frames, list) and len(frames) == 14
        for f in frames:
            assert set(f) == FRAME_KEYS


def test_frame_contents_and_camera_blobs(logs, tiny_world):
    root, _ = tiny_world
    (split, _), frames = next(iter(logs.items()))
    f = frames[5]
    assert set(f["cams"]) == {"CAM_L0", "CAM_F0", "CAM_R0"}
    for cam in f["cams"].values():
        img = Image.open(root / "navsim" / "sensor_blobs" / split / cam["data_path"])
        assert img.size == (160, 90)
        assert cam["sensor2lidar_rotation"].shape == (3, 3) and cam["cam_intrinsic"].shape == (3, 3)
    assert f["driving_command"].shape == (4,) and f["driving_command"].sum() == 1
    assert len(f["ego_dynamic_state"]) == 4
    boxes = f["anns"]["gt_boxes"]
    assert boxes.shape == (len(f["anns"]["gt_names"]), 7) and len(f["anns"]["track_tokens"]) == len(boxes)
    assert set(f["anns"]["gt_names"]) <= {"vehicle", "pedestrian", "bicycle"}
    assert np.allclose(f["ego2global"][:3, 3], f["ego2global_translation"])
    assert f["sample_next"] == frames[6]["token"] and frames[0]["sample_prev"] is None


def _check_case(c: dict) -> None:
    """p3-metric-case/1 as the NAVSIM scorer issue (P3-08) specifies it."""
    assert c["schema"] == "p3-metric-case/1" and isinstance(c["token"], str)
    assert set(c["ego"]) >= {"x", "y", "heading", "vx", "vy", "ax", "ay", "tire_angle"}
    assert all(isinstance(v, float) and math.isfinite(v) for v in c["ego"].values())
    ids = set()
    for m in c["map"]:
        assert m["layer"] in MAP_LAYERS and isinstance(m["id"], str) and len(m["polygon"]) >= 3
        ids.add(m["id"])
    assert set(c["route_lane_ids"]) <= ids and c["route_lane_ids"]
    assert len(c["centerline"]) >= 2 and all(len(p) == 3 for p in c["centerline"])
    for o in c["objects"]:
        assert o["type"] in OBJECT_TYPES and min(o["length"], o["width"], o["height"]) > 0
        steps = [s[0] for s in o["states"]]
        assert (
            all(isinstance(s, int) for s in steps) and steps == sorted(set(steps)) and 0 <= steps[0] <= steps[-1] <= 50
        )
        assert all(len(s) == 6 for s in o["states"])
    for r in c["red_lights"]:
        assert r["lane_connector_id"] in c["route_lane_ids"] and all(0 <= s <= 40 for s in r["steps"])
    for key in ("pdm_reference", "human_trajectory"):
        assert np.asarray(c[key]).shape == (8, 3)
    times = [p[0] for p in c["past_human"]]
    assert all(len(p) == 8 for p in c["past_human"]) and times == sorted(times) and times[-1] == 0.0


def test_every_token_has_a_valid_metric_case(logs, cases):
    for (split, _), frames in logs.items():
        tokens = [frames[i]["token"] for i in token_frames(len(frames))]
        assert tokens and set(tokens) <= {c["token"] for c in cases[split]}
    for split_cases in cases.values():
        for c in split_cases:
            _check_case(c)


def test_human_trajectory_matches_the_logged_future(logs, cases):
    (split, _), frames = next(iter(logs.items()))
    i = token_frames(len(frames))[0]
    case = next(c for c in cases[split] if c["token"] == frames[i]["token"])
    x0, y0 = frames[i]["ego2global_translation"][:2]
    yaw0 = case["ego"]["heading"]
    x8, y8 = frames[i + 8]["ego2global_translation"][:2]
    fwd = math.cos(yaw0) * (x8 - x0) + math.sin(yaw0) * (y8 - y0)
    assert case["human_trajectory"][-1][0] == pytest.approx(fwd, abs=1e-3)


def test_reference_proposal_stays_on_route_and_moves_forward(cases):
    for c in (c for cs in cases.values() for c in cs):
        ref = np.asarray(c["pdm_reference"])
        assert np.all(np.diff(ref[:, 0]) >= -1e-6)  # lane following never reverses
        assert np.all(np.abs(ref[:, 1]) < 25.0)
