"""Paper B's experiment (Sec. VI): the asymmetric bimanual drawing task on exo_dual, the
proposed controller (blf_dual's tan-BLF law with force control, the intention estimator
in the loop) against the conventional impedance baseline, for the five subjects, and
the time-varying intention runs of Fig. 10.

- ``subjects``: paper B's five subjects (``scenarios/subjects_paperB.toml``) applied to a
  scenario;
- ``runs``: the run matrix, as Dask tasks;
- ``metrics``: Tables I and II and the per-run measures, from a run's trace;
- ``report``: the report section, the figures and ``paperB/metrics.json``.
"""
