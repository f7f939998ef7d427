"""Progress bars for the steps that run longer than a few seconds (world scenes, build frames, evaluate answers).

One tqdm bar on stderr, in the style of the SFT trainer's bar; quiet (nothing printed) under CI (``CI`` set to
anything but ``false`` / ``0`` / empty) and when stderr is not a terminal (a log file, a DVC stage piped
through ``dvc repro``'s capture, a Prefect worker), so logs stay readable.

Example:
    >>> with bar("scenes", 3, "scene") as b:
    ...     for _ in range(3):
    ...         _ = b.update(1)
"""

from __future__ import annotations

import os
import sys


def quiet() -> bool:
    """True under CI or when stderr is not a terminal."""
    return os.environ.get("CI", "").strip().lower() not in ("", "false", "0") or not sys.stderr.isatty()


def bar(desc: str, total: int | None = None, unit: str = "it"):
    """A tqdm bar (context manager; ``update(n)`` advances it), disabled when :func:`quiet`."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=quiet(), dynamic_ncols=True)


def counter(desc: str, unit: str):
    """``(bar, update)``: a :func:`bar` and the builders' ``progress(n, total)`` callback that drives it."""
    b = bar(desc, unit=unit)

    def update(n: int, total: int) -> None:
        if b.total != total:
            b.total = total
            b.refresh()
        b.update(n)

    return b, update
