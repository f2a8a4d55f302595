"""Benchmarks (``hybridnav.benchmarks``): ``bench_<area>.py`` modules, each runnable alone."""
