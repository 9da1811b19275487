"""Benchmarks, one module per suite: ``python -m experiments.bench SUITE [--json]``.

Suites: :mod:`~experiments.bench.partition`, :mod:`~experiments.bench.world`,
:mod:`~experiments.bench.components` and :mod:`~experiments.bench.planner`;
``__main__`` only dispatches to them.
"""
