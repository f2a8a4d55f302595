"""Regenerate the results tables of README.md and docs/ from the benchmark result files.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.tables [--check]``

Every Markdown file of the repository root and of ``docs/`` may hold blocks

```
<!-- results:NAME:begin -->
...generated...
<!-- results:NAME:end -->
```

and each block is replaced by the table ``TABLES[NAME]`` makes from
``benchmarks/results/*.json`` (written by ``hybridnav.benchmarks.results``).
A figure is therefore typed by no one: it is measured, written to its result file,
and copied from there.  ``--check`` changes nothing and exits 1 when a block is
not what the result files give (``tests/test_docs.py`` runs it), or names a table
that does not exist.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from hybridnav.benchmarks.results import REPO_ROOT, RESULTS_DIR, read_result

BLOCK = re.compile(
    r"(<!-- results:(?P<name>[a-z0-9_]+):begin -->\n)(?P<body>.*?)(<!-- results:(?P=name):end -->)",
    re.S,
)
RESULT_LINK = "benchmarks/results"


def _get(data: Any, path: str) -> Any:
    """``data["a"]["b"]`` for the path ``a.b``; ``None`` when any part is missing."""
    for key in path.split("."):
        if not isinstance(data, dict) or key not in data:
            return None
        data = data[key]
    return data


def _fmt(value: Any, spec: str) -> str:
    if value is None:
        return "–"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return format(value, spec)
    return str(value)


def _percent(fraction: float | None) -> float | None:
    return None if fraction is None else 100.0 * fraction


def _provenance(result: dict[str, Any], link: str) -> str:
    """Where a figure comes from: its result file, commit, date and the machine's load."""
    commit = (result.get("commit") or "?")[:7] + ("+" if result.get("dirty") else "")
    machine = result.get("machine") or {}
    load = machine.get("load_average")
    return (
        f"[{result['name']}]({link}/{result['name']}.json) {commit}, {result['date'][:10]}, "
        f"{machine.get('cores', '?')} cores, load {_fmt(load, '.1f')}"
    )


def _missing(name: str, command: str) -> list[str]:
    return [f"_Not measured yet: run `{command}` to write `{RESULT_LINK}/{name}.json`._"]


Row = tuple[str, str, str, str]
"""(label, result name, path in ``figures``, format spec) of one summary row."""

SUMMARY_ROWS: tuple[Row, ...] = (
    ("`hybridnav demo`, wall time (budget 180 s)", "bench_demo", "demo_wall_s", ".0f"),
    ("`hybridnav demo`, CPU time, all processes (s)", "bench_demo", "demo_cpu_s", ".0f"),
    ("`hybridnav demo` again, all cached (s)", "bench_demo", "cached_rerun_wall_s", ".1f"),
    ("demo: calibration method", "bench_demo", "key_figures.calibration method", ""),
    ("demo: T_CL rotation error (°)", "bench_demo", "key_figures.T_CL rotation error", ".3f"),
    ("demo: T_CL δ_t (%)", "bench_demo", "key_figures.T_CL delta_t", ".2f"),
    (
        "demo: fused ATE, SE(3) aligned (m)",
        "bench_demo",
        "key_figures.ATE fused (SE(3) aligned)",
        ".4f",
    ),
    ("demo: IMU-only ATE (m)", "bench_demo", "key_figures.ATE IMU only (SE(3) aligned)", ".2f"),
    ("demo: NEES below the 95 % bound", "bench_demo", "key_figures.NEES below 95% bound", ".3f"),
    (
        "demo: map mean distance to `world.ply` (m)",
        "bench_demo",
        "key_figures.map mean distance to world",
        ".4f",
    ),
    (
        "demo: the same after SE(3) alignment (m)",
        "bench_demo",
        "key_figures.map mean distance, aligned",
        ".4f",
    ),
    (
        "calibration, `joint` on `morozov2024`: δ_t (%)",
        "bench_calibrate",
        "methods.morozov2024.joint.delta_t_percent",
        ".2f",
    ),
    (
        "calibration, `paper` on `morozov2024`: δ_t (%) (paper: 2.49)",
        "bench_calibrate",
        "methods.morozov2024.paper.delta_t_percent",
        ".2f",
    ),
    (
        "calibration, `hoang` on `hoang2014`: δ_t (%) (paper: 4.28)",
        "bench_calibrate",
        "methods.hoang2014.hoang.delta_t_percent",
        ".2f",
    ),
    (
        "calibration, 30 views, every method (s wall)",
        "bench_calibrate",
        "speed_30_views.wall_s",
        ".1f",
    ),
    (
        "calibration, 30 views, every method (s CPU)",
        "bench_calibrate",
        "speed_30_views.cpu_s",
        ".1f",
    ),
    (
        "fusion, urban seed 9001: ATE (% of distance)",
        "bench_fuse_quick",
        "accuracy.urban_seed9001.ate_se3_percent",
        ".3f",
    ),
    (
        "fusion, urban seed 9001: IMU-only ATE / fused ATE",
        "bench_fuse_quick",
        "accuracy.urban_seed9001.imu_only_over_fused",
        ".0f",
    ),
    (
        "fusion, corridor seed 9002: ATE (% of distance)",
        "bench_fuse_quick",
        "accuracy.corridor_seed9002.ate_se3_percent",
        ".3f",
    ),
    (
        "fusion, urban: nominal `T_BS` instead of a calibration, ATE (%)",
        "bench_fuse_quick",
        "accuracy.urban_nominal_T_BS.ate_se3_percent",
        ".3f",
    ),
    (
        "fusion, urban seed 9001: speed (data s per wall s)",
        "bench_fuse_quick",
        "accuracy.urban_seed9001.speed_x_real_time",
        ".1f",
    ),
)


def summary(results: dict[str, dict[str, Any] | None], link: str) -> list[str]:
    """The README's table: headline figures of every benchmark that has a result file."""
    lines = ["| figure | value | result file |", "|---|---|---|"]
    used: dict[str, dict[str, Any]] = {}
    for label, name, path, spec in SUMMARY_ROWS:
        result = results.get(name)
        if result is None:
            continue
        used[name] = result
        value = _get(result["figures"], path)
        lines.append(f"| {label} | {_fmt(value, spec)} | [{name}]({link}/{name}.json) |")
    lines.append("")
    lines += [f"* {_provenance(result, link)}" for result in used.values()]
    missing = sorted({n for _, n, _, _ in SUMMARY_ROWS if results.get(n) is None})
    if missing:
        lines.append("* not measured yet: " + ", ".join(f"`{n}`" for n in missing))
    return lines


def calibrate_table(results: dict[str, dict[str, Any] | None], link: str) -> list[str]:
    """Per stand and method: the paper's Table 1 figures from ``bench_calibrate``."""
    result = results.get("bench_calibrate")
    if result is None:
        return _missing("bench_calibrate", "python -m hybridnav.benchmarks.bench_calibrate")
    figures, config = result["figures"], result["config"]
    paper = figures.get("paper", {})
    lines = [
        f"{config.get('configs')} view configuration(s) × {config.get('runs')} noise draws per "
        f"stand, σ_r = {_fmt(1000 * config.get('range_sigma_m', 0), '.0f')} mm; "
        f"{_provenance(result, link)}.",
        "",
        "| stand | method | runs | δ_t % | paper's δ_t % | rotation ° | Δt mm | Δp23 m | ΔpB3 m "
        "| detected % | views used |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for stand, methods in figures["methods"].items():
        for method, r in methods.items():
            # The paper's figure is for each stand's own method (its Table 1).
            own = (stand, method) in (("morozov2024", "paper"), ("hoang2014", "hoang"))
            paper_dt = _get(paper, f"delta_t_percent.{stand}") if own else None
            lines.append(
                f"| {stand} | {method} | {r['runs']} | {_fmt(r['delta_t_percent'], '.2f')} | "
                f"{_fmt(paper_dt, '.2f')} | {_fmt(r['rotation_error_deg'], '.3f')} | "
                f"{_fmt(r['translation_error_mm'], '.2f')} | {_fmt(r['dp23_m'], '.4f')} | "
                f"{_fmt(r['dpB3_m'], '.4f')} | {_fmt(r['detected_percent'], '.1f')} | "
                f"{_fmt(r['views_used'], '.1f')} |"
            )
    return lines


def fuse_table(results: dict[str, dict[str, Any] | None], link: str) -> list[str]:
    """Accuracy and ablation rows of ``bench_fuse`` (full) or, failing that, its quick run."""
    name = "bench_fuse" if results.get("bench_fuse") else "bench_fuse_quick"
    result = results.get(name)
    if result is None:
        return _missing("bench_fuse_quick", "python -m hybridnav.benchmarks.bench_fuse --quick")
    duration = result["config"].get("duration_s")
    lines = [
        f"Sessions of {_fmt(duration, '.0f')} s, true `T_CL` unless marked; "
        f"{_provenance(result, link)}.",
        "",
        "| run | distance m | ATE m | ATE % | unaligned m | IMU-only m | IMU-only / fused "
        "| NEES in 95 % | speed × real time | peak RSS MB |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    figures = result["figures"]
    for part in ("accuracy", "ablation"):
        for label, r in (figures.get(part) or {}).items():
            if "failed" in r:
                lines.append(f"| {part}: {label} | fails: {r['failed']} |" + " |" * 8)
                continue
            lines.append(
                f"| {part}: {label} | {_fmt(r['distance_m'], '.0f')} | "
                f"{_fmt(r['ate_se3_m'], '.3f')} | {_fmt(r['ate_se3_percent'], '.3f')} | "
                f"{_fmt(r['ate_unaligned_m'], '.3f')} | {_fmt(r['imu_only_ate_m'], '.1f')} | "
                f"{_fmt(r['imu_only_over_fused'], '.0f')} | "
                f"{_fmt(_percent(r['nees_inside_95']), '.1f')} | "
                f"{_fmt(r['speed_x_real_time'], '.1f')} | {_fmt(r['peak_rss_mb'], '.0f')} |"
            )
    return lines


def demo_cost_table(results: dict[str, dict[str, Any] | None], link: str) -> list[str]:
    """Per session and stage: what the runner's manifests recorded in ``bench_demo``."""
    result = results.get("bench_demo")
    if result is None:
        return _missing("bench_demo", "python -m hybridnav.benchmarks.bench_demo")
    lines = [
        f"{_provenance(result, link)}.",
        "",
        "| session | stage | wall s | CPU s | peak RSS MB | time / real time |",
        "|---|---|---|---|---|---|",
    ]
    for session, stages in result["figures"]["stages"].items():
        for stage, c in stages.items():
            lines.append(
                f"| {session} | {stage} | {_fmt(c['wall_s'], '.2f')} | {_fmt(c['cpu_s'], '.2f')} "
                f"| {_fmt(c['peak_rss_mb'], '.0f')} | {_fmt(c['time_over_real_time'], '.3f')} |"
            )
    return lines


def demo_output(results: dict[str, dict[str, Any] | None], link: str) -> list[str]:
    """The table ``hybridnav demo`` prints, with the values ``bench_demo`` recorded."""
    from hybridnav.pipeline.cli_demo import format_value, key_figures

    result = results.get("bench_demo")
    if result is None:
        return _missing("bench_demo", "python -m hybridnav.benchmarks.bench_demo")
    values = result["figures"]["key_figures"]
    # The demo's own function names the figures and their units (values None here).
    rows = [
        (label, format_value(values.get(label)), unit)
        for label, _, unit in key_figures({}, {}, None)
    ]
    width = max(len(label) for label, _, _ in rows)
    lines = ["```", "hybridnav demo: key figures (from metrics.json)"]
    lines += [f"{label:<{width}}  {value:>10}  {unit}".rstrip() for label, value, unit in rows]
    for name in ("demo-calibration", "demo-navigation"):
        lines.append(f"{name}: report OUT/{name}/report.html")
        lines.append(f"{name}: recording OUT/{name}/recording.rrd")
    lines += ["```", "", f"Values from {_provenance(result, link)}."]
    return lines


def simulate_calibration_table(results: dict[str, dict[str, Any] | None], link: str) -> list[str]:
    """Cost and fidelity of the calibration-session simulator (``bench_simulate_calibration``)."""
    result = results.get("bench_simulate_calibration")
    if result is None:
        return _missing(
            "bench_simulate_calibration",
            "python -m hybridnav.benchmarks.bench_simulate_calibration",
        )
    f = result["figures"]
    cost, rings, eq2, gaps = (
        f["cost"],
        f["ring_centres"],
        f["paper_eq2_with_3d_p34"],
        f["plate_gaps"],
    )
    return [
        f"{_provenance(result, link)}, pinned to {result['config'].get('cores')} core(s).",
        "",
        "| figure | value |",
        "|---|---|",
        f"| views rendered | {cost['views']} |",
        f"| rendering, CPU s per view | {_fmt(cost['render_cpu_s'] / cost['views'], '.3f')} |",
        f"| writing the session (noise, PNG, npy), CPU s | {_fmt(cost['write_cpu_s'], '.2f')} |",
        f"| ring centres vs true projection, median / 95 % / max px | "
        f"{_fmt(rings['centre_error_px_median'], '.3f')} / "
        f"{_fmt(rings['centre_error_px_p95'], '.3f')} / "
        f"{_fmt(rings['centre_error_px_max'], '.3f')} |",
        f"| outer ellipse's own centre off, median / max px | "
        f"{_fmt(rings['outer_ellipse_shift_px_median'], '.3f')} / "
        f"{_fmt(rings['outer_ellipse_shift_px_max'], '.3f')} |",
        f"| paper eq. 2 with the laser's 3-D p34: pB3 error mean / max mm | "
        f"{_fmt(eq2['pB3_error_mm_mean'], '+.1f')} / {_fmt(eq2['pB3_error_mm_max_abs'], '.1f')} |",
        f"| valid views seeing between the plates | {gaps['gap_views']} of {gaps['valid_views']} |",
    ]


def runner_table(results: dict[str, dict[str, Any] | None], link: str) -> list[str]:
    """The runner's own cost (``bench_runner``)."""
    result = results.get("bench_runner")
    if result is None:
        return _missing("bench_runner", "python -m hybridnav.benchmarks.bench_runner")
    f = result["figures"]
    duration = result["config"].get("duration_s")
    return [
        f"A {_fmt(duration, '.0f')} s session, {f['files']} files, {_fmt(f['size_mb'], '.1f')} MB; "
        f"{_provenance(result, link)}.",
        "",
        "| step | time |",
        "|---|---|",
        f"| `cat` of every file (warm cache) | {_fmt(f['cat_s'], '.3f')} s |",
        f"| dataset fingerprint | {_fmt(f['fingerprint_s'], '.3f')} s = "
        f"{_fmt(f['fingerprint_over_cat'], '.2f')} × `cat` |",
        f"| first `ingest` in process | {_fmt(f['first_ingest_s'], '.2f')} s |",
        f"| fully cached rerun in process | {_fmt(f['cached_rerun_s'], '.3f')} s = "
        f"{_fmt(f['cached_over_first'], '.3f')} × first |",
        f"| the cached job on a new local worker | "
        f"{_fmt(f['cached_job_local_worker_s'], '.2f')} s |",
        f"| the cached job on a new dask `LocalCluster` | "
        f"{_fmt(f['cached_job_dask_local_cluster_s'], '.2f')} s |",
    ]


def index_table(results: dict[str, dict[str, Any] | None], link: str) -> list[str]:
    """Every result file: when, where and with what configuration it was measured."""
    lines = [
        "| result | commit | date (UTC) | CPU | cores | memory GB | load | config digest |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in sorted(results.items()):
        if r is None:
            continue
        m = r.get("machine") or {}
        commit = (r.get("commit") or "?")[:10] + (" (dirty)" if r.get("dirty") else "")
        lines.append(
            f"| [{name}]({link}/{name}.json) | {commit} | {r['date']} | {m.get('cpu_model')} "
            f"| {m.get('cores')} | {_fmt(m.get('memory_gb'), '.1f')} "
            f"| {_fmt(m.get('load_average'), '.1f')} | `{r['config_digest'][:12]}` |"
        )
    return lines


TABLES: dict[str, Callable[[dict[str, dict[str, Any] | None], str], list[str]]] = {
    "summary": summary,
    "calibrate": calibrate_table,
    "fuse": fuse_table,
    "demo_cost": demo_cost_table,
    "demo_output": demo_output,
    "runner": runner_table,
    "simulate_calibration": simulate_calibration_table,
    "index": index_table,
}
"""Table name (as in the ``<!-- results:NAME:begin -->`` marker) → the function making it."""


def load_results(results_dir: Path = RESULTS_DIR) -> dict[str, dict[str, Any] | None]:
    """Every result file by benchmark name."""
    names = sorted(p.stem for p in results_dir.glob("*.json"))
    return {n: read_result(n, results_dir) for n in names}


def documents(root: Path = REPO_ROOT) -> Iterator[Path]:
    """The Markdown files that may hold result blocks: the root's and everything in docs/."""
    yield from sorted(root.glob("*.md"))
    yield from sorted((root / "docs").rglob("*.md"))


def render(text: str, path: Path, results: dict[str, dict[str, Any] | None], root: Path) -> str:
    """``text`` with every result block regenerated; links relative to ``path``."""
    rel = Path(*[".."] * len(path.relative_to(root).parts[:-1]))
    link = (rel / RESULT_LINK).as_posix()

    def block(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in TABLES:
            raise KeyError(f"{path}: unknown results table {name!r} (known: {', '.join(TABLES)})")
        body = "\n".join(TABLES[name](results, link))
        return f"{m.group(1)}{body}\n{m.group(4)}"

    return BLOCK.sub(block, text)


def regenerate(
    paths: Iterable[Path], root: Path, check: bool, results_dir: Path = RESULTS_DIR
) -> list[Path]:
    """Rewrite (or with ``check`` only compare) every file; the files that differ."""
    results = load_results(results_dir)
    stale = []
    for path in paths:
        text = path.read_text(encoding="utf-8")
        new = render(text, path, results, root)
        if new != text:
            stale.append(path)
            if not check:
                path.write_text(new, encoding="utf-8")
    return stale


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m hybridnav.benchmarks.tables", description=__doc__
    )
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 when stale")
    args = parser.parse_args(argv)
    try:
        stale = regenerate(documents(), REPO_ROOT, args.check)
    except KeyError as exc:
        print(f"error: {exc.args[0]}", file=sys.stderr)
        return 2
    for path in stale:
        verb = "out of date" if args.check else "regenerated"
        print(f"{path.relative_to(REPO_ROOT)}: {verb}")
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
