"""Run every benchmark: ``.venv/bin/python -m hybridnav.benchmarks [-k TEXT] [--list]``.

Each ``benchmarks/bench_*.py`` runs as its own ``python -m hybridnav.benchmarks.<name>``
process, one after the other (they measure time and memory, so they must not
share a process or run in parallel), with its output passed through.  A
failing benchmark does not stop the others; the exit code is non-zero if any
failed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m hybridnav.benchmarks", description=__doc__)
    parser.add_argument("-k", metavar="TEXT", help="only benchmarks whose name contains TEXT")
    parser.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    args = parser.parse_args()
    names = sorted(p.stem for p in HERE.glob("bench_*.py"))
    if args.k:
        names = [n for n in names if args.k in n]
    if args.list or not names:
        print("\n".join(names) if names else "no benchmark matches")
        return 0 if names or args.list else 1
    outcomes = []
    for name in names:
        print(f"\n=== {name} ===", flush=True)
        t0 = time.perf_counter()
        code = subprocess.run(
            [sys.executable, "-m", f"hybridnav.benchmarks.{name}"], cwd=HERE.parent
        ).returncode
        outcomes.append((name, code, time.perf_counter() - t0))
    print("\n=== summary ===")
    for name, code, seconds in outcomes:
        print(f"{name:30s} {'ok' if code == 0 else f'FAILED ({code})':12s} {seconds:8.1f} s")
    return 0 if all(code == 0 for _, code, _ in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
