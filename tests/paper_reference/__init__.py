"""References written from the papers' equations and the FMUs' documented port and
parameter tables (``fmus/<name>/variables.toml``, ``README.md``, ``doc.html``), not from
their C sources. Each module names the equations it follows, and every place where an
FMU's documentation makes a choice that the paper does not (a floor, a fallback, the
sign convention of ``f_sensor``, a discretization) is a named function or flag here, so
that a test can check it separately.

- ``planar_arm``: the planar 2R model in the controller's eight base parameters, derived
  by Lagrange (paper A eqs. (10), (12)-(15)).
- ``region_blf``: paper A eqs. (16)-(29), with (24).
- ``tan_blf``: paper B eqs. (23), (27)-(29), Definition 5.1 and the c^ law.
- ``goal_integration``: paper A eqs. (7)-(9).
- ``adaptive_impedance``: paper B eqs. (12)-(19).
"""
