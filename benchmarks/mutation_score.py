"""Print the mutation score of a `make mutate` run, per module and in all, and every surviving mutant.

Reads ``mutmut results --all true`` (mutants/ must exist: run ``make mutate`` first). Score = killed / checked,
where checked excludes mutants not run yet (a time-boxed run stops part-way; the next one resumes). Survivors are
listed with the command that shows their diff; each one examined goes into docs/mutation.md with the test that
now kills it or the reason it is equivalent.

    .venv/bin/python benchmarks/mutation_score.py [PATTERN]     # e.g. 'autodrive_p3.metrics.scores*'
    .venv/bin/python benchmarks/mutation_score.py --todo PATTERN   # the mutants of PATTERN not killed yet

``--todo`` is what ``make mutate`` resumes with: mutmut re-runs *every* mutant matching a name or pattern given on
its command line, decided or not, so a time-boxed run given the pattern again would start over. Listing the
mutants not killed yet (not run, and the survivors, which a new test may now kill) makes the next run resume.
"""

from __future__ import annotations

import fnmatch
import re
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

KILLED = {"killed", "caught by type check"}
NOT_RUN = {"not checked", "skipped"}
LINE = re.compile(r"^\s*(?P<name>autodrive_p3\S*?):\s*(?P<status>.+?)\s*$")


def module_of(mutant: str) -> str:
    """autodrive_p3.metrics.scores.x_perception_score__mutmut_5 -> autodrive_p3.metrics.scores"""
    return re.split(r"\.x_|\.xǁ", mutant, maxsplit=1)[0]


def results(pattern: str) -> list[dict[str, str]]:
    """``{"name", "status"}`` of every mutant matching ``pattern``, from ``mutmut results --all true``."""
    mutmut = Path(sys.executable).with_name("mutmut")
    out = subprocess.run([str(mutmut), "results", "--all", "true"], capture_output=True, text=True, check=True)
    rows = [m.groupdict() for m in map(LINE.match, out.stdout.splitlines()) if m]
    return [r for r in rows if fnmatch.fnmatch(r["name"], pattern)]


def todo(pattern: str) -> int:
    for r in results(pattern):
        if r["status"] not in KILLED:
            print(r["name"])
    return 0


def main(pattern: str = "*") -> int:
    rows = results(pattern)
    per_module: dict[str, Counter] = defaultdict(Counter)
    for r in rows:
        per_module[module_of(r["name"])][r["status"]] += 1
    total: Counter = Counter()
    print(f"{'module':40s} {'killed':>7s} {'checked':>8s} {'not run':>8s} {'score':>7s}")
    for module, counts in sorted(per_module.items()):
        total += counts
        _line(module, counts)
    _line("all", total)
    survivors = [r for r in rows if r["status"] not in KILLED | NOT_RUN]
    print(f"\n{len(survivors)} surviving (survived / timeout / suspicious / no tests); diff: mutmut show NAME")
    for r in survivors:
        print(f"  {r['name']}: {r['status']}")
    return 0


def _line(module: str, counts: Counter) -> None:
    killed = sum(counts[s] for s in KILLED)
    not_run = sum(counts[s] for s in NOT_RUN)
    checked = sum(counts.values()) - not_run
    score = f"{killed / checked:7.1%}" if checked else "      -"
    print(f"{module:40s} {killed:7d} {checked:8d} {not_run:8d} {score}")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--todo"]:
        sys.exit(todo(*sys.argv[2:3]))
    sys.exit(main(*sys.argv[1:2]))
