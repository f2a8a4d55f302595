"""Benchmarks: ``bench_<area>.py`` modules, each runnable alone; ``python -m hybridnav.benchmarks`` all."""
