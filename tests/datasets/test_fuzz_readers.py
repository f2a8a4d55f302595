"""The reader fuzzer with a small budget: no input makes a reader raise anything but
``InputError`` (the benchmark mode runs 10 000 cases: ``hybridnav.benchmarks.fuzz_readers``)."""

from __future__ import annotations

from hybridnav.benchmarks.fuzz_readers import SHARES, fuzz


def test_fuzzed_readers_give_records_or_one_input_error() -> None:
    tally = fuzz(cases=150, seed=1, slow_s=10.0)
    assert tally.crashes == []
    assert set(tally.cases) == set(SHARES) and sum(tally.cases.values()) >= 140
    assert sum(tally.errors.values()) > 0  # the generated inputs do reach the error paths


def test_the_fuzzer_reports_a_crash(monkeypatch) -> None:
    # The fuzzer must be able to fail: a reader that raises a bare error is caught.
    import hybridnav.benchmarks.fuzz_readers as fz

    def broken(path, max_bytes=0):
        raise KeyError("bug")

    monkeypatch.setattr(fz, "load_yaml", broken)
    tally = fuzz(cases=20, seed=0)
    assert tally.crashes and tally.crashes[0]["error"].startswith("KeyError")
