"""Kill rate per module of the last ``mutmut run`` (``make mutate``).

Reads mutmut's result files (``mutants/**/*.py.meta``) and prints, per module, the
mutants killed (a test failed, or the mutant crashed), survived, not covered by any
selected test, over mutmut's time limit (apart, and out of the kill rate: on a loaded
machine they say nothing about the tests) and not yet checked, then lists every
survivor. With
``--json FILE`` it also writes the table and the survivors' names.

With ``--sample`` only the mutants of ``make mutate``'s default sample (those whose
number ends in 0) are counted.

Usage: ``python tools/mutation_report.py [--root DIR] [--sample] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from collections import Counter, defaultdict

KILLED = {1, 3, 152, 255, -11, -9}  # a test failed or errored, or a crash
# Over mutmut's time limit (-24 is SIGXCPU): says nothing about the tests when the
# machine is loaded, so it is reported apart and kept out of the kill rate.
TIMEOUT = {24, -24, 36}
SURVIVED = {0}
NO_TESTS = {5, 33}


def classify(code: int | None) -> str:
    """Classify the exit code of one mutant as killed / survived / no tests / unchecked."""
    if code is None:
        return "unchecked"
    if code in KILLED:
        return "killed"
    if code in TIMEOUT:
        return "timeout"
    if code in SURVIVED:
        return "survived"
    if code in NO_TESTS:
        return "no_tests"
    return "other"


def in_sample(name: str) -> bool:
    """Whether a mutant is in the default sample: its number ends in 0."""
    return name.endswith("0")


def collect(
    root: pathlib.Path, sample_only: bool = False
) -> tuple[dict[str, Counter], dict[str, list[str]]]:
    """Counts per module and survivor names per module from the ``.meta`` files."""
    counts: dict[str, Counter] = defaultdict(Counter)
    survivors: dict[str, list[str]] = defaultdict(list)
    for meta in sorted((root / "mutants").rglob("*.py.meta")):
        codes = json.loads(meta.read_text()).get("exit_code_by_key", {})
        module = str(meta.relative_to(root / "mutants")).removesuffix(".meta")
        for name, code in codes.items():
            if sample_only and not in_sample(name):
                continue
            kind = classify(code)
            counts[module][kind] += 1
            if kind in ("survived", "no_tests"):
                survivors[module].append(f"{name} ({kind})")
    return counts, survivors


def main() -> int:
    """Print the table (and write JSON if asked)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=pathlib.Path, default=pathlib.Path("."))
    parser.add_argument("--sample", action="store_true")
    parser.add_argument("--json", type=pathlib.Path, default=None)
    args = parser.parse_args()
    counts, survivors = collect(args.root, args.sample)
    if not counts:
        print(f"no mutmut results under {args.root / 'mutants'}", file=sys.stderr)
        return 2
    header = (
        f"{'module':44} {'mutants':>7} {'killed':>6} {'surv.':>5} {'no test':>7} "
        f"{'timeout':>7} {'unchk.':>6} {'kill %':>6}"
    )
    print(header)
    rows = {}
    for module, c in sorted(counts.items()):
        total = sum(c.values())
        if total == 0:
            continue
        checked = c["killed"] + c["survived"] + c["no_tests"]
        rate = 100.0 * c["killed"] / checked if checked else float("nan")
        rows[module] = dict(c, total=total, kill_rate=rate)
        print(
            f"{module:44} {total:7d} {c['killed']:6d} {c['survived']:5d} "
            f"{c['no_tests']:7d} {c['timeout']:7d} {c['unchecked']:6d} {rate:6.1f}"
        )
    for module, names in sorted(survivors.items()):
        print(f"\n{module}: {len(names)} survivors")
        for name in names:
            print(f"  {name}")
    if args.json is not None:
        args.json.write_text(
            json.dumps({"modules": rows, "survivors": survivors}, indent=1)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
