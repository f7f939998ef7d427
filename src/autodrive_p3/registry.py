"""The MLflow model registry: registered names, versions, aliases, and the one resolver of a model reference.

A trained policy is a version of one registered model per benchmark and prompt mode (``<prefix>-<benchmark>-
<mode>``, e.g. ``autodrive-p3-nuscenes-fast``; prefix ``tracking.registered_model``). Three aliases carry the
promotion state (``stages/register.py`` applies the policy of ``params.yaml: register``):

* ``champion``: the version that passed the gates last (or was promoted by hand);
* ``previous``: the champion it replaced (``rollback`` moves ``champion`` back to it);
* ``challenger``: the newest version that failed the gates.

:func:`resolve_model` is the one place a model reference becomes a local folder: a folder name under
``models_dir`` (``sft``, ``grpo/p3``) stays a folder; ``models:/<name>@<alias>`` or ``models:/<name>/<version>``
is looked up in the registry and its files are downloaded once into ``<models_dir>/.registry/<name>/v<version>``
(versions are immutable, so the copy is reused). The evaluate stage, both generation backends, the CLI and
``infra/vllm/serve.sh`` call it.

Example:
    >>> parse_uri("models:/autodrive-p3-nuscenes-fast@champion")
    ('autodrive-p3-nuscenes-fast', 'champion', None)
    >>> parse_uri("models:/autodrive-p3-nuscenes-fast/3")
    ('autodrive-p3-nuscenes-fast', None, '3')
    >>> registered_name("autodrive-p3", "navsim", "fast")
    'autodrive-p3-navsim-fast'
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from autodrive_p3.tracking import resolve_uri, store_lock

MODELS_URI = "models:/"
ALIASES = ("champion", "previous", "challenger")
SHA_TAG = "p3.model_sha256"  # content hash of the model folder: one version per distinct folder


class RegistryError(ValueError):
    """A registry reference that does not resolve; the message names the model, version or alias."""


def registered_name(prefix: str, benchmark: str, mode: str) -> str:
    """The registered model of one benchmark and prompt mode."""
    return f"{prefix}-{benchmark}-{mode}"


def is_registry_uri(ref: str) -> bool:
    return str(ref).startswith(MODELS_URI)


def parse_uri(ref: str) -> tuple[str, str | None, str | None]:
    """``models:/<name>@<alias>`` -> (name, alias, None); ``models:/<name>/<version>`` -> (name, None, version)."""
    if not is_registry_uri(ref):
        raise RegistryError(f"{ref!r}: not a registry reference (models:/<name>@<alias> or models:/<name>/<version>)")
    body = ref[len(MODELS_URI) :]
    if "@" in body:
        name, alias = body.split("@", 1)
        if name and alias and "/" not in alias:
            return name, alias, None
    elif "/" in body:
        name, version = body.rsplit("/", 1)
        if name and version.isdigit():
            return name, None, version
    raise RegistryError(f"{ref!r}: expected models:/<name>@<alias> or models:/<name>/<version>")


def connect(uri: str):
    """An ``MlflowClient`` of the store ``uri`` (``MLFLOW_TRACKING_URI`` wins; relative sqlite paths resolved)."""
    import mlflow

    uri = resolve_uri(uri)
    with store_lock(uri):  # the first client of a fresh sqlite store creates its tables
        return mlflow.MlflowClient(uri, registry_uri=uri)


def _missing(e: Exception) -> bool:
    return getattr(e, "error_code", "") == "RESOURCE_DOES_NOT_EXIST" or "not found" in str(e).lower()


def get_model(client, name: str):
    """The registered model ``name``; an unknown name raises with the names that exist."""
    from mlflow.exceptions import MlflowException

    try:
        return client.get_registered_model(name)
    except MlflowException as e:
        if not _missing(e):
            raise
        known = sorted(m.name for m in client.search_registered_models())
        raise RegistryError(f"registered model {name!r} not found (known: {', '.join(known) or 'none'})") from None


def get_version(client, name: str, ref: str):
    """Version ``ref`` of ``name``: a number (``"3"``) or an alias (``"@champion"`` / ``"champion"``)."""
    from mlflow.exceptions import MlflowException

    model = get_model(client, name)
    ref = str(ref)
    if ref.isdigit():
        try:
            return client.get_model_version(name, ref)
        except MlflowException as e:
            if not _missing(e):
                raise
            have = sorted(int(v.version) for v in client.search_model_versions(f"name='{name}'"))
            raise RegistryError(f"{name}: version {ref} does not exist (versions: {have or 'none'})") from None
    alias = ref.removeprefix("@")
    if alias not in model.aliases:
        if alias == "champion":
            raise RegistryError(f"{name}: no champion yet (run the register stage or `registry promote`)")
        raise RegistryError(f"{name}: no version has the alias {alias!r} (aliases: {dict(model.aliases) or 'none'})")
    return client.get_model_version(name, str(model.aliases[alias]))


@dataclass(frozen=True)
class ResolvedModel:
    """A model reference made local: ``path`` to load; ``name`` / ``version`` when it came from the registry;
    ``model``: the folder name it was trained as (``sft``, ``grpo/no_history``: decides its prompt inputs)."""

    path: Path
    model: str
    name: str | None = None
    version: str | None = None


def resolve_model(ref: str | Path, models_dir: str | Path, tracking_uri: str) -> ResolvedModel:
    """The one resolver: a folder under ``models_dir``, or a registry reference downloaded once (see module)."""
    ref = str(ref)
    if not is_registry_uri(ref):
        return ResolvedModel(Path(models_dir) / ref, ref)
    name, alias, number = parse_uri(ref)
    client = connect(tracking_uri)
    mv = get_version(client, name, number or alias)
    dst = Path(models_dir) / ".registry" / name / f"v{mv.version}"
    if not (dst / "config.json").is_file():
        import mlflow

        tmp = dst.with_name(f".{dst.name}.tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        uri = client.tracking_uri
        mlflow.artifacts.download_artifacts(artifact_uri=mv.source, dst_path=str(tmp), tracking_uri=uri)
        got = next((p for p in (tmp, *tmp.iterdir()) if (p / "config.json").is_file()), None)
        if got is None:
            raise RegistryError(f"{ref}: version {mv.version} ({mv.source}) holds no config.json")
        shutil.rmtree(dst, ignore_errors=True)
        got.rename(dst)
        shutil.rmtree(tmp, ignore_errors=True)
    return ResolvedModel(dst, mv.tags.get("p3.model", ref), name, str(mv.version))


def folder_sha256(path: str | Path) -> str:
    """sha256 over the sorted (relative path, file sha256) pairs of a folder: equal folders, equal hashes."""
    root = Path(path)
    h = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.is_file()):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def find_version(client, name: str, sha256: str):
    """The version of ``name`` registered from a folder with this content hash, or None."""
    found = client.search_model_versions(f"name='{name}' and tags.`{SHA_TAG}`='{sha256}'")
    return max(found, key=lambda v: int(v.version)) if found else None


def ensure_model(client, name: str) -> None:
    from mlflow.exceptions import MlflowException

    try:
        client.create_registered_model(name)
    except MlflowException as e:
        if getattr(e, "error_code", "") != "RESOURCE_ALREADY_EXISTS" and "already exists" not in str(e).lower():
            raise


def aliases(client, name: str) -> dict[str, str]:
    return {a: str(v) for a, v in get_model(client, name).aliases.items()}


def set_champion(client, name: str, version: str) -> dict[str, str | None]:
    """``champion`` -> ``version``; the old champion becomes ``previous``. Returns the aliases' moves."""
    version = str(version)
    get_version(client, name, version)
    now = aliases(client, name)
    old = now.get("champion")
    if old == version:
        return {"champion": version, "previous": now.get("previous")}
    if old is not None:
        client.set_registered_model_alias(name, "previous", old)
    client.set_registered_model_alias(name, "champion", version)
    if now.get("challenger") == version:
        client.delete_registered_model_alias(name, "challenger")
    return {"champion": version, "previous": old if old is not None else now.get("previous")}


def set_challenger(client, name: str, version: str) -> None:
    client.set_registered_model_alias(name, "challenger", str(version))


def rollback(client, name: str) -> dict[str, str]:
    """``champion`` back to ``previous`` (``previous`` is cleared); returns ``{"from": v, "to": v}``."""
    now = aliases(client, name)
    if "champion" not in now:
        raise RegistryError(f"{name}: no champion yet, nothing to roll back")
    if "previous" not in now:
        raise RegistryError(f"{name}: no previous champion to roll back to (champion is version {now['champion']})")
    client.set_registered_model_alias(name, "champion", now["previous"])
    client.delete_registered_model_alias(name, "previous")
    client.set_model_version_tag(name, now["champion"], "p3.rolled_back", "true")
    return {"from": now["champion"], "to": now["previous"]}


def describe(client, name: str) -> dict:
    """A registered model as plain data: aliases and every version (number, model, source, run, tags)."""
    model = get_model(client, name)
    by_version: dict[str, list[str]] = {}
    for a, v in model.aliases.items():
        by_version.setdefault(str(v), []).append(a)
    versions = sorted(client.search_model_versions(f"name='{name}'"), key=lambda v: int(v.version))
    return {
        "name": name,
        "aliases": {a: str(v) for a, v in model.aliases.items()},
        "versions": [
            {
                "version": str(v.version),
                "aliases": sorted(by_version.get(str(v.version), [])),
                "model": v.tags.get("p3.model", ""),
                "source": v.source,
                "run_id": v.run_id,
                "tags": dict(v.tags),
            }
            for v in versions
        ],
    }


def list_models(client, prefix: str = "") -> list[dict]:
    """Every registered model whose name starts with ``prefix``, as :func:`describe` gives it."""
    names = sorted(m.name for m in client.search_registered_models() if m.name.startswith(prefix))
    return [describe(client, n) for n in names]


def load_json_artifact(client, uri: str):
    """A JSON artifact (``runs:/<run>/<path>``), read back."""
    import mlflow

    tmp = Path(mlflow.artifacts.download_artifacts(artifact_uri=uri, tracking_uri=client.tracking_uri))
    return json.loads(tmp.read_text())


if __name__ == "__main__":  # `python -m autodrive_p3.registry REF` prints the local folder (infra/vllm/serve.sh)
    import sys

    from autodrive_p3.config import find_params, load_params

    p = load_params(find_params())
    try:
        print(resolve_model(sys.argv[1], p.common.models_dir, p.tracking.uri).path)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1)
