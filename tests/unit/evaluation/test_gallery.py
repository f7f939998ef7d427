"""The gallery page in a real headless Chromium (Debian's ``chromium``): one card per answer, sorted by error and
filtered by command and failure reason after its script ran, and a screenshot that is not blank.

Without chromium the browser tests skip, naming the package; under CI (``CI=true``) they fail instead: .ci/run
installs it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from autodrive_p3.answer import target_text
from autodrive_p3.cli import main
from autodrive_p3.data.store import write_samples
from tests.factories import make_samples

FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
CARD = re.compile(r'<div class="card"[^>]*>')


@pytest.fixture
def chromium():
    path = shutil.which("chromium")
    if path is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("chromium is not installed (CI must run it: .ci/run installs Debian's package)")
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    return path


@pytest.fixture
def page(tmp_path, monkeypatch):
    """A gallery of 6 nuScenes answers: 4 parsed at growing offsets, 1 unparsable, 1 trajectory only."""
    monkeypatch.chdir(tmp_path)
    samples = make_samples(tmp_path, "nuscenes", 6, "test")
    write_samples(samples, tmp_path / "samples.parquet")
    records = []
    for i, s in enumerate(samples):
        if i == 4:
            records.append({"sample_id": s.sample_id, "text": "I would drive on."})
        elif i == 5:
            records.append({"sample_id": s.sample_id, "planning": [list(p) for p in s.future]})
        else:
            moved = dataclasses.replace(s, future=[(x + 0.5 * (i + 1), y) for x, y in s.future])
            records.append({"sample_id": s.sample_id, "text": target_text(moved, "fast")})
    (tmp_path / "preds.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    argv = ["gallery", "--predictions", "preds.jsonl", "--samples", "samples.parquet", "--out", "g", "--root", "."]
    assert main(argv) == 0
    return tmp_path / "g" / "index.html", samples


def test_the_page_is_self_contained(page):
    index, samples = page
    text = index.read_text()
    assert len(CARD.findall(text)) == len(samples)
    assert "http://" not in text and "https://" not in text  # no network: every image and script is local
    srcs = re.findall(r'src="([^"]+)"', text)
    assert srcs and all((index.parent / s).is_file() for s in srcs)
    assert "I would drive on." in text and "missing_tag" in text  # the raw answer and the failure reason


def _dom(chromium, index, query, tmp_path):
    out = subprocess.run(
        [chromium, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom", f"{index.as_uri()}{query}"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    return [
        {k: v for k, v in re.findall(r'data-([a-z0-9]+)="([^"]*)"', tag)} | {"hidden": " hidden" in tag}
        for tag in CARD.findall(out.stdout)
    ]


def test_chromium_sorts_and_filters_the_cards(chromium, page, tmp_path):
    index, samples = page
    worst_first = _dom(chromium, index, "", tmp_path)
    assert len(worst_first) == len(samples) and not any(c["hidden"] for c in worst_first)
    l2 = [float(c["l2"]) for c in worst_first]
    assert l2 == sorted(l2, reverse=True) and l2[-1] == 0.0  # the trajectory-only record is the GT: error 0
    best_first = [float(c["l2"]) for c in _dom(chromium, index, "?sort=l2_asc", tmp_path)]
    assert best_first == sorted(l2)
    command = samples[0].command
    cards = _dom(chromium, index, f"?command={command}", tmp_path)
    assert {c["id"] for c in cards if not c["hidden"]} == {s.sample_id for s in samples if s.command == command}
    failed = _dom(chromium, index, "?failure=missing_tag", tmp_path)
    assert [c["id"] for c in failed if not c["hidden"]] == [samples[4].sample_id]


def test_chromium_screenshot_is_not_blank(chromium, page, tmp_path):
    index, _ = page
    shot = tmp_path / "shot.png"
    out = subprocess.run(
        [chromium, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1200,1400",
         f"--screenshot={shot}", index.as_uri()],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    pixels = np.asarray(Image.open(shot).convert("RGB"))
    assert pixels.shape[:2] == (1400, 1200)
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 100  # frames, boxes and drawings, not one colour
