"""Infra files are valid: the vLLM environment pins, its serve script, the profiles."""

from __future__ import annotations

import re
import subprocess

from packaging.version import Version


def test_vllm_requirements_pin_a_version_trl_supports(repo_root):
    text = (repo_root / "infra/vllm/requirements.txt").read_text()
    pins = dict(re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)$", text, flags=re.M))
    assert "vllm" in pins and "trl" in pins, "vLLM env must pin vllm and trl exactly"
    # TRL 1.20's import_utils accepts vLLM 0.23.0 <= v < 0.36.0.
    assert Version("0.23.0") <= Version(pins["vllm"]) < Version("0.36.0")
    lock = (repo_root / "requirements/lock.txt").read_text()
    assert f"trl=={pins['trl']}" in lock, "the vLLM env's trl must match the training env (weight-sync protocol)"
    assert "vllm" not in lock.lower(), "vLLM must never enter the training environment"


def test_serve_script_parses_and_binds_loopback(repo_root):
    script = repo_root / "infra/vllm/serve.sh"
    subprocess.run(["bash", "-n", str(script)], check=True)
    assert "VLLM_HOST:-127.0.0.1" in script.read_text()
    bad = subprocess.run(["bash", str(script), "nonsense", "x"], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown mode" in bad.stderr
