"""Benchmarks: every module tests/bench/bench_*.py has a main() that prints `bench <name>: <value> <unit>` lines."""
