"""register: every evaluated model becomes a version of its benchmark's registered model; gates move the aliases.

For each benchmark of ``evaluate.benchmarks`` and each model folder of ``evaluate.models`` (not the baselines,
not ``register.skip``) and each mode evaluate scored it in (``<model>``, ``<model>@<mode>``), the folder is a
version of ``<tracking.registered_model>-<benchmark>-<mode>`` (one version per distinct folder content: a rerun
with the same weights reuses it). Its source is the ``model``
artifact of the training run that logged this very folder (``sft``, ``grpo-<variant>``: matched by file names and
sizes), else the folder is logged by this stage's run. Tags: git commit, dvc.lock sha256, params hash, DVC
experiment name, source run, evaluate run, the evaluation metrics, the per-sample evidence (an artifact).

The promotion policy (``params.yaml: register``, :mod:`autodrive_p3.evaluation.promotion`) gates it against the
current ``@champion`` and the baselines of ``register.baselines`` (their per-sample scores from the same evaluate
run; ``register.baseline_gate``: required, or advisory = recorded, not deciding): pass -> ``champion`` (the old
one becomes ``previous``), fail -> ``challenger``. The evaluate run is tagged
``p3.registered/<model>/<benchmark> = <name>/<version>``.

Reads:  reports/evaluate/metrics.json, reports/evaluate/<model>/<benchmark>/predictions.parquet, the test
        samples (+ nuScenes occupancy), ${common.models_dir}/<model>, the MLflow store
Writes: reports/register/decision.json (the decisions and their evidence), reports/register/metrics.json;
        registry versions and aliases; an MLflow run ``register`` (decision.json as an artifact)
Run:    python -m stages.register
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from pathlib import Path

from autodrive_p3.atomic import write_text
from autodrive_p3.config import Params, load_params, to_dict
from autodrive_p3.evaluation.baselines import BASELINES
from autodrive_p3.evaluation.promotion import by_sample, check_policy, decide
from autodrive_p3.evaluation.reproduction import collect_run
from autodrive_p3.policy.trained_mode import model_modes, scored_entry
from autodrive_p3.registry import (
    SHA_TAG,
    aliases,
    ensure_model,
    find_version,
    folder_sha256,
    is_registry_uri,
    load_json_artifact,
    registered_name,
    set_challenger,
    set_champion,
)
from autodrive_p3.tracking import provenance, start_run, write_metrics


def find_training_run(client, experiment_id: str, model: str, folder: Path) -> str | None:
    """The newest finished run named after ``model`` (``grpo/p3`` -> ``grpo-p3``) whose ``model`` artifact holds
    exactly ``folder``'s files (names and sizes)."""
    local = {f.name: f.stat().st_size for f in folder.iterdir() if f.is_file()}
    name = model.replace("/", "-")
    runs = client.search_runs(
        [experiment_id], f"attributes.run_name = '{name}' and attributes.status = 'FINISHED'", max_results=20,
        order_by=["start_time DESC"],
    )  # fmt: skip
    for run in runs:
        logged = {Path(a.path).name: a.file_size for a in client.list_artifacts(run.info.run_id, "model")}
        if logged == local:
            return run.info.run_id
    return None


def find_evaluate_run(
    client, experiment_id: str, evaluated: dict, primary: dict[str, str], entries: list[str]
) -> str | None:
    """The newest finished ``evaluate`` run whose logged primary metrics of ``entries`` are those of
    ``metrics.json`` (evaluate logs ``<model>@<mode>`` as ``<model>:<mode>``: MLflow names allow no ``@``)."""
    want = {
        f"{m.replace('@', ':')}/{b}/{k}": per[b][k]
        for m, per in ((m, evaluated[m]) for m in entries)
        for b, k in primary.items()
        if isinstance(per.get(b), dict) and per[b].get(k) is not None
    }
    runs = client.search_runs(
        [experiment_id], "attributes.run_name = 'evaluate' and attributes.status = 'FINISHED'", max_results=10,
        order_by=["start_time DESC"],
    )  # fmt: skip
    for run in runs:
        got = run.data.metrics
        if want and all(k in got and math.isclose(got[k], v, rel_tol=1e-9, abs_tol=1e-12) for k, v in want.items()):
            return run.info.run_id
    return None


def params_hash(params: Params) -> str:
    return hashlib.sha256(json.dumps(to_dict(params), sort_keys=True, default=str).encode()).hexdigest()


def main(params: Params) -> dict[str, float]:
    cfg, common, ev = params.register, params.common, params.evaluate
    check_policy(cfg.primary, cfg.margins)
    for b in cfg.baselines:
        if b not in BASELINES:
            raise ValueError(f"params.yaml: register.baselines: {b!r} is not a baseline (known: {sorted(BASELINES)})")
        if b not in ev.models and cfg.baseline_gate == "required":
            raise ValueError(f"params.yaml: register.baselines: {b!r} is required (register.baseline_gate) but not "
                             f"in evaluate.models {list(ev.models)}")  # fmt: skip
    # advisory gates against a baseline this run did not evaluate (a narrowed evaluate.models) are left out, said so
    baselines = [b for b in cfg.baselines if b in ev.models]
    for bench in ev.benchmarks:
        if bench not in cfg.primary:
            raise ValueError(f"params.yaml: register.primary: no metric for the evaluated benchmark {bench!r}")
    reports = Path(common.reports_dir)
    metrics_file = reports / "evaluate" / "metrics.json"
    evaluated = json.loads(metrics_file.read_text())
    candidates = [m for m in ev.models if m not in BASELINES and m not in cfg.skip and not is_registry_uri(m)]
    # every (model, mode) evaluate scored, as it names them: <model> (first mode), <model>@<mode> (each further)
    folders = {m: None if m in BASELINES else Path(common.models_dir) / m for m in ev.models if not is_registry_uri(m)}
    modes = model_modes(params, folders)
    entries_of = {m: {mode: scored_entry(m, modes[m], mode) for mode in modes[m]} for m in candidates}
    for m, per in entries_of.items():
        for entry in per.values():
            if entry not in evaluated:
                raise ValueError(
                    f"{metrics_file}: no results for {entry!r} (evaluate.models lists {m!r}; rerun evaluate)"
                )
    scored = [e for per in entries_of.values() for e in per.values()]
    rows = collect_run(reports, common.data_dir, [*scored, *baselines])
    out = reports / "register"
    out.mkdir(parents=True, exist_ok=True)
    not_evaluated = [b for b in cfg.baselines if b not in baselines]
    result: dict = {"policy": to_dict(cfg), "registered_models": {}, "baselines_not_evaluated": not_evaluated}
    counts = {"versions_created": 0, "promoted": 0, "challengers": 0}
    logged = {"register": to_dict(cfg), "evaluate": {"models": ev.models}}
    with start_run(params.tracking, "register", logged) as t, tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        client, experiment = t.client, t.run.info.experiment_id
        eval_run = find_evaluate_run(client, experiment, evaluated, cfg.primary, scored)
        shared = {
            **provenance(),
            "p3.params_sha256": params_hash(params),
            "p3.dvc_experiment": os.environ.get("DVC_EXP_NAME", ""),
            "p3.register_run": t.run_id,
            "p3.evaluate_run": eval_run or "",
        }
        sources: dict[str, tuple[str, str]] = {}  # model -> (source URI, run id)
        for model in candidates:
            folder = Path(common.models_dir) / model
            run = find_training_run(client, experiment, model, folder)
            if run is None:  # e.g. a folder pulled from the DVC cache into a fresh store: this run keeps a copy
                t.log_artifact(folder, f"models/{model}")
                sources[model] = (f"runs:/{t.run_id}/models/{model}", t.run_id)
            else:
                sources[model] = (f"runs:/{run}/model", run)
        hashes = {m: folder_sha256(Path(common.models_dir) / m) for m in candidates}
        all_modes = [m for m in ev.modes if any(m in per for per in entries_of.values())]
        for bench, mode in [(b, m) for b in ev.benchmarks for m in all_modes]:
            name = registered_name(params.tracking.registered_model, bench, mode)
            ensure_model(client, name)
            entries, here = [], {}  # here: version -> this run's per-sample rows
            for model in [c for c in candidates if mode in entries_of[c]]:
                scored_as = entries_of[model][mode]  # its name in the evaluate outputs
                cand = by_sample(rows, scored_as, bench)
                evidence = scratch / f"{model.replace('/', '__')}.json"
                evidence.write_text(json.dumps(cand, sort_keys=True))
                t.log_artifact(evidence, f"evidence/{name}")
                tags = {
                    **shared,
                    "p3.model": model,
                    "p3.benchmark": bench,
                    "p3.mode": mode,
                    "p3.source_run": sources[model][1],
                    "p3.per_sample": f"runs:/{t.run_id}/evidence/{name}/{evidence.name}",
                    **{f"metric.{k}": str(v) for k, v in evaluated[scored_as][bench].items() if v is not None},
                }
                mv = find_version(client, name, hashes[model])
                created = mv is None
                if created:
                    mv = client.create_model_version(
                        name, sources[model][0], run_id=sources[model][1], tags={SHA_TAG: hashes[model], **tags}
                    )
                    counts["versions_created"] += 1
                else:
                    for k, v in tags.items():
                        client.set_model_version_tag(name, mv.version, k, v)
                version = str(mv.version)
                here[version] = cand
                if eval_run:
                    # MLflow tag keys allow no "@": sft@detailed -> sft:detailed, as evaluate's metric names
                    key = f"p3.registered/{scored_as.replace('@', ':')}/{bench}"
                    client.set_tag(eval_run, key, f"{name}/{version}")
                entry = {"model": model, "version": version, "created": created, "source": sources[model][0]}
                champion = aliases(client, name).get("champion")
                if champion == version:
                    entries.append({**entry, "outcome": "champion (unchanged)"})
                    continue
                refs = {b: by_sample(rows, b, bench) for b in baselines}
                if champion is not None:
                    refs["champion"] = here.get(champion) or load_json_artifact(
                        client, client.get_model_version(name, champion).tags["p3.per_sample"]
                    )
                gates = (cfg.primary[bench], cfg.margins, cfg.max_unparsable_rate, cfg.n_boot, common.seed)
                advisory = cfg.baselines if cfg.baseline_gate == "advisory" else ()
                d = decide(cand, refs, *gates, advisory=advisory)
                d["champion_before"] = champion
                if d["passed"]:
                    d["aliases"] = set_champion(client, name, version)
                    counts["promoted"] += 1
                else:
                    set_challenger(client, name, version)
                    counts["challengers"] += 1
                client.set_model_version_tag(name, version, "p3.gate", "passed" if d["passed"] else "failed")
                entries.append({**entry, "outcome": "promoted" if d["passed"] else "challenger", "decision": d})
            result["registered_models"][name] = {
                "benchmark": bench,
                "candidates": entries,
                "aliases": aliases(client, name),
            }
        write_text(out / "decision.json", json.dumps(result, indent=2, sort_keys=True) + "\n")
        t.log_artifact(out / "decision.json")
        t.log_metrics({k: float(v) for k, v in counts.items()})
        write_metrics(out / "metrics.json", counts)
    return {k: float(v) for k, v in counts.items()}


if __name__ == "__main__":
    main(load_params())
