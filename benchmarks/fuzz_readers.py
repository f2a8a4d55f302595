"""Property-based fuzzing of the readers: any input gives records or one ``InputError``.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.fuzz_readers [--cases 10000] [--seed 0]``

Hypothesis generates inputs for five targets, the cases split between them:

* ``yaml``: text built from YAML's own punctuation, anchors and aliases (and
  any text), loaded with ``datasets.yamlio.load_yaml`` (bounded, safe);
* ``csv``: ``data.csv`` bodies (digits, signs, commas, NaN, blank and cut-off
  lines) read to the end with ``datasets.csvio.read_csv_blocks``;
* ``image``: byte strings and mutated PNG/JPEG files through the cheap check,
  the header size check and OpenCV decoding (``datasets.images``);
* ``native``: a small native dataset with one of its files (``dataset.yaml``,
  a ``sensor.yaml``, a ``data.csv``, ``ranges.npy``, an image) mutated by
  byte flips, truncation or insertion, opened and streamed to the end;
* ``npy``: ``ranges.npy`` replaced by arbitrary bytes behind a valid magic.

A *crash* is any exception other than ``InputError`` (the documented one-line
error), or a case slower than ``--slow-s``.  The run prints cases tried,
crashes and the slowest case, and writes ``benchmarks/results/fuzz_readers.json``
(``commit``, ``date``, ``machine``, ``config_digest``, ``figures``).  The test
suite runs the same targets with a small budget (``tests/datasets/test_fuzz_readers.py``).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from hybridnav.benchmarks import results
from hybridnav.datasets import layout
from hybridnav.datasets.csvio import read_csv_blocks
from hybridnav.datasets.errors import InputError
from hybridnav.datasets.images import decode_image_bytes, image_file_problem, read_image_file
from hybridnav.datasets.layout import DatasetInfo
from hybridnav.datasets.native import open_native
from hybridnav.datasets.native_writer import NativeWriter
from hybridnav.datasets.sensors import CameraConfig, ImuConfig, LaserConfig
from hybridnav.datasets.yamlio import load_yaml
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

RESULT = Path(__file__).resolve().parent / "results" / "fuzz_readers.json"
SHARES = {"yaml": 0.25, "csv": 0.25, "image": 0.15, "native": 0.25, "npy": 0.10}
"""Fraction of the cases each target gets."""

_YAML_TOKENS = st.sampled_from(
    [
        "a", "b", ": ", "- ", "&x ", "*x", "&y ", "*y", "[", "]", "{", "}", ", ", "\n",
        "  ", "!!str ", "!!opencv-matrix", "!!python/object:os.system ", "'", '"', "#",
        "1e400", "-.inf", ".nan", "2001-02-30", "0x1F", "~", "? ", "|\n", ">\n", "%YAML:1.0\n",
        "\t", "\x00", "\x1b[31m", "é", "---\n", "...\n", "<<: ", "*z",
    ]
)  # fmt: skip
YAML_TEXT = st.one_of(st.lists(_YAML_TOKENS, max_size=60).map("".join), st.text(max_size=300))

_CSV_TOKENS = st.sampled_from(
    ["0", "1", "9", "-", "+", ".", "e", "E", ",", "\n", "\r\n", " ", "nan", "inf", "x", "#"]
)
CSV_BODY = st.lists(_CSV_TOKENS, max_size=200).map("".join)
CSV_SHAPE = st.sampled_from([(2, False), (2, True), (7, False)])


def _png() -> bytes:
    ok, buf = cv2.imencode(".png", np.arange(12 * 16, dtype=np.uint8).reshape(12, 16))
    assert ok
    return buf.tobytes()


def _jpeg() -> bytes:
    ok, buf = cv2.imencode(".jpg", np.full((12, 16, 3), 120, np.uint8))
    assert ok
    return buf.tobytes()


@st.composite
def mutated(draw: st.DrawFn, original: bytes) -> bytes:
    """``original`` with a few byte flips, a cut or an insertion (the header included)."""
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "cut", "insert", "header"]))
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        if op == "flip":
            data[i] = draw(st.integers(0, 255))
        elif op == "cut":
            del data[i:]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
        else:
            j = draw(st.integers(0, min(len(data), 40) - 1))
            data[j] = draw(st.integers(0, 255))
    return bytes(data)


IMAGE_BYTES = st.one_of(st.binary(max_size=400), mutated(_png()), mutated(_jpeg()))


def write_template(root: Path) -> None:
    """A small valid native dataset: 40 IMU samples, 8 scans of 16 beams, 3 images."""
    info = DatasetInfo(name="fuzz", kind="navigation")
    t = np.arange(40, dtype=np.int64) * 5_000_000
    with NativeWriter(root, info) as w:
        imu = w.imu("imu0", ImuConfig(
            gyroscope_noise_density=1e-4, gyroscope_random_walk=1e-5,
            accelerometer_noise_density=2e-3, accelerometer_random_walk=3e-3, rate_hz=200.0,
        ))  # fmt: skip
        imu.write(t, np.zeros((40, 3)), np.tile([0.0, 0.0, 9.81], (40, 1)))
        laser = w.laser("scan0", LaserConfig(
            angle_min=-1.0, angle_increment=0.1, num_beams=16, range_min=0.1,
            range_max=30.0, rate_hz=40.0,
        ))  # fmt: skip
        for k in range(8):
            laser.write(k * 25_000_000, np.linspace(1.0, 5.0, 16, dtype=np.float32))
        cam = w.camera("cam0", CameraConfig(
            resolution=(16, 12), intrinsics=(20.0, 20.0, 8.0, 6.0), rate_hz=10.0,
        ))  # fmt: skip
        for k in range(3):
            cam.write(k * 100_000_000, np.full((12, 16), 40 * k, np.uint8))


NATIVE_FILES = [
    layout.DATASET_YAML,
    f"imu0/{layout.SENSOR_YAML}",
    f"imu0/{layout.DATA_CSV}",
    f"scan0/{layout.SENSOR_YAML}",
    f"scan0/{layout.DATA_CSV}",
    f"scan0/{layout.RANGES_NPY}",
    f"cam0/{layout.DATA_CSV}",
]


@dataclass
class Tally:
    """What a fuzzing run saw, per target."""

    cases: dict[str, int] = field(default_factory=dict)
    errors: dict[str, int] = field(default_factory=dict)
    """Cases refused with the documented ``InputError`` (a pass)."""
    crashes: list[dict[str, str]] = field(default_factory=list)
    slowest: dict[str, object] = field(default_factory=lambda: {"seconds": 0.0})


class Fuzzer:
    """Runs each target on generated inputs and tallies the outcomes (never raises)."""

    def __init__(self, work: Path, slow_s: float = 5.0) -> None:
        self.work = work
        self.slow_s = slow_s
        self.tally = Tally()
        self.template = work / "template"
        write_template(self.template)
        self.case_dir = work / "case"

    def _call(self, target: str, fn: Callable[[], None], describe: Callable[[], str]) -> None:
        t0 = time.perf_counter()
        try:
            fn()
        except InputError:
            self.tally.errors[target] = self.tally.errors.get(target, 0) + 1
        except Exception as exc:
            error = f"{type(exc).__name__}: {exc}"[:300]
            self.tally.crashes.append({"target": target, "error": error, "input": describe()[:300]})
        dt = time.perf_counter() - t0
        self.tally.cases[target] = self.tally.cases.get(target, 0) + 1
        if dt > float(self.tally.slowest["seconds"]):  # type: ignore[arg-type]
            self.tally.slowest = {
                "seconds": round(dt, 4),
                "target": target,
                "input": describe()[:200],
            }
        if dt > self.slow_s:
            self.tally.crashes.append(
                {"target": target, "error": f"slow: {dt:.1f} s", "input": describe()[:300]}
            )

    def yaml(self, text: str) -> None:
        path = self.work / "x.yaml"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        self._call("yaml", lambda: load_yaml(path), lambda: repr(text))

    def csv(self, body: str, shape: tuple[int, bool]) -> None:
        n, text = shape
        path = self.work / "data.csv"
        header = "#timestamp [ns]" + ",c" * (n - 1) + "\n"
        path.write_text(header + body, encoding="utf-8", errors="surrogatepass")

        def read() -> None:
            for _ in read_csv_blocks(path, n, text_column=text, block_lines=7):
                pass

        self._call("csv", read, lambda: repr(body))

    def image(self, data: bytes) -> None:
        path = self.work / "x.png"
        path.write_bytes(data)

        def decode() -> None:
            if image_file_problem(path) is None:
                read_image_file(path, "fuzz")
            decode_image_bytes(data, path, "fuzz")

        self._call("image", decode, lambda: data[:80].hex())

    def _native_case(self, rel: str, data: bytes, target: str) -> None:
        shutil.rmtree(self.case_dir, ignore_errors=True)
        shutil.copytree(self.template, self.case_dir)
        (self.case_dir / rel).write_bytes(data)

        def read() -> None:
            ds = open_native(self.case_dir)
            for record in ds.stream():
                loader = getattr(record, "loader", None)
                if loader is not None:
                    loader()

        self._call(target, read, lambda: f"{rel}: {data[:80].hex()}")

    def native(self, rel: str, data: bytes) -> None:
        self._native_case(rel, data, "native")

    def npy(self, body: bytes) -> None:
        self._native_case(f"scan0/{layout.RANGES_NPY}", b"\x93NUMPY\x01\x00" + body, "npy")

    def run(self, cases: int, seed: int) -> Tally:
        """Fuzz every target with its share of ``cases``."""

        def budget(name: str) -> settings:
            return settings(
                max_examples=max(1, round(cases * SHARES[name])),
                database=None,
                deadline=None,
                derandomize=False,
                phases=[Phase.generate],
                suppress_health_check=list(HealthCheck),
            )

        originals = {rel: (self.template / rel).read_bytes() for rel in NATIVE_FILES}
        native_input = st.sampled_from(NATIVE_FILES).flatmap(
            lambda rel: st.tuples(st.just(rel), mutated(originals[rel]))
        )
        plan = [
            ("yaml", given(YAML_TEXT)(self.yaml)),
            ("csv", given(CSV_BODY, CSV_SHAPE)(self.csv)),
            ("image", given(IMAGE_BYTES)(self.image)),
            ("native", given(native_input)(lambda case: self.native(*case))),
            ("npy", given(st.binary(max_size=300))(self.npy)),
        ]
        for k, (name, test) in enumerate(plan):
            test = budget(name)(test)
            test._hypothesis_internal_use_seed = seed + k  # type: ignore[attr-defined]
            test()
        return self.tally


def fuzz(cases: int, seed: int = 0, slow_s: float = 5.0) -> Tally:
    """Run the fuzzer in a private temporary folder."""
    with tempfile.TemporaryDirectory(prefix="hybridnav-fuzz-") as tmp:
        return Fuzzer(Path(tmp), slow_s).run(cases, seed)


def _distinct(crashes: list[dict[str, str]], limit: int = 20) -> list[dict[str, str]]:
    """The first crash of each (target, exception type), so that one frequent bug does
    not hide the others."""
    seen: dict[tuple[str, str], dict[str, str]] = {}
    for crash in crashes:
        seen.setdefault((crash["target"], crash["error"].split(":", 1)[0]), crash)
    return list(seen.values())[:limit]


def main(argv: list[str] | None = None) -> int:
    """Command line of the benchmark mode; exit 1 when any case crashed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--slow-s", type=float, default=5.0)
    parser.add_argument(
        "--out", type=Path, default=RESULT, help="the result file (its folder is used)"
    )
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    tally = fuzz(args.cases, args.seed, args.slow_s)
    total = sum(tally.cases.values())
    figures = {
        "cases": total,
        "cases_per_target": tally.cases,
        "input_errors_per_target": tally.errors,
        "crashes": len(tally.crashes),
        "crash_examples": _distinct(tally.crashes),
        "slowest_case": tally.slowest,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    config = {"cases": args.cases, "seed": args.seed, "slow_s": args.slow_s, "shares": SHARES}
    results.write_result("fuzz_readers", figures, config, args.out.parent)
    print(f"cases tried: {total} {tally.cases}")
    print(f"refused with one InputError: {sum(tally.errors.values())}")
    print(f"crashes: {len(tally.crashes)}")
    for crash in _distinct(tally.crashes):
        print(f"  {crash['target']}: {crash['error']}  <- {crash['input'][:120]}")
    print(f"slowest case: {tally.slowest}")
    print(f"wrote {args.out}")
    return 1 if tally.crashes else 0


if __name__ == "__main__":
    raise SystemExit(main())
