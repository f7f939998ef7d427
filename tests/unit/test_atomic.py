"""The one atomic-write helper: the target appears whole, a failed write keeps the old file and leaves no temp."""

from __future__ import annotations

import pytest

from autodrive_p3.atomic import atomic_path, write_bytes, write_text


def test_write_creates_folders_and_replaces(tmp_path):
    target = tmp_path / "a" / "b" / "out.json"
    write_text(target, "one")
    write_text(target, "two")
    write_bytes(tmp_path / "a" / "raw.bin", b"\x00\x01")
    assert target.read_text() == "two" and (tmp_path / "a" / "raw.bin").read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.json"]


def test_failed_write_keeps_the_old_file_and_no_temp(tmp_path):
    target = tmp_path / "out.json"
    write_text(target, "old")
    with pytest.raises(RuntimeError, match="disk full"), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("disk full")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]
