"""A/B of fuse configurations over the 19 simulated sessions the decision records cite.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.compare_configs [--sessions DIR]
[--only NAME,...] CONFIG [CONFIG ...]``, each ``CONFIG`` a JSON ``fuse:`` override
(``'{}'`` is the defaults, ``'{"facades": {"min_span_m": 0.8}}'`` one change); ``--only``
takes other ``scene:seed:kind`` names too (``urban:5:map,urban:6:map``: the rest of
``bench_fuse --only seeds``).

A decision made on one session follows its draw (docs/decisions/023-*), so a change
is judged on all of these, fused with the true ``T_CL``:

* ``urban:1,2,3,4,7`` and ``corridor:5,8``: 60 s sessions with the demo's simulation
  options (both lasers), fused and mapped (uncoloured): their map's mean distance to
  ``world.ply`` enters the sums;
* ``urban:9001`` and ``corridor:9002``: the 5-minute sessions of ``bench_fuse``;
* ``urban:11`` … ``urban:20``: ten more 60 s urban sessions, fused only.

Per session and configuration it prints the ATE after SE(3) alignment, the unaligned ATE,
the final error, the share of keyframes inside the 95 % NEES bound, the map (unaligned and
aligned) and the speed; then per configuration the records' summary: the sums of ATE /
unaligned ATE / the seven maps (mm) and the lowest NEES share.  Sessions are simulated on
first use into ``--sessions`` and reused (``bench_fuse``'s cache, the same folder names).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from hybridnav.benchmarks.bench_fuse import _demo_like_session, _fuse, _session

SESSIONS = (
    *(f"urban:{s}:map" for s in (1, 2, 3, 4, 7)),
    *(f"corridor:{s}:map" for s in (5, 8)),
    "urban:9001:long",
    "corridor:9002:long",
    *(f"urban:{s}:fuse" for s in range(11, 21)),
)
"""``scene:seed:kind``; kind ``map`` (60 s, mapped), ``long`` (300 s) or ``fuse`` (60 s)."""
NAME = re.compile(r"(urban|corridor):\d+:(map|long|fuse)")


def _path(root: Path, name: str) -> Path:
    scene, seed, kind = name.split(":")
    if kind == "long":
        return _session(root, scene, 300.0, int(seed))
    return _demo_like_session(root, scene, int(seed))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("configs", nargs="+", type=json.loads, metavar="CONFIG")
    parser.add_argument("--sessions", type=Path, default=Path("/tmp/hybridnav_bench_fuse"))
    parser.add_argument(
        "--only",
        help="comma-separated scene:seed:kind names instead of the 19 (any seed: "
        "urban:5:map is seed 5 with the demo's options, mapped)",
    )
    args = parser.parse_args()
    names = args.only.split(",") if args.only else list(SESSIONS)
    malformed = [n for n in names if not NAME.fullmatch(n)]
    if malformed:
        parser.error(f"not scene:seed:kind: {', '.join(malformed)}")
    args.sessions.mkdir(parents=True, exist_ok=True)
    sums = [{"ate": 0.0, "unaligned": 0.0, "map": 0.0, "nees_min": 1.0} for _ in args.configs]
    for name in names:
        path = _path(args.sessions, name)
        for config, total in zip(args.configs, sums, strict=True):
            try:
                r = _fuse(path, config, with_map=name.endswith(":map"))
            except RuntimeError as exc:
                print(f"{name:18s} {json.dumps(config)}  FAILS {str(exc).splitlines()[-1]}")
                total["nees_min"] = 0.0
                continue
            m = r["metrics"]
            fused = m["evaluation"]["fused"]
            nees = (m["evaluation"].get("nees") or {}).get("fraction_inside_95") or 0.0
            ate, unaligned = fused["ate_se3"]["rmse"], fused["ate_unaligned"]["rmse"]
            total["ate"] += ate
            total["unaligned"] += unaligned
            total["nees_min"] = min(total["nees_min"], nees)
            mapped = ""
            if "map" in m:
                total["map"] += m["map"]["map_mean_m"]
                mapped = (
                    f"  map {1e3 * m['map']['map_mean_m']:6.1f} "
                    f"(aligned {1e3 * m['map']['map_aligned_mean_m']:5.1f}) mm"
                )
            print(
                f"{name:18s} {json.dumps(config)}  ATE {1e3 * ate:7.1f}  unaligned "
                f"{1e3 * unaligned:7.1f}  final {1e3 * fused['final_error_m']:7.1f} mm  "
                f"NEES {100 * nees:5.1f} %{mapped}  speed x{m['duration_s'] / r['wall_s']:5.1f}"
                f"  load {r['load'][0]:.1f}",
                flush=True,
            )
    print("\nsums of ATE / unaligned ATE / maps (mm), lowest NEES share:")
    for config, total in zip(args.configs, sums, strict=True):
        print(
            f"  {json.dumps(config)}: {1e3 * total['ate']:.0f} / {1e3 * total['unaligned']:.0f}"
            f" / {1e3 * total['map']:.0f}, NEES min {100 * total['nees_min']:.1f} %"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
