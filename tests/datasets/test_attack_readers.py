"""Issue 23, reader side: a dataset is untrusted input and must not be a weapon.

Each test is one attack of the issue (numbers in the names refer to its list).
Every one failed on main before the fix (see docs/decisions/23-attack-suite.md):
a traceback, a read outside the dataset, gigabytes of memory or raw escapes.
"""

from __future__ import annotations

import resource
import time
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hybridnav.datasets.errors import ConfigError, DatasetError, InputError
from hybridnav.datasets.images import image_file_problem, read_image_file
from hybridnav.datasets.inspect import inspect_dataset
from hybridnav.datasets.native import open_native
from hybridnav.datasets.topics import load_bag_options
from hybridnav.datasets.yamlio import load_yaml
from hybridnav.pipeline.config import read_config_file

BOMB = "\n".join(
    [
        'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]',
        *(
            f"{n}: &{n} [{','.join([f'*{p}'] * 9)}]"
            for p, n in zip("abcdefgh", "bcdefghi", strict=True)
        ),
        "name: *i",
        "kind: navigation",
        "",
    ]
)
"""A "billion laughs": 375 bytes whose ``name`` expands to 9^9 strings."""


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def test_2_alias_bomb_in_dataset_yaml_refused_fast_and_small(native_copy: Path) -> None:
    (native_copy / "dataset.yaml").write_text(BOMB)
    before, t0 = _peak_rss_mb(), time.perf_counter()
    with pytest.raises(DatasetError, match="alias") as info:
        open_native(native_copy)
    assert time.perf_counter() - t0 < 1.0
    assert _peak_rss_mb() - before < 100
    assert len(str(info.value)) < 600


def test_2_alias_bomb_in_config_gives_a_short_line(tmp_path: Path) -> None:
    path = tmp_path / "run.yaml"
    path.write_text(BOMB.replace("name: *i", "ingest: {decode_images: *i}"))
    with pytest.raises(ConfigError) as info:
        read_config_file(path)
    assert len(str(info.value)) < 600


def test_2_recursive_alias_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.yaml"
    path.write_text("a: &a [1, *a]\n")
    with pytest.raises(DatasetError):
        load_yaml(path)


def test_2_oversized_yaml_and_toml_refused_before_reading(tmp_path: Path) -> None:
    for suffix in (".yaml", ".toml"):
        path = tmp_path / f"big{suffix}"
        path.write_text("# padding\n" * 200_000)  # 2 MB, limit 1 MiB
        with pytest.raises(ConfigError, match="larger than"):
            read_config_file(path)


def test_2_values_quoted_in_errors_are_bounded(native_copy: Path) -> None:
    path = native_copy / "dataset.yaml"
    data = yaml.safe_load(path.read_text())
    data["kind"] = "x" * 100_000
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(DatasetError) as info:
        open_native(native_copy)
    assert len(str(info.value)) < 600


@pytest.mark.parametrize(
    "victim", ["imu0/data.csv", "imu0/sensor.yaml", "scan0/ranges.npy", "scan0", "dataset.yaml"]
)
def test_3_symlink_out_of_the_dataset_refused(
    native_copy: Path, tmp_path: Path, victim: str
) -> None:
    target = native_copy / victim
    outside = tmp_path / "outside" / target.name
    outside.parent.mkdir()
    target.rename(outside)  # the same content, but outside the dataset
    target.symlink_to(outside)
    with pytest.raises(DatasetError, match="points outside the dataset"):
        open_native(native_copy)


def test_3_symlink_inside_the_dataset_still_works(native_copy: Path) -> None:
    target = native_copy / "imu0" / "sensor.yaml"
    moved = native_copy / "shared_imu.yaml"
    target.rename(moved)
    target.symlink_to(moved)
    assert "imu0" in open_native(native_copy).imus


def test_3_topics_file_cannot_name_files_outside_its_folder(tmp_path: Path) -> None:
    secret = tmp_path / "secret.yaml"
    secret.write_text("root:x:0:0:SECRET-CONTENT\n")
    topics = tmp_path / "bag" / "topics.yaml"
    topics.parent.mkdir()
    topics.write_text("extrinsics: ../secret.yaml\n")
    with pytest.raises(ConfigError, match="points outside") as info:
        load_bag_options(topics)
    assert "SECRET" not in str(info.value)


def test_4_terminal_escapes_in_a_name_refused_and_never_printed_raw(native_copy: Path) -> None:
    path = native_copy / "dataset.yaml"
    data = yaml.safe_load(path.read_text())
    data["name"] = "evil\x1b]0;pwned\x07\x1b[2J"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(DatasetError, match="non-printable") as info:
        open_native(native_copy)
    assert "\x1b" not in str(info.value)


def test_tracebacks_a_300_character_name_is_one_line(native_copy: Path) -> None:
    path = native_copy / "dataset.yaml"
    data = yaml.safe_load(path.read_text())
    data["name"] = "n" * 300
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(DatasetError, match="300 characters"):
        open_native(native_copy)


def _png_declaring(width: int, height: int) -> bytes:
    """A complete small PNG whose IHDR is rewritten to declare ``width`` x ``height``."""
    _ok, buf = cv2.imencode(".png", np.zeros((4, 4), np.uint8))
    data = bytearray(buf.tobytes())
    data[16:24] = width.to_bytes(4, "big") + height.to_bytes(4, "big")
    data[29:33] = zlib.crc32(bytes(data[12:29])).to_bytes(4, "big")
    return bytes(data)


def test_tracebacks_a_huge_png_header_is_refused_before_decoding(tmp_path: Path) -> None:
    path = tmp_path / "huge.png"
    path.write_bytes(_png_declaring(60000, 60000))
    assert "60000x60000" in (image_file_problem(path) or "")
    before = _peak_rss_mb()
    with pytest.raises(DatasetError, match="above the limit"):
        read_image_file(path, "line 2")
    assert _peak_rss_mb() - before < 100


def test_tracebacks_a_huge_png_in_a_dataset_is_a_counted_skip(native_copy: Path) -> None:
    image = sorted((native_copy / "cam0" / "data").iterdir())[1]
    image.write_bytes(_png_declaring(60000, 60000))
    report = inspect_dataset(open_native(native_copy), decode_images=True)
    assert report.skipped >= 1


def test_tracebacks_an_image_symlink_loop_is_one_error(native_copy: Path) -> None:
    image = sorted((native_copy / "cam0" / "data").iterdir())[1]
    image.unlink()
    image.symlink_to(image)
    with pytest.raises(InputError):
        inspect_dataset(open_native(native_copy))


def test_misleading_a_negative_imu_stamp_is_refused(native_copy: Path) -> None:
    csv = native_copy / "imu0" / "data.csv"
    lines = csv.read_text().splitlines(keepends=True)
    lines[1] = "-5," + lines[1].split(",", 1)[1]
    csv.write_text("".join(lines))
    with pytest.raises(DatasetError, match="negative timestamp"):
        inspect_dataset(open_native(native_copy))


def test_fuzz_found_a_control_character_in_yaml_is_one_error(tmp_path: Path) -> None:
    # Found by hybridnav.benchmarks.fuzz_readers: PyYAML's reader raised outside the
    # guarded block, so a stray \x0f in a sensor.yaml was a traceback.
    path = tmp_path / "sensor.yaml"
    path.write_text("rate_hz: 1\x0f\n")
    with pytest.raises(DatasetError, match="invalid YAML"):
        load_yaml(path)


def test_fuzz_found_a_camera_csv_line_without_a_comma_is_one_error(native_copy: Path) -> None:
    # Found by the fuzzer: "x\n1,a,b\n" balanced the block's comma count.
    csv = native_copy / "cam0" / "data.csv"
    lines = csv.read_text().splitlines(keepends=True)
    csv.write_text(lines[0] + "100\n" + "200,a.png,b\n" + "".join(lines[1:]))
    with pytest.raises(DatasetError, match="fields"):
        inspect_dataset(open_native(native_copy))


def test_fuzz_found_a_nul_byte_in_an_image_name_is_one_error(native_copy: Path) -> None:
    csv = native_copy / "cam0" / "data.csv"
    lines = csv.read_text().splitlines(keepends=True)
    lines[1] = lines[1].split(",")[0] + ",a\x00.png\n"
    csv.write_text("".join(lines))
    with pytest.raises(DatasetError, match="control characters"):
        inspect_dataset(open_native(native_copy))


def test_fuzz_found_a_mangled_npy_header_is_one_error(native_copy: Path) -> None:
    path = native_copy / "scan0" / "ranges.npy"
    data = path.read_bytes()
    header_end = data.index(b"\n")
    path.write_bytes(data[:20] + b"(" + data[21 : header_end - 10] + data[header_end - 10 :])
    with pytest.raises(DatasetError, match=r"\.npy"):
        open_native(native_copy)
