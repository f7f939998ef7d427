"""Experiment tracking behind a four-method interface, with an MLflow and a null implementation.

Stages talk to a :class:`Tracker`; they never import mlflow directly. The default store is a sqlite database inside
the repository (``tracking.uri`` in params.yaml, resolved against the repository root), so the model registry
works with no server. ``MLFLOW_TRACKING_URI`` in the environment switches every stage to a tracking server.

Every run records the resolved params (flattened), the git commit and the hash of dvc.lock, so a run in the UI
points back at exactly what produced it.

Example:
    >>> t = NullTracker()
    >>> t.log_metrics({"loss": 1.0}, step=0)
    >>> t.close()
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from pathlib import Path
from typing import Any, Protocol

from autodrive_p3.config import TrackingConfig, flatten

REPO_ROOT = Path(__file__).resolve().parents[2]


class Tracker(Protocol):
    def log_params(self, params: dict[str, Any]) -> None: ...
    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None: ...
    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None: ...
    def close(self, status: str = "FINISHED") -> None: ...


class NullTracker:
    """Records nothing; for unit tests and dry runs. Keeps what it was given so tests can look."""

    def __init__(self) -> None:
        self.params: dict[str, Any] = {}
        self.metrics: list[tuple[int | None, dict[str, float]]] = []
        self.artifacts: list[str] = []

    def log_params(self, params: dict[str, Any]) -> None:
        self.params.update(flatten(params))

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        self.metrics.append((step, dict(metrics)))

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        self.artifacts.append(str(path))

    def close(self, status: str = "FINISHED") -> None:
        pass


def resolve_uri(uri: str, root: Path = REPO_ROOT) -> str:
    """The environment wins; a relative ``sqlite:///`` path is taken relative to the repository root."""
    uri = os.environ.get("MLFLOW_TRACKING_URI", uri)
    prefix = "sqlite:///"
    if uri.startswith(prefix) and not uri[len(prefix) :].startswith("/"):
        db = (root / uri[len(prefix) :]).resolve()
        db.parent.mkdir(parents=True, exist_ok=True)
        return prefix + str(db)
    return uri


class MlflowTracker:
    """One MLflow run. Use as a context manager so a crash marks the run FAILED instead of leaving it RUNNING."""

    def __init__(self, cfg: TrackingConfig, run_name: str, tags: dict[str, str] | None = None) -> None:
        import mlflow

        self._mlflow = mlflow
        self.uri = resolve_uri(cfg.uri)
        mlflow.set_tracking_uri(self.uri)
        self.client = mlflow.MlflowClient(self.uri)
        experiment = self.client.get_experiment_by_name(cfg.experiment)
        if experiment is None:
            # The artifact root sits beside the sqlite file; a server configures its own.
            artifact_root = None
            if self.uri.startswith("sqlite:///"):
                artifact_root = Path(self.uri[len("sqlite:///") :]).parent.joinpath("artifacts").as_uri()
            experiment_id = self.client.create_experiment(cfg.experiment, artifact_location=artifact_root)
        else:
            experiment_id = experiment.experiment_id
        self.run = self.client.create_run(experiment_id, run_name=run_name, tags={**provenance(), **(tags or {})})
        self.run_id = self.run.info.run_id

    def log_params(self, params: dict[str, Any]) -> None:
        from mlflow.entities import Param

        flat = flatten(params)
        # MLflow caps a param value at 6000 characters; long values (prompts, lists) are truncated, not dropped.
        batch = [Param(k, str(v)[:6000]) for k, v in flat.items()]
        for i in range(0, len(batch), 100):
            self.client.log_batch(self.run_id, params=batch[i : i + 100])

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        import time

        from mlflow.entities import Metric

        ts = int(time.time() * 1000)
        batch = [Metric(k, float(v), ts, step or 0) for k, v in metrics.items()]
        if batch:
            self.client.log_batch(self.run_id, metrics=batch)

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        path = Path(path)
        if path.is_dir():
            self.client.log_artifacts(self.run_id, str(path), artifact_path)
        else:
            self.client.log_artifact(self.run_id, str(path), artifact_path)

    def close(self, status: str = "FINISHED") -> None:
        self.client.set_terminated(self.run_id, status)

    def __enter__(self) -> MlflowTracker:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close("FAILED" if exc_type else "FINISHED")

    # ---- model registry --------------------------------------------------------------------------------------
    def register_model(self, name: str, artifact_path: str) -> str:
        """Register ``runs:/<run>/<artifact_path>`` as a new version of ``name``; returns the version."""
        from mlflow.exceptions import MlflowException

        try:
            self.client.create_registered_model(name)
        except MlflowException as e:
            if "already exists" not in str(e).lower() and "RESOURCE_ALREADY_EXISTS" not in str(e):
                raise
        source = f"runs:/{self.run_id}/{artifact_path}"
        version = self.client.create_model_version(name, source, run_id=self.run_id)
        return str(version.version)

    def set_alias(self, name: str, alias: str, version: str) -> None:
        self.client.set_registered_model_alias(name, alias, version)

    def get_alias(self, name: str, alias: str) -> str:
        return str(self.client.get_model_version_by_alias(name, alias).version)


def provenance(root: Path = REPO_ROOT) -> dict[str, str]:
    """The git commit (with a ``-dirty`` suffix for uncommitted changes) and the sha256 of dvc.lock."""
    tags = {"git_commit": "unknown", "dvc_lock_sha256": "none"}
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True, text=True
        ).stdout.strip()
        tags["git_commit"] = commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        pass
    lock = root / "dvc.lock"
    if lock.exists():
        tags["dvc_lock_sha256"] = hashlib.sha256(lock.read_bytes()).hexdigest()
    return tags


def write_metrics(path: str | Path, metrics: dict[str, Any]) -> None:
    """Write a stage's ``metrics.json`` (sorted, indented) atomically: a crash never leaves half a file."""
    import json

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def start_run(cfg: TrackingConfig, run_name: str, params: dict[str, Any], tags: dict[str, str] | None = None):
    """Open an MLflow run and log ``params``; the usual first line of a stage."""
    tracker = MlflowTracker(cfg, run_name, tags)
    tracker.log_params(params)
    return tracker


if __name__ == "__main__":  # `python -m autodrive_p3.tracking` prints the resolved store URI (used by make mlflow-ui)
    from autodrive_p3.config import load_params

    print(resolve_uri(load_params().tracking.uri))
