"""What the runner itself costs: cache checks, dataset fingerprints, process and cluster start-up.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.bench_runner [--duration SECONDS]``

Writes a synthetic native navigation session (200 Hz IMU, 40 Hz laser of 1081
beams, 10 Hz small images) into a temporary folder, then measures, in one
run so that the ratios share the machine's load:

* the dataset fingerprint against ``cat`` of the same files (both warm);
* a first ``ingest`` against a fully cached rerun (the price of "nothing changed");
* one cached job on a new local worker and on a new dask ``LocalCluster``,
  against the same job in this process (the executors' start-up: a spawned
  interpreter importing hybridnav and the stage, paid once per worker);
* the ingest stage's peak RSS as its manifest records it.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from hybridnav.benchmarks.results import write_result
from hybridnav.datasets.layout import DatasetInfo
from hybridnav.datasets.native_writer import NativeWriter
from hybridnav.datasets.sensors import CameraConfig, ImuConfig, LaserConfig
from hybridnav.pipeline.batch import prepare_jobs, run_batch
from hybridnav.pipeline.cache import dataset_fingerprint
from hybridnav.pipeline.executors import DaskExecutor, LocalExecutor
from hybridnav.pipeline.runner import run_job
from hybridnav.pipeline.workspace import read_manifests

BEAMS = 1081


def write_session(root: Path, duration_s: float) -> Path:
    """A native navigation session of ``duration_s`` seconds (values are noise)."""
    rng = np.random.default_rng(0)
    n_imu = int(duration_s * 200)
    with NativeWriter(root, DatasetInfo(name=root.name, kind="navigation")) as w:
        imu = w.imu(
            "imu0",
            ImuConfig(
                gyroscope_noise_density=1.7e-4,
                gyroscope_random_walk=1.9e-5,
                accelerometer_noise_density=2.0e-3,
                accelerometer_random_walk=3.0e-3,
                rate_hz=200.0,
            ),
        )
        for start in range(0, n_imu, 20_000):
            k = np.arange(start, min(n_imu, start + 20_000))
            imu.write(
                k * 5_000_000, rng.normal(0, 1e-3, (k.size, 3)), rng.normal(0, 1, (k.size, 3))
            )
        laser = w.laser(
            "scan0",
            LaserConfig(
                angle_min=-2.356,
                angle_increment=4.712 / (BEAMS - 1),
                num_beams=BEAMS,
                range_min=0.1,
                range_max=30.0,
                rate_hz=40.0,
            ),
        )
        for k in range(int(duration_s * 40)):
            laser.write(k * 25_000_000, rng.uniform(0.5, 20.0, BEAMS).astype(np.float32))
        cam = w.camera(
            "cam0", CameraConfig(resolution=(64, 48), intrinsics=(60, 60, 32, 24), rate_hz=10.0)
        )
        for k in range(int(duration_s * 10)):
            cam.write(k * 100_000_000, rng.integers(0, 255, (48, 64), dtype=np.uint8))
    return root


def _timed(fn, *args, **kwargs):  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    value = fn(*args, **kwargs)
    return time.perf_counter() - t0, value


def _cat(root: Path) -> float:
    files = sorted(str(p) for p in root.rglob("*") if p.is_file())
    t0 = time.perf_counter()
    for start in range(0, len(files), 500):
        subprocess.run(["cat", *files[start : start + 500]], stdout=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=300.0, help="session length (s)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-runner-") as tmp:
        root = Path(tmp)
        t_write, ds = _timed(write_session, root / "session", args.duration)
        files = [p for p in ds.rglob("*") if p.is_file()]
        size_mb = sum(p.stat().st_size for p in files) / 1e6
        _cat(ds)
        t_cat = _cat(ds)
        t_fp, _ = _timed(dataset_fingerprint, ds)
        specs = prepare_jobs([ds], root / "out", stages=["ingest"])
        t_first, first = _timed(run_job, specs[0])
        assert first.ok, first.error
        t_cached, cached = _timed(run_job, specs[0])
        assert cached.count("cached") == 1
        t_local, local = _timed(run_batch, specs, LocalExecutor(workers=1))
        assert local[0].ok
        executor = DaskExecutor(workers=1)
        t_dask, on_dask = _timed(run_batch, specs, executor)
        assert on_dask[0].ok
        manifest = read_manifests(root / "out" / "session")["ingest"]

    rows = [
        ("session", f"{args.duration:.0f} s, {len(files)} files, {size_mb:.1f} MB"),
        ("writing the session", f"{t_write:.2f} s"),
        ("cat of all files (warm)", f"{t_cat:.3f} s"),
        ("dataset fingerprint", f"{t_fp:.3f} s = {t_fp / t_cat:.2f} x cat"),
        ("first ingest (in process)", f"{t_first:.2f} s"),
        ("cached rerun (in process)", f"{t_cached:.3f} s = {t_cached / t_first:.3f} x first"),
        ("cached job, local process", f"{t_local:.2f} s (+{t_local - t_cached:.2f} s start-up)"),
        ("cached job, new LocalCluster", f"{t_dask:.2f} s (+{t_dask - t_cached:.2f} s start-up)"),
        ("ingest peak RSS (manifest)", f"{manifest.cost.peak_rss_mb:.0f} MB"),
        (
            "ingest cpu / wall (manifest)",
            f"{manifest.cost.cpu_s:.2f} / {manifest.cost.wall_s:.2f} s",
        ),
        (
            "ingest time over real time",
            f"{manifest.cost.wall_s / manifest.data_duration_s:.4f}"
            if manifest.data_duration_s
            else "n/a",
        ),
    ]
    width = max(len(name) for name, _ in rows)
    for name, value in rows:
        print(f"{name:<{width}}  {value}")
    figures = {
        "files": len(files),
        "size_mb": size_mb,
        "write_s": t_write,
        "cat_s": t_cat,
        "fingerprint_s": t_fp,
        "fingerprint_over_cat": t_fp / t_cat,
        "first_ingest_s": t_first,
        "cached_rerun_s": t_cached,
        "cached_over_first": t_cached / t_first,
        "cached_job_local_worker_s": t_local,
        "cached_job_dask_local_cluster_s": t_dask,
        "ingest_cost": {
            "wall_s": manifest.cost.wall_s,
            "cpu_s": manifest.cost.cpu_s,
            "peak_rss_mb": manifest.cost.peak_rss_mb,
        },
    }
    print(f"result: {write_result('bench_runner', figures, {'duration_s': args.duration})}")


if __name__ == "__main__":
    main()
