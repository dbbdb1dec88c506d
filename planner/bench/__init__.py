"""Benchmarks: ``python -m planner.bench build|plan`` (tables on stdout, ``--json`` for raw data)."""
