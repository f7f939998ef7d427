"""A table of malformed dataset inputs: each is refused with a DatasetError naming the file, the record and the
field, and nothing is written outside the frames folder (tokens and paths are checked against their roots)."""

from __future__ import annotations

import json
import math
import pickle
import shutil

import pytest

from autodrive_p3.data.common import DatasetError
from autodrive_p3.data.navsim import build_navsim
from autodrive_p3.data.nuscenes import build_nuscenes
from tests.fixtures import navsim_tiny as nav_fx
from tests.fixtures import nuscenes_tiny as nus_fx
from tests.unit.data.test_navsim import RULES as NAV_RULES
from tests.unit.data.test_nuscenes import RULES as NUS_RULES


def _set(key, value):
    def edit(record):
        record[key] = value

    return edit


def _drop(key):
    return lambda record: record.pop(key)


# (table, token of the record, edit, message) -- one line per defect class.
NUSCENES = [
    ("sample_data", "sdc06", _drop("filename"), r"sample_data\.json: record 'sdc06': missing field 'filename'"),
    (
        "sample_data",
        "sdc06",
        _set("filename", "../../outside.jpg"),
        r"record 'sdc06'\.filename: .* leaves the dataset root",
    ),
    (
        "sample_data",
        "sdc06",
        _set("filename", "/etc/hostname"),
        r"record 'sdc06'\.filename: '/etc/hostname' is absolute",
    ),
    (
        "sample_data",
        "sdl06",
        _drop("ego_pose_token"),
        r"sample_data\.json: record 'sdl06': missing field 'ego_pose_token'",
    ),
    ("ego_pose", "ep03", _drop("translation"), r"ego_pose\.json: record 'ep03': missing field 'translation'"),
    (
        "ego_pose",
        "ep03",
        _set("translation", [math.nan, 0.0, 0.0]),
        r"ego_pose\.json: record 'ep03': field 'translation' must be 3 finite",
    ),
    (
        "ego_pose",
        "ep03",
        _set("rotation", [1.0, 0.0]),
        r"ego_pose\.json: record 'ep03': field 'rotation' must be 4 finite",
    ),
    ("ego_pose", "ep03", _set("translation", "north"), r"ego_pose\.json: record 'ep03': field 'translation'"),
    (
        "calibrated_sensor",
        "cs-cam",
        _set("translation", [0.0, math.inf, 1.0]),
        r"calibrated_sensor\.json: record 'cs-cam': field 'translation'",
    ),
    (
        "sample_annotation",
        None,
        _set("translation", [math.nan, 0.0, 0.0]),
        r"sample_annotation\.json: record '[^']+': field 'translation' must be 3 finite",
    ),
    ("sample_annotation", None, _drop("size"), r"sample_annotation\.json: record '[^']+': missing field 'size'"),
    (
        "sample_annotation",
        None,
        _drop("rotation"),
        r"sample_annotation\.json: record '[^']+': missing field 'rotation'",
    ),
]


@pytest.fixture(scope="module")
def nus_root(tmp_path_factory):
    return nus_fx.make_nuscenes(tmp_path_factory.mktemp("nus"))


@pytest.fixture(scope="module")
def nav_root(tmp_path_factory):
    return nav_fx.make_navsim(tmp_path_factory.mktemp("nav"))


@pytest.mark.parametrize(("table", "token", "edit", "message"), NUSCENES)
def test_malformed_nuscenes_record_names_file_record_and_field(nus_root, tmp_path, tally, table, token, edit, message):
    bad = tmp_path / "root"
    shutil.copytree(nus_root, bad)
    path = bad / nus_fx.VERSION / f"{table}.json"
    records = json.loads(path.read_text())
    target = next(r for r in records if token is None or r["token"] == token)
    edit(target)
    path.write_text(json.dumps(records))
    ok = False
    try:
        with pytest.raises(DatasetError, match=message):
            build_nuscenes(bad, nus_fx.VERSION, "mini_train", tmp_path / "out" / "frames", NUS_RULES)
        ok = not list((tmp_path / "out").glob("*.jpg"))
    finally:
        tally("dataset: nuScenes records", ok)
    assert ok


def _nav_edit(frames, k, path, value):
    target = frames[k]
    for key in path[:-1]:
        target = target[key]
    if value is _DROP:
        del target[path[-1]]
    else:
        target[path[-1]] = value


_DROP = object()
WHERE = rf"{nav_fx.LOG}\.pkl: frame 3"
NAVSIM = [
    (("token",), "../../escaped", rf"{WHERE}: token '\.\./\.\./escaped' is not a plain file name"),
    (("token",), "a/b", rf"{WHERE}: token 'a/b' is not a plain file name"),
    (
        ("cams", "CAM_F0", "data_path"),
        "/etc/hostname",
        rf"{WHERE}: cams\.CAM_F0\.data_path: '/etc/hostname' is absolute",
    ),
    (
        ("cams", "CAM_F0", "data_path"),
        "../../../../x.jpg",
        rf"{WHERE}: cams\.CAM_F0\.data_path: .* leaves the dataset root",
    ),
    (("ego2global_translation",), [math.nan, 0.0, 0.0], rf"{WHERE}: field 'ego2global_translation' must be 3 finite"),
    (("ego2global_translation",), "here", rf"{WHERE}: field 'ego2global_translation'"),
    (("ego2global_rotation",), _DROP, rf"{WHERE}: missing field 'ego2global_rotation'"),
    (("ego2global_rotation",), [1.0, math.inf, 0.0, 0.0], rf"{WHERE}: field 'ego2global_rotation' must be 4 finite"),
]


@pytest.mark.parametrize(("path", "value", "message"), NAVSIM)
def test_malformed_navsim_frame_names_file_frame_and_field(nav_root, tmp_path, tally, path, value, message):
    bad = tmp_path / "root"
    shutil.copytree(nav_root, bad)
    log = bad / "navsim_logs" / nav_fx.SPLIT / f"{nav_fx.LOG}.pkl"
    frames = pickle.loads(log.read_bytes())
    _nav_edit(frames, 3, path, value)
    log.write_bytes(pickle.dumps(frames))
    out = tmp_path / "out" / "frames"
    ok = False
    try:
        with pytest.raises(DatasetError, match=message):
            build_navsim(bad, nav_fx.SPLIT, out, NAV_RULES)
        ok = not list((tmp_path / "out").glob("*.jpg")) and not (tmp_path / "escaped.jpg").exists()
    finally:
        tally("dataset: NAVSIM frames", ok)
    assert ok
