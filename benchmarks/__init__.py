"""Benchmarks of aeroderiv_jax; run them with ``python -m benchmarks [--quick]``.

Outside the default test run. Every comparison is measured side by side in one process, as
ratios of medians of repeats; see ``benchmarks/README.md`` for the latest numbers.
"""
