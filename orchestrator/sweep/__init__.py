"""Sweeps and Monte Carlo on Dask: from one run to thousands, on this machine or a cluster.

Layers, bottom up: ``worker`` (what a Dask worker holds: the shipped files, cached by
GUID and hash, and a pool of FMU instances), ``engine`` (a local or remote Dask cluster
and tasks as they finish; it knows only the co-simulation engine, and ``reproduce`` runs
through it too), ``table`` (the Parquet table and its metadata), ``paths`` (a sweep PATH
and the scenario keys it stands for), ``spec`` (a sweep file read and validated),
``checks`` (a run's checks before it runs, on the FMUs' declared ports), ``design`` (the
parameters designed for each run), ``plan`` (the run matrix: every run resolved, checked
and keyed), ``figures``, ``run`` (a sweep end to end) and ``commands`` (``exo-cosim
sweep``). It imports only the engine (``orchestrator.cosim``), which never imports it;
what a sweep needs of the papers (the regimes a run's context may name, the metrics'
roots, the designed gains) comes through the extensions' hooks, and it names no paper.
"""
