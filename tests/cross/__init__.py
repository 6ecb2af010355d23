"""Cortex-M cross builds under QEMU (issue 6): helpers shared by the tests and tests/bench/bench_cross.py."""
