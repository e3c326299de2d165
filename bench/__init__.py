"""Benchmarks and harnesses: the studio, Zenoh, model, lifting and compound benchmarks, and the
browser-tab driver (``sadiff-bench`` dispatches here: :mod:`bench.cli`)."""
