"""NAVSIM PDM scorer: the dataset means of rows as the pipeline has them, EC missing on every frame or read back
from the JSON lines that pdms_batch writes (a NaN there is null) (docs/mutation.md, metrics/pdms.py)."""

from __future__ import annotations

import json
import math
import warnings

from autodrive_p3.metrics import pdms
from autodrive_p3.metrics.pdms_batch import to_json_line
from tests.unit.metrics.pdms_scenes import base_case, straight


def test_aggregate_of_rows_read_back_from_json():
    frames = [
        base_case(token="a", log_name="log", timestamp=0.0),
        base_case(token="b", x=5.0, log_name="log", timestamp=0.5),
    ]
    rows = pdms.score_dataset(frames, {"a": straight(10), "b": straight(10)})
    back = [json.loads(to_json_line(r)) for r in rows]
    assert back[0]["ec"] is None and back[1]["ec"] == 1.0  # "a" has no previous frame
    assert pdms.aggregate(back) == pdms.aggregate(rows) == {**dict.fromkeys(pdms.KEYS["v2"], 1.0), "ec": 1.0,
                                                            "n": 2.0, "n_rejected": 0.0}  # fmt: skip


def test_a_column_without_any_value_is_nan_and_quiet():
    # no frame has a previous one (no log_name): EC is NaN on every row; its mean is NaN, with no numpy warning
    rows = pdms.score_dataset([base_case(token="a"), base_case(token="b")], {"a": straight(10), "b": straight(10)})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        agg = pdms.aggregate(rows)
    assert math.isnan(agg["ec"]) and agg["score"] == 1.0 and agg["n"] == 2.0
