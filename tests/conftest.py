"""Shared test setup: offline, single-threaded, gpu tests skipped without CUDA."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("DVC_NO_ANALYTICS", "1")
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("MLFLOW_ENABLE_TELEMETRY", "false")
os.environ.setdefault("OMP_NUM_THREADS", "1")

REPO_ROOT = Path(__file__).resolve().parents[1]


def _start_rank(item) -> int:
    """0: the whole-pipeline tests (``e2e``), 1: the multi-process launches (``distributed``), 2: the rest."""
    return 0 if item.get_closest_marker("e2e") else 1 if item.get_closest_marker("distributed") else 2


def pytest_collection_modifyitems(config, items):
    # The longest files first (a stable sort: the order within each rank is kept). `make test` runs two xdist
    # workers over whole files in this order (--dist loadfile --no-loadscope-reorder): the e2e `dvc repro` starts
    # on one worker at once and the rest shares the other, instead of the repro starting last.
    items.sort(key=_start_rank)
    try:
        import torch

        has_cuda = torch.cuda.is_available()
    except ImportError:
        has_cuda = False
    if has_cuda:
        return
    skip = pytest.mark.skip(reason="needs CUDA")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(autouse=True, scope="session")
def _tqdm_lock_of_this_process():
    """Under mutmut, tqdm's write lock is this process's own, not a semaphore shared with its siblings.

    tqdm's default lock holds a multiprocessing RLock (a process-shared semaphore) made at the first bar. mutmut
    forks every mutant's test process from one parent that has drawn bars, so all children share that semaphore: a
    child killed inside a bar (mutmut's timeout) leaves it taken, and every later child that opens a bar
    (``pdms_batch.score_trajectories``) waited on it for good (gdb: ``_multiprocessing_SemLock_acquire``); a fresh
    whole-scope run 2026-12-18 ended 20 score_trajectories mutants in a row as timeouts. Outside mutmut nothing
    changes.
    """
    if os.environ.get("MUTANT_UNDER_TEST"):
        import threading

        from tqdm import tqdm

        tqdm.set_lock(threading.RLock())
    yield


@pytest.fixture(autouse=True)
def _fresh_scorer_caches():
    """Under mutmut (``MUTANT_UNDER_TEST`` set) every test starts with the parser's and scorers' caches empty.

    Those caches (``answer._parse_text``, ``boxes._match``, the PDM case geometry, the Savitzky-Golay and jerk
    matrices) live for the process. mutmut records which tests reach each function and later runs each mutant
    against those tests only: a cache hit left over from an earlier test hid the call, so ``answer._number`` was
    attributed to none of the tests in test_answer.py that check it, and its mutants survived (docs/mutation.md).
    Outside mutmut nothing changes (the caches are what keeps the default tier fast).
    """
    if os.environ.get("MUTANT_UNDER_TEST"):
        from autodrive_p3 import answer, boxes
        from autodrive_p3.metrics import navsim_comfort, navsim_sim, pdms

        for cached in (answer._parse_text, boxes._match, navsim_comfort._sg_matrix, navsim_sim._jerk_gram):
            cached.cache_clear()
        pdms._CACHE.clear()
    yield
