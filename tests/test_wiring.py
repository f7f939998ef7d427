"""Wiring: dvc.yaml, params.yaml, stage modules and the library agree with each other."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import re
from pathlib import Path

import pytest
import yaml

from autodrive_p3.config import Params, load_params

ROOT = Path(__file__).resolve().parents[1]


DVC_FILES = ("dvc.yaml", "ablations/dvc.yaml")


def _dvc_stages() -> dict:
    """Every stage of both dvc.yaml files (a missing or stage-less file fails here instead of passing vacuously)."""
    out = {}
    for name in DVC_FILES:
        stages = yaml.safe_load((ROOT / name).read_text())["stages"]
        assert stages, f"{name} defines no stages"
        out.update({f"{name}:{k}": v for k, v in stages.items()})
    return out


def _expand(stage: dict) -> list[dict]:
    """A foreach stage's `do` body, else the stage itself."""
    return [stage["do"]] if "foreach" in stage else [stage]


def _flat_keys(d: dict, prefix: str = "") -> set[str]:
    keys = set()
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else k
        keys.add(key)
        if isinstance(v, dict):
            keys |= _flat_keys(v, key)
    return keys


def test_params_keys_named_in_dvc_yaml_exist():
    params = _flat_keys(yaml.safe_load((ROOT / "params.yaml").read_text()))
    for name, stage in _dvc_stages().items():
        for body in _expand(stage):
            for entry in body.get("params", []):
                keys = [entry] if isinstance(entry, str) else [k for v in entry.values() for k in (v or [])]
                for key in keys:
                    assert key in params, f"dvc.yaml stage {name}: params key {key!r} not in params.yaml"


def test_interpolations_in_dvc_yaml_resolve():
    params = _flat_keys(yaml.safe_load((ROOT / "params.yaml").read_text()))
    refs = [r for name in DVC_FILES for r in re.findall(r"\$\{([^}]+)\}", (ROOT / name).read_text())]
    assert refs, "dvc.yaml interpolates no params (paths live in params.yaml)"
    for ref in refs:
        if ref.startswith("item"):
            continue
        assert ref.strip() in params, f"dvc.yaml interpolates ${{{ref}}} which params.yaml does not define"


def test_every_cmd_module_exists_and_has_main():
    for name, stage in _dvc_stages().items():
        for body in _expand(stage):
            m = re.search(r"python -m (?:autodrive_p3\.launch )?(stages\.\w+)", body["cmd"])
            assert m, f"dvc.yaml stage {name}: cmd should be `python -m [autodrive_p3.launch] stages.<name>`"
            module = importlib.import_module(m.group(1))
            assert callable(getattr(module, "main", None)), f"{m.group(1)} has no main()"
            src = Path(module.__file__).relative_to(ROOT).as_posix()
            assert src in body.get("deps", []), f"dvc.yaml stage {name}: its own source {src} is not in deps"


def test_every_launched_stage_closes_its_process_group():
    """A stage run through ``autodrive_p3.launch`` (it may be a multi-process launch) calls
    ``close_process_group()`` in a ``finally`` around its entry point: a rank left to end its group at interpreter
    teardown aborted once in three two-rank ZeRO-3 runs."""
    launched = {
        m.group(1)
        for stage in _dvc_stages().values()
        for body in _expand(stage)
        if (m := re.search(r"python -m autodrive_p3\.launch (stages\.\w+)", body["cmd"]))
    }
    assert launched >= {"stages.sft", "stages.grpo"}
    for module in sorted(launched):
        tree = ast.parse((ROOT / (module.replace(".", "/") + ".py")).read_text())
        entry = next(n for n in tree.body if isinstance(n, ast.If) and "__main__" in ast.unparse(n.test))
        finals = [s for n in ast.walk(entry) if isinstance(n, ast.Try) for s in n.finalbody]
        assert any("close_process_group()" in ast.unparse(s) for s in finals), (
            f"{module}: its __main__ block does not call close_process_group() in a finally"
        )


def test_params_load_into_every_section():
    params = load_params(ROOT / "params.yaml")
    for f in dataclasses.fields(Params):
        assert dataclasses.is_dataclass(getattr(params, f.name))


@pytest.mark.parametrize("package", ["src/autodrive_p3"])
def test_library_never_imports_stages_or_flows(package):
    for path in (ROOT / package).rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                assert n.split(".")[0] not in {"stages", "flows"}, f"{path} imports {n}"


def test_stage_modules_are_short():
    paths = sorted((ROOT / "stages").glob("*.py"))
    assert len(paths) > 1, "no stage modules found"
    for path in paths:
        assert len(path.read_text().splitlines()) <= 250, f"{path} is long; move logic into the library"


def test_packaged_defaults_are_the_repository_params():
    from autodrive_p3.config import PACKAGED_PARAMS

    assert PACKAGED_PARAMS.read_text() == (ROOT / "params.yaml").read_text(), (
        "the CLI's packaged defaults drifted: cp params.yaml src/autodrive_p3/params.default.yaml"
    )


def test_every_output_survives_a_failed_run():
    """`dvc checkout` after a failed `dvc repro` restores the last good outputs, metrics included (P3-13).

    DVC removes a stage's outputs before running it unless they are ``persist``, and ``dvc checkout`` restores
    only cached ones: an output DVC does not cache (the git-tracked headline metrics, the dataset report, the
    checkpoints) must be ``persist`` (its writer replaces it atomically when the stage succeeds), or a failed run
    loses it for good. tests/stages/test_evaluate_dvc.py checks it under real DVC."""
    lost = []
    for name, stage in _dvc_stages().items():
        for body in _expand(stage):
            for kind in ("outs", "metrics", "plots"):
                for out in body.get(kind, []):
                    path, opts = next(iter(out.items())) if isinstance(out, dict) else (out, {})
                    if opts.get("cache", True) is False and not opts.get("persist", False):
                        lost.append(f"{name} {kind} {path}")
    assert not lost, f"uncached and not persist: a failed run deletes them and dvc checkout cannot restore: {lost}"


def test_bare_dvc_status_lists_only_the_declared_ablations(tmp_path):
    """A bare `dvc status` lists every stage of every dvc.yaml that has not run (DVC 3.67): the on-demand
    ablations are declared only when `ablations.run` lists them, so after `dvc repro` it is clean (P3-11; the e2e
    test runs the repro). Checked on a fresh copy, before anything ran: only the root stages are listed."""
    import json
    import sys

    from tests.e2e.test_repro import fresh_repo

    repo = tmp_path / "repo"
    repo.mkdir()
    run = fresh_repo(repo)

    def listed() -> set[str]:
        status = run(sys.executable, "-m", "dvc", "status", "--json")
        assert status.returncode == 0, status.stderr[-2000:]
        return set(json.loads(status.stdout))

    stages = listed()
    assert {"world", "grpo", "evaluate"} <= stages
    assert not [s for s in stages if s.startswith("ablations/")], stages
    params = yaml.safe_load((repo / "params.yaml").read_text())
    params["ablations"]["run"] = ["no_kl"]
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    assert {s for s in listed() if s.startswith("ablations/")} == {"ablations/dvc.yaml:grpo@no_kl"}
    params["ablations"]["run"] = ["no_such_variant"]  # checked against the paper's list, naming the key
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    with pytest.raises(Exception, match=r"ablations\.run: 'no_such_variant' is not one of grpo\.ablations"):
        load_params(repo / "params.yaml")
