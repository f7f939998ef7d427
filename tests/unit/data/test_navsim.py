"""NAVSIM builder on a hand-built log: stitched box, ego status, trajectories, command, metric cases, safe loading."""

from __future__ import annotations

import pickle
import shutil

import numpy as np
import pytest

from autodrive_p3.config import ActionRule, CommandRule, KeyObjectRule
from autodrive_p3.data.common import Rules
from autodrive_p3.data.images import ImageError
from autodrive_p3.data.navsim import (
    DatasetError,
    UnsafePickleError,
    build_navsim,
    crop_boxes,
    load_log,
)
from tests.fixtures import navsim_tiny as fx

RULES = Rules(
    command=CommandRule(lateral_m=2.0, stop_distance_m=1.0),
    keyobjects=KeyObjectRule(40, 2, 2, 2.0, 10.0, 3.0, 10.0, 6),
    action=ActionRule(stop_distance_m=1.0, turn_yaw_rad=0.35, lateral_m=2.0),
)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return fx.make_navsim(tmp_path_factory.mktemp("nav"))


@pytest.fixture(scope="module")
def build(root, tmp_path_factory):
    return build_navsim(root, fx.SPLIT, tmp_path_factory.mktemp("frames"), RULES)


def test_one_sample_per_frame_with_4_history_and_8_future(build):
    # 14 frames: current frames 3..5 have 3 before and 8 after.
    assert [s.sample_id for s in build.samples] == [fx.token(k) for k in (3, 4, 5)]
    assert [s.metric_ref for s in build.samples] == [s.sample_id for s in build.samples]


def test_ego_status_trajectories_and_command(build):
    s = build.samples[0]
    assert s.ego_status == (fx.EGO_SPEED, 0.1, 0.2, 0.0)
    assert s.speed == pytest.approx(np.hypot(fx.EGO_SPEED, 0.1))
    np.testing.assert_allclose(s.history, [(0, -7.5), (0, -5.0), (0, -2.5), (0, 0)], atol=1e-9)
    np.testing.assert_allclose(s.future, [(0, 2.5 * k) for k in range(1, 9)], atol=1e-9)
    assert s.future_heading == (0.0,) * 8
    assert s.command == "straight"


def test_known_stitched_box_and_action(build):
    (lead,) = build.samples[0].key_objects  # the barrier is not a P3 class
    # CAM_F0 at ego x = 2 m: near face of the car 15 - 2.25 - 2 = 10.75 m away, 2 m wide, 1.6 m tall, on the axis.
    # 192x108 crops: L0/R0 lose 42 columns each side (108 wide), F0 keeps 192 -> stitched 408 px -> x 672/408;
    # F0 starts at column 108 and loses no top rows.
    s = 672 / 408
    half_w, half_h = 100 * 1.0 / 10.75, 100 * 0.8 / 10.75
    expected = ((108 + 96 - half_w) * s, (54 - half_h) * s, (108 + 96 + half_w) * s, (54 + half_h) * s)
    assert lead.label == "car" and lead.action == "straight" and lead.distance == pytest.approx(15.0)
    assert lead.bbox_2d == pytest.approx(expected)


def test_frames_are_stitched_672x168(build):
    from PIL import Image

    s = build.samples[0]
    assert len(s.frames) == 4 and s.frames[-1].endswith(f"{fx.token(3)}.jpg")
    assert Image.open(s.frames[0]).size == (672, 168)


@pytest.mark.parametrize(
    ("size", "expected"),
    [
        ((1920, 1080), {"CAM_L0": (416, 28, 1504, 1052), "CAM_F0": (0, 0, 1920, 1024)}),  # the authors' crops
        ((960, 540), {"CAM_L0": (208, 14, 752, 526), "CAM_F0": (0, 0, 960, 512)}),  # half size: half the crops
    ],
)
def test_crops_scale_with_the_image(size, expected):
    crops = crop_boxes(*size)
    assert {k: crops[k] for k in expected} == expected


def test_metric_cases_select_samples(root, tmp_path):
    with_cases = tmp_path / "root"
    shutil.copytree(root, with_cases)
    fx.make_navsim(with_cases, cases=range(4, 6))
    b = build_navsim(with_cases, fx.SPLIT, tmp_path / "f", RULES)
    assert [s.sample_id for s in b.samples] == [fx.token(4), fx.token(5)]
    assert b.stats["navsim_skipped_no_metric_case"] == 1


class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


def test_restricted_unpickler_refuses_a_malicious_pickle(tmp_path):
    marker = tmp_path / "pwned"
    log = tmp_path / "evil.pkl"
    log.write_bytes(pickle.dumps([{"token": "x", "payload": _Evil(marker)}]))
    with pytest.raises(UnsafePickleError, match=r"evil\.pkl: refused to load global (posix|os)\.system"):
        load_log(log)
    assert not marker.exists()


@pytest.mark.parametrize("obj", [[{"a": np.arange(3), "b": (1, 2.0, "s", None, {1, 2})}], [{"x": np.float64(1.5)}]])
@pytest.mark.parametrize("protocol", [2, 4, 5])  # protocol 5 pickles arrays through numpy's _frombuffer
def test_restricted_unpickler_reads_builtins_and_numpy(tmp_path, obj, protocol):
    log = tmp_path / "ok.pkl"
    log.write_bytes(pickle.dumps(obj, protocol=protocol))
    out = load_log(log)
    assert out[0].keys() == obj[0].keys()
    np.testing.assert_array_equal(next(iter(out[0].values())), next(iter(obj[0].values())))


def test_restricted_unpickler_refuses_other_classes(tmp_path):
    import collections

    log = tmp_path / "cls.pkl"
    log.write_bytes(pickle.dumps([collections.OrderedDict(a=1)]))
    with pytest.raises(UnsafePickleError, match=r"collections\.OrderedDict"):
        load_log(log)


@pytest.mark.parametrize(
    ("content", "message"),
    [(b"garbage", "not a readable log pickle"), (pickle.dumps({"a": 1}), "expected a list of frame dicts")],
)
def test_malformed_log_names_the_file(tmp_path, content, message):
    log = tmp_path / "bad.pkl"
    log.write_bytes(content)
    with pytest.raises(DatasetError, match=rf"bad\.pkl: {message}"):
        load_log(log)


def test_missing_field_names_file_frame_and_field(root, tmp_path):
    bad = tmp_path / "root"
    shutil.copytree(root, bad)
    path = bad / "navsim_logs" / fx.SPLIT / f"{fx.LOG}.pkl"
    frames = pickle.loads(path.read_bytes())
    del frames[3]["ego_dynamic_state"]
    path.write_bytes(pickle.dumps(frames))
    with pytest.raises(DatasetError, match=rf"{fx.LOG}\.pkl: frame 3: missing field 'ego_dynamic_state'"):
        build_navsim(bad, fx.SPLIT, tmp_path / "f", RULES)


def test_stop_command_and_frames_without_annotations(root, tmp_path):
    still = tmp_path / "root"
    shutil.copytree(root, still)
    path = still / "navsim_logs" / fx.SPLIT / f"{fx.LOG}.pkl"
    frames = pickle.loads(path.read_bytes())
    for f in frames:
        f["ego2global_translation"] = np.array([100.0, 0.0, 0.0])  # parked: the one-hot says forward, ego stops
        del f["anns"]
    path.write_bytes(pickle.dumps(frames))
    b = build_navsim(still, fx.SPLIT, tmp_path / "f", RULES)
    assert {s.command for s in b.samples} == {"stop"}
    assert all(s.key_objects == () for s in b.samples) and b.stats["navsim_frames_without_anns"] == 3


def test_missing_image_names_the_file(root, tmp_path):
    bad = tmp_path / "root"
    shutil.copytree(root, bad)
    (bad / "sensor_blobs" / fx.SPLIT / fx.LOG / "CAM_R0" / "0002.jpg").unlink()
    with pytest.raises(ImageError, match=r"CAM_R0/0002\.jpg: image file not found"):
        build_navsim(bad, fx.SPLIT, tmp_path / "f", RULES)


def test_missing_log_folder_is_an_error(tmp_path):
    with pytest.raises(DatasetError, match=r"navsim_logs/test: no log pickles"):
        build_navsim(tmp_path, "test", tmp_path / "f", RULES)


def test_malformed_metric_cases_name_the_file(root, tmp_path):
    bad = tmp_path / "root"
    shutil.copytree(root, bad)
    (bad / "metric_cases").mkdir(exist_ok=True)
    (bad / "metric_cases" / f"{fx.SPLIT}.jsonl").write_text('{"token": "a"}\n{"no_token": 1}\n')
    with pytest.raises(DatasetError, match=rf"metric_cases/{fx.SPLIT}\.jsonl: line 2"):
        build_navsim(bad, fx.SPLIT, tmp_path / "f", RULES)
