"""Experiment tracking behind a four-method interface, with an MLflow and a null implementation.

Stages talk to a :class:`Tracker`; they never import mlflow directly. The default store is a sqlite database inside
the repository being run (``tracking.uri`` in params.yaml, resolved against :func:`project_root`: the nearest
folder holding ``dvc.yaml`` from the working directory up, else the working directory; never where the package
is installed), so the model registry works with no server. ``MLFLOW_TRACKING_URI`` in the environment switches
every stage to a tracking server. The first creation of a sqlite store is serialised by a file lock beside it
(two writers migrating a fresh database at once failed with "duplicate column name").

Interrupted runs: a run ended by SIGTERM or Ctrl-C (or by the death of the process that launched it, e.g. a
SIGTERMed ``dvc repro``) is marked KILLED (an exception: FAILED) and tagged
``p3.interrupted``; a run left RUNNING by a SIGKILL is found by the next run of the same name on the same host
(its process is gone) and marked KILLED. Those predecessors are tagged ``p3.resumed_by`` with the new run's id,
and, once it finishes, ``p3.finished_run_id``.

Every run records the resolved params (flattened), the git commit and the hash of dvc.lock, so a run in the UI
points back at exactly what produced it.

Example:
    >>> t = NullTracker()
    >>> t.log_metrics({"loss": 1.0}, step=0)
    >>> t.close()
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

from autodrive_p3.config import TrackingConfig, flatten

# MLflow 3's experiment type (its UI's "GenAI apps & agents" vs "Machine learning"); our runs are model training.
EXPERIMENT_KIND, TRAINING_KIND = "mlflow.experimentKind", "custom_model_development"


def project_root(start: str | Path | None = None) -> Path:
    """The repository being run: the nearest folder holding ``dvc.yaml`` from ``start`` (cwd) up, else ``start``."""
    here = Path(start or Path.cwd()).resolve()
    return next((d for d in (here, *here.parents) if (d / "dvc.yaml").is_file()), here)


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


def resolve_uri(uri: str, root: Path | None = None, environ: Mapping[str, str] | None = None) -> str:
    """The environment (``environ``, default ``os.environ``) wins; a relative ``sqlite:///`` path is taken relative
    to ``root`` (:func:`project_root`)."""
    uri = (os.environ if environ is None else environ).get("MLFLOW_TRACKING_URI", uri)
    prefix = "sqlite:///"
    if uri.startswith(prefix) and not uri[len(prefix) :].startswith("/"):
        db = ((root or project_root()) / uri[len(prefix) :]).resolve()
        db.parent.mkdir(parents=True, exist_ok=True)
        return prefix + str(db)
    return uri


@contextlib.contextmanager
def store_lock(uri: str):
    """An exclusive file lock beside a sqlite store (``<db>.lock``) while it may be created; no-op otherwise."""
    if not uri.startswith("sqlite:///"):
        yield
        return
    import fcntl

    lock = Path(uri[len("sqlite:///") :]).with_suffix(".lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    with lock.open("a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def follow_parent() -> None:
    """Linux: ask the kernel to SIGTERM this process when its parent dies (``PR_SET_PDEATHSIG``).

    ``dvc repro`` runs a stage as a child (``$SHELL -c`` execs the single command); a SIGTERM to dvc ended dvc
    only and left the stage training, orphaned. With this, the stage gets the SIGTERM too and records its run
    KILLED. No-op elsewhere.
    """
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)


class _Terminated(BaseException):  # noqa: N818 - like KeyboardInterrupt: not an Exception, so nothing swallows it
    """SIGTERM arrived: unwinds the stage so its run is marked KILLED."""


class MlflowTracker:
    """One MLflow run. Use as a context manager so a crash marks the run FAILED instead of leaving it RUNNING."""

    def __init__(self, cfg: TrackingConfig, run_name: str, tags: dict[str, str] | None = None) -> None:
        import mlflow

        self._mlflow = mlflow
        self.uri = resolve_uri(cfg.uri)
        mlflow.set_tracking_uri(self.uri)
        with store_lock(self.uri):  # the first client of a fresh sqlite store creates its tables
            self.client = mlflow.MlflowClient(self.uri)
            experiment = self.client.get_experiment_by_name(cfg.experiment)
            if experiment is None:
                # The artifact root sits beside the sqlite file; a server configures its own.
                artifact_root = None
                if self.uri.startswith("sqlite:///"):
                    artifact_root = Path(self.uri[len("sqlite:///") :]).parent.joinpath("artifacts").as_uri()
                experiment_id = self.client.create_experiment(
                    cfg.experiment, artifact_location=artifact_root, tags={EXPERIMENT_KIND: TRAINING_KIND}
                )
            else:
                experiment_id = experiment.experiment_id
                if EXPERIMENT_KIND not in experiment.tags:  # a store made before the tag; a user's choice is kept
                    self.client.set_experiment_tag(experiment_id, EXPERIMENT_KIND, TRAINING_KIND)
        here = {"p3.host": socket.gethostname(), "p3.pid": str(os.getpid())}
        self.predecessors = self._interrupted(experiment_id, run_name, here["p3.host"])
        self.run = self.client.create_run(
            experiment_id, run_name=run_name, tags={**provenance(), **here, **(tags or {})}
        )
        self.run_id = self.run.info.run_id
        for run_id in self.predecessors[:1]:  # the newest attempt before this one; older ones point at it
            self.client.set_tag(run_id, "p3.resumed_by", self.run_id)
        if self.predecessors:
            self.client.set_tag(self.run_id, "p3.resumes", ",".join(self.predecessors))
        self._closed = False
        self._previous_handler = None

    def _interrupted(self, experiment_id: str, run_name: str, host: str) -> list[str]:
        """Attempts of ``run_name`` since its last finished one: KILLED / FAILED ones tagged ``p3.interrupted``, and
        RUNNING ones whose process on this host is gone (a SIGKILL), which are marked KILLED here."""
        out = []
        runs = self.client.search_runs(
            [experiment_id], f"attributes.run_name = '{run_name}'", max_results=50, order_by=["start_time DESC"]
        )
        for run in runs:
            tags = run.data.tags
            if run.info.status == "FINISHED" or "p3.finished_run_id" in tags:
                break  # attempts before a finished one were linked when it finished
            if run.info.status == "RUNNING":
                pid = tags.get("p3.pid")
                if tags.get("p3.host") != host or (pid is not None and _alive(int(pid))):
                    continue  # another machine's run, or one still going
                self.client.set_tag(run.info.run_id, "p3.interrupted", "stale: process gone")
                self.client.set_terminated(run.info.run_id, "KILLED")
                out.append(run.info.run_id)
            elif "p3.interrupted" in tags:
                out.append(run.info.run_id)
        return out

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
        if self._closed:
            return
        self._closed = True
        self.client.set_terminated(self.run_id, status)
        if status == "FINISHED":
            for run_id in self.predecessors:
                self.client.set_tag(run_id, "p3.finished_run_id", self.run_id)

    def __enter__(self) -> MlflowTracker:
        # SIGTERM (dvc, Prefect, a scheduler) unwinds the stage like Ctrl-C, so __exit__ records the run KILLED;
        # the launcher's death delivers one too (follow_parent).
        if threading.current_thread() is threading.main_thread():
            follow_parent()
            self._previous_handler = signal.getsignal(signal.SIGTERM)

            def on_term(signum, frame):
                raise _Terminated(f"signal {signum}")

            signal.signal(signal.SIGTERM, on_term)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._previous_handler is not None:
            signal.signal(signal.SIGTERM, self._previous_handler)
        if exc_type is None:
            self.close("FINISHED")
            return
        interrupted = issubclass(exc_type, _Terminated | KeyboardInterrupt | SystemExit)
        if interrupted:
            self.client.set_tag(self.run_id, "p3.interrupted", exc_type.__name__)
        self.close("KILLED" if interrupted else "FAILED")
        if exc_type is _Terminated:
            raise SystemExit(143)  # the conventional exit status of a SIGTERMed process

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


def provenance(root: Path | None = None) -> dict[str, str]:
    """The git commit (with a ``-dirty`` suffix for uncommitted changes), the sha256 of dvc.lock and, inside
    ``dvc exp run``, the DVC experiment's name (``p3.dvc_experiment``: a sweep point's runs share it)."""
    root = root or project_root()
    tags = {"git_commit": "unknown", "dvc_lock_sha256": "none"}
    if os.environ.get("DVC_EXP_NAME"):
        tags["p3.dvc_experiment"] = os.environ["DVC_EXP_NAME"]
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


def is_timing(key: str) -> bool:
    """A wall-clock figure (``seconds``, ``*_seconds``, ``*_s``, ``*_per_s``, ``hz``, ``latency*``): it differs
    between two runs with identical results, so it stays out of the metric files DVC hashes.

    >>> [k for k in ("seconds", "nuscenes_build_s", "hz", "latency_p90_s", "steps", "l2_avg") if is_timing(k)]
    ['seconds', 'nuscenes_build_s', 'hz', 'latency_p90_s']
    """
    leaf = key.rsplit("/", 1)[-1]
    return leaf in ("seconds", "hz") or leaf.endswith(("_seconds", "_s")) or leaf.startswith("latency")


def split_timings(metrics: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(metrics without timings, the timings), nested dicts split alike."""
    kept: dict[str, Any] = {}
    timings: dict[str, Any] = {}
    for k, v in metrics.items():
        if isinstance(v, dict):
            kv, tv = split_timings(v)
            kept[k] = kv
            if tv:
                timings[k] = tv
        elif is_timing(str(k)):
            timings[k] = v
        else:
            kept[k] = v
    return kept, timings


def write_metrics(path: str | Path, metrics: dict[str, Any], timings_path: str | Path | None = None) -> None:
    """Write a stage's ``metrics.json`` (sorted, indented) atomically: a crash never leaves half a file.

    Timings (:func:`is_timing`) go to ``timings_path`` instead (default: ``timings.json`` beside a ``metrics.json``,
    else ``<stem>_timings.json``), a file DVC does not track, so a rerun with identical results leaves
    ``dvc.lock`` as it was; MLflow still gets every figure from the stage.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    kept, timings = split_timings(metrics)
    if timings:
        default = "timings.json" if path.name == "metrics.json" else f"{path.stem}_timings.json"
        _write_json(Path(timings_path) if timings_path else path.with_name(default), timings)
    _write_json(path, kept)


def _write_json(path: Path, data: dict[str, Any]) -> None:
    import json

    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def start_run(cfg: TrackingConfig, run_name: str, params: dict[str, Any], tags: dict[str, str] | None = None):
    """Open an MLflow run and log ``params``; the usual first line of a stage."""
    tracker = MlflowTracker(cfg, run_name, tags)
    tracker.log_params(params)
    return tracker


def ui_url(cfg: TrackingConfig, base: str = "http://127.0.0.1:5000") -> str:
    """The MLflow UI's page of ``cfg.experiment`` on its runs table (the experiments list before the first run).

    MLflow 3.18's UI chooses GenAI or Machine-learning views by a browser-wide workflow type (GenAI by default), not
    by the experiment's type tag; ``workflowType=machine_learning`` in the URL selects the runs.
    """
    import mlflow

    uri = resolve_uri(cfg.uri)
    experiment = None
    if not uri.startswith("sqlite:///") or Path(uri[len("sqlite:///") :]).exists():  # never create a store here
        experiment = mlflow.MlflowClient(uri).get_experiment_by_name(cfg.experiment)
    page = f"experiments/{experiment.experiment_id}" if experiment is not None else "experiments"
    return f"{base}/#/{page}?workflowType=machine_learning"


if __name__ == "__main__":  # `python -m autodrive_p3.tracking [--ui-url]`: the resolved store URI, or the UI page
    from autodrive_p3.config import load_params

    tracking = load_params().tracking
    print(ui_url(tracking) if sys.argv[1:] == ["--ui-url"] else resolve_uri(tracking.uri))
