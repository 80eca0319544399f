"""The papers' experiments, an extension of the co-simulation engine.

Layers, bottom up: ``tables`` (the scenario's [subjects], [arms], [metrics]),
``subjects`` (profiles and roles, paper A Sec. II), ``metrics`` (the papers' indices),
``experiment`` (a run with its subjects, variants and metrics), ``figures``,
``report`` (tables beside the paper's, computed findings), ``reproduce`` (EX1-EX4 x 3
groups x variants), ``extension`` and ``commands`` (what the engine and the CLI look
up by entry point). Paper data (the papers' table values, the variants and the
profile maps) live in ``data/``.
"""
from .experiment import Variant, compute_metrics, prepare_subjects, record_list, run, subjects_of, tables_of

__all__ = ["Variant", "compute_metrics", "prepare_subjects", "record_list", "run", "subjects_of", "tables_of"]
