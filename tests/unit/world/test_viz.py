"""The visualisation commands read the written datasets back and draw boxes."""

from __future__ import annotations

import numpy as np
from PIL import Image
from typer.testing import CliRunner

from autodrive_p3.cli import app


def test_world_show_nuscenes_and_navsim(tiny_world, tiny_cfg, tmp_path):
    root, _ = tiny_world
    runner = CliRunner()
    out = tmp_path / "nus.png"
    res = runner.invoke(app, ["world", "show", "--root", str(root / "nuscenes"), "--version", tiny_cfg.version,
                              "--index", "3", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert Image.open(out).size == (2 * 160, 2 * 90)
    log = next((root / "navsim" / "navsim_logs" / "test").glob("*.pkl")).stem
    out2 = tmp_path / "nav.png"
    res = runner.invoke(app, ["world", "show-navsim", log, "--root", str(root / "navsim"), "--frame", "3",
                              "--out", str(out2)])  # fmt: skip
    assert res.exit_code == 0, res.output
    img = np.asarray(Image.open(out2).convert("RGB"))
    assert img.shape == (90, 3 * 160, 3)


def test_show_navsim_refuses_a_pickle_with_code(tmp_path):
    import pickle

    import pytest

    from autodrive_p3.world.viz import show_navsim

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    (tmp_path / "navsim_logs" / "test").mkdir(parents=True)
    (tmp_path / "navsim_logs" / "test" / "bad.pkl").write_bytes(pickle.dumps([Evil()]))
    with pytest.raises(ValueError, match="bad.pkl"):
        show_navsim(tmp_path, "test", "bad", 0, tmp_path / "x.png")
