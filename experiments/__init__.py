"""Experiments: one episode, the headline protocol, sweeps, backend comparison, reports, benchmarks.

The command lines (``python -m experiments.episode|headline|sweep|backends|report|bench``)
are thin; the library they share lives in modules no one runs: ``episodes``,
``results``, ``runner``, ``cell_process``, ``ray_cluster``, ``output``,
``cli_args``, ``aggregate``, ``figures`` and the error root ``errors``.
"""
