"""Benchmark scripts (print numbers; never gate CI on wall-clock time)."""
