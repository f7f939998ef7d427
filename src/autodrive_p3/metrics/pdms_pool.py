"""The one worker pool of PDM scoring: ``autodrive-p3 score navsim`` and the GRPO PDMS reward both use it.

Processes are started with "spawn", never "fork": the reward runs inside a trainer that holds CUDA contexts and
threads (dataloader, tracking), and a forked child of such a process can deadlock or inherit a broken CUDA state.
What the workers need (the metric cases, a scorer) is sent once per worker at start-up (``context``); each task
then carries only its own arguments. A task function must be a module-level function ``fn(context, arg)``
(spawned workers import it by name).

Example:
    >>> with PdmsPool(2, offset=10) as pool:
    ...     list(pool.map(_add_offset, [1, 2, 3]))
    [11, 12, 13]
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

_CONTEXT: dict[str, Any] = {}  # a worker's context (set once per process by the initializer)


def _init(context: dict[str, Any]) -> None:
    _CONTEXT.clear()
    _CONTEXT.update(context)


def _call(task: tuple[Callable[[dict[str, Any], Any], Any], Any]) -> Any:
    fn, arg = task
    return fn(_CONTEXT, arg)


def _add_offset(context: dict[str, Any], x: int) -> int:  # the docstring example's task
    return x + context["offset"]


class PdmsPool:
    """``workers`` spawned processes sharing one ``context``; :meth:`map` runs ``fn(context, arg)`` in order."""

    def __init__(self, workers: int, **context: Any) -> None:
        if workers < 2:
            raise ValueError(f"a worker pool needs >= 2 workers, got {workers} (score in process instead)")
        self.workers = workers
        self._executor = ProcessPoolExecutor(
            workers, mp_context=get_context("spawn"), initializer=_init, initargs=(context,)
        )

    def map(self, fn: Callable[[dict[str, Any], Any], Any], args: Iterable[Any]) -> Iterator[Any]:
        """Results of ``fn(context, arg)`` for every ``arg``, in input order (chunked: a few chunks per worker)."""
        tasks = [(fn, a) for a in args]
        chunk = max(1, len(tasks) // (4 * self.workers))
        return self._executor.map(_call, tasks, chunksize=chunk)

    def close(self) -> None:
        """Stop the workers (pending tasks are cancelled)."""
        self._executor.shutdown(cancel_futures=True)

    def __enter__(self) -> PdmsPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
