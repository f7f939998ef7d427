"""The promotion policy of the model registry: may a candidate replace the champion of its registered model?

A candidate is gated, on one benchmark's test split, against each *reference*: the current ``@champion`` (when
there is one) and each baseline of ``register.baselines``. Per reference, on the samples both answered:

* the primary metric (``register.primary[benchmark]``) must **win**: the 95 % percentile interval of the paired
  bootstrap of the per-sample improvement (:func:`autodrive_p3.evaluation.reproduction.paired_bootstrap`, the
  same machinery as the multi-seed study) has its lower bound above 0;
* every other metric of ``register.margins`` present on that benchmark may not get **worse** by more than its
  margin (mean over the paired samples, in the metric's own unit);
* and, once, the candidate's unparsable rate must be at most ``register.max_unparsable_rate``.

Per-sample values are :func:`autodrive_p3.evaluation.reproduction.collect_run` rows (their means are exactly the
evaluate stage's aggregates). Improvement is signed so that positive is better: ``reference - candidate`` for the
lower-is-better metrics (L2, collision, unparsable rate), ``candidate - reference`` otherwise.

Example:
    >>> rows = lambda xs: {str(i): {"stp3/l2_avg": x} for i, x in enumerate(xs)}
    >>> g = gate(rows([1.0, 1.0, 1.0]), rows([2.0, 2.5, 3.0]), "stp3/l2_avg", {}, n_boot=200)
    >>> g["passed"], g["checks"][0]["delta"]
    (True, 1.5)
"""

from __future__ import annotations

import math

from autodrive_p3.evaluation.reproduction import paired_bootstrap

LOWER_IS_BETTER = ("stp3/l2_avg", "stp3/collision_avg", "uniad/l2_avg", "uniad/collision_avg", "unparsable_rate")
HIGHER_IS_BETTER = ("pdms_v1", "epdms_v2", "perception", "prediction")
METRICS = LOWER_IS_BETTER + HIGHER_IS_BETTER


def check_policy(primary: dict[str, str], margins: dict[str, float], where: str = "params.yaml: register") -> None:
    """Every metric named by the policy is one this module knows the direction of."""
    for bench, m in primary.items():
        if m not in METRICS:
            raise ValueError(f"{where}.primary.{bench}: unknown metric {m!r} (known: {', '.join(METRICS)})")
    for m in margins:
        if m not in METRICS:
            raise ValueError(f"{where}.margins.{m}: unknown metric (known: {', '.join(METRICS)})")


def _signed(metric: str, x: float) -> float:
    return -x if metric in LOWER_IS_BETTER else x


def gate(
    candidate: dict[str, dict],
    reference: dict[str, dict],
    primary: str,
    margins: dict[str, float],
    n_boot: int = 2000,
    seed: int = 0,
) -> dict:
    """Gate ``candidate`` against ``reference`` (per-sample rows keyed by sample_id): ``{"passed", "checks"}``.

    Each check: ``metric, kind (win | margin), delta`` (mean improvement, positive = better), ``ci95`` (win) or
    ``margin``, ``passed``. Different sample sets cannot be paired: the gate fails with that reason.
    """
    if set(candidate) != set(reference):
        only = sorted(set(candidate) ^ set(reference))
        return {"passed": False, "reason": f"different test samples ({len(only)} unpaired, e.g. {only[0]!r})"}
    ids = sorted(candidate)
    checks = []
    for metric, kind in [(primary, "win"), *((m, "margin") for m in margins if m != primary)]:
        if not ids or metric not in candidate[ids[0]] or metric not in reference[ids[0]]:
            continue
        a = [_signed(metric, candidate[i][metric]) for i in ids]
        b = [_signed(metric, reference[i][metric]) for i in ids]
        if any(math.isnan(x) for x in a + b):
            continue  # a trajectory-only baseline has no perception score: nothing to compare
        boot = paired_bootstrap([a], [b], n_boot=n_boot, seed=seed)
        if kind == "win":
            checks.append({"metric": metric, "kind": kind, **_round(boot), "passed": boot["ci95"][0] > 0})
        else:
            ok = boot["mean"] >= -margins[metric]
            checks.append({"metric": metric, "kind": kind, **_round(boot), "margin": margins[metric], "passed": ok})
    if not any(c["kind"] == "win" for c in checks):
        return {"passed": False, "reason": f"primary metric {primary!r} missing from the rows", "checks": checks}
    return {"passed": all(c["passed"] for c in checks), "checks": checks}


def _round(boot: dict) -> dict:
    return {"delta": round(boot["mean"], 6), "ci95": [round(x, 6) for x in boot["ci95"]]}


def decide(
    candidate: dict[str, dict],
    references: dict[str, dict[str, dict]],
    primary: str,
    margins: dict[str, float],
    max_unparsable_rate: float,
    n_boot: int = 2000,
    seed: int = 0,
    advisory: tuple[str, ...] | list[str] = (),
) -> dict:
    """The decision for one candidate: ``{"passed", "gates": {reference: gate}, "unparsable_rate", "advisory"}``.

    ``references``: label (``champion``, a baseline name) -> per-sample rows. With none (a first run and no
    baselines configured) only the unparsable-rate gate applies. The gates of the labels in ``advisory`` are run
    and recorded (each with ``"blocking": False``) but do not decide (``register.baseline_gate: advisory``).
    """
    ids = sorted(candidate)
    unparsable = sum(candidate[i]["unparsable_rate"] for i in ids) / len(ids) if ids else 1.0
    gates = {
        label: {**gate(candidate, rows, primary, margins, n_boot, seed), "blocking": label not in advisory}
        for label, rows in references.items()
    }
    parsed_ok = unparsable <= max_unparsable_rate
    return {
        "passed": parsed_ok and all(g["passed"] for g in gates.values() if g["blocking"]),
        "unparsable_rate": {"value": round(unparsable, 6), "max": max_unparsable_rate, "passed": parsed_ok},
        "gates": gates,
        "advisory": sorted(label for label in gates if label in advisory),
    }


def by_sample(rows: list[dict], model: str, benchmark: str) -> dict[str, dict]:
    """``collect_run`` rows of one model and benchmark, keyed by sample_id, metric values only."""
    keep = set(METRICS)
    return {
        r["sample_id"]: {k: v for k, v in r.items() if k in keep}
        for r in rows
        if r["model"] == model and r["benchmark"] == benchmark
    }


def promote(client, name: str, version: str, policy, seed: int = 0, force: bool = False) -> dict:
    """``registry promote``: gate ``version`` against ``@champion`` on their stored per-sample evidence, then move
    the aliases (``force``: no gate). ``policy``: the ``register`` params section. Returns
    ``{"promoted", "aliases" (when promoted), "decision" (None when forced)}``."""
    from autodrive_p3.registry import RegistryError, aliases, get_version, load_json_artifact, set_champion

    mv = get_version(client, name, version)
    version = str(mv.version)
    champion = aliases(client, name).get("champion")
    if champion == version:
        raise RegistryError(f"{name}: version {version} is already the champion")
    decision = None
    if not force:

        def evidence(v) -> dict:
            uri = v.tags.get("p3.per_sample")
            if uri is None:
                raise RegistryError(f"{name}: version {v.version} has no per-sample evidence (tag p3.per_sample: "
                                    "not registered by the register stage); promote it with --force")  # fmt: skip
            return load_json_artifact(client, uri)

        bench = mv.tags.get("p3.benchmark", "")
        if bench not in policy.primary:
            raise RegistryError(f"{name}: version {version}: benchmark tag {bench!r} has no register.primary metric")
        refs = {"champion": evidence(client.get_model_version(name, champion))} if champion else {}
        decision = decide(
            evidence(mv), refs, policy.primary[bench], policy.margins, policy.max_unparsable_rate, policy.n_boot, seed
        )
        decision["champion_before"] = champion
        if not decision["passed"]:
            return {"promoted": False, "decision": decision}
    moves = set_champion(client, name, version)
    client.set_model_version_tag(name, version, "p3.promoted_by", "cli --force" if force else "cli")
    return {"promoted": True, "aliases": moves, "decision": decision}
