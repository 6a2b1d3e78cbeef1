"""Keep mutmut's verdicts across runs that reset them (a change of the test selection or of a test
file makes mutmut forget every verdict those tests cover).

    python scripts/mutation_status.py save            # merge mutants/**/*.meta into docs/mutation_status.json
    python scripts/mutation_status.py remaining PAT   # mutants matching PAT without a kept verdict
    python scripts/mutation_status.py summary         # counts per module

A verdict is kept with the hash of its function (mutmut's ``hash_by_function_name``); a function
whose source changed loses its verdicts.  ``remaining`` needs the mutants generated (``mutmut run``
once, or ``mutmut print-time-estimates``); run them with ``mutmut run $(... remaining PAT)``.
"""

from __future__ import annotations

import argparse
import collections
import fnmatch
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STATUS = ROOT / "docs" / "mutation_status.json"
#: a worker stopped from outside (scripts/mutation.sh's watchdog, or by hand) because its tests never
#: ended: it counts as killed (a test that never ends fails); mutmut would call -9 a segfault
STOPPED = {-9: "killed (hung, stopped)", -15: "killed (hung, stopped)"}


def _metas():
    for meta in sorted((ROOT / "mutants").rglob("*.py.meta")):
        data = json.loads(meta.read_text())
        yield data["exit_code_by_key"], data.get("hash_by_function_name", {})


def _function(name: str) -> str:
    """``pkg.module.x_function__mutmut_3`` -> ``x_function`` (the key of ``hash_by_function_name``)."""
    return name.rpartition("__mutmut_")[0].rpartition(".")[2]


def load() -> dict:
    return json.loads(STATUS.read_text()) if STATUS.is_file() else {}


def save() -> dict:
    kept = load()
    for codes, hashes in _metas():
        for name, code in codes.items():
            fn_hash = hashes.get(_function(name))
            old = kept.get(name)
            if old is not None and old["hash"] != fn_hash:
                del kept[name]  # the function changed: its old verdict says nothing
            if code is not None:
                kept[name] = {"exit_code": code, "hash": fn_hash}
    lines = [f"  {json.dumps(name)}: {json.dumps(entry)}" for name, entry in sorted(kept.items())]
    STATUS.write_text("{\n" + ",\n".join(lines) + "\n}\n")
    return kept


def remaining(patterns: list[str]) -> list[str]:
    kept = load()
    out = []
    for codes, hashes in _metas():
        for name in codes:
            if not any(fnmatch.fnmatch(name, p) for p in patterns):
                continue
            old = kept.get(name)
            if old is None or old["hash"] != hashes.get(_function(name)):
                out.append(name)
    return out


def summary() -> dict[str, collections.Counter]:
    from mutmut.stats import status_by_exit_code  # mutmut's own names of its exit codes

    counts: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for name, entry in load().items():
        code = entry["exit_code"]
        counts[name.split(".x")[0]][STOPPED.get(code) or status_by_exit_code[code]] += 1
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    sub.add_parser("save")
    rem = sub.add_parser("remaining")
    rem.add_argument("patterns", nargs="+", help="fnmatch patterns of mutant names, e.g. 'torchtraj.simulation.*'")
    sub.add_parser("summary")
    args = parser.parse_args()
    if args.cmd == "save":
        print(f"{len(save())} verdicts kept in {STATUS.relative_to(ROOT)}")
    elif args.cmd == "remaining":
        print("\n".join(remaining(args.patterns)))
    else:
        for module, c in sorted(summary().items()):
            print(module, dict(c))


if __name__ == "__main__":
    main()
