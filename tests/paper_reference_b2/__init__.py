"""A second reading of paper B's estimator and controller, written from the paper and the
port contract (docs/ports.md, the FMUs' variables.toml) alone, without the FMUs' C sources
or the project's notes on its readings, so that it can disagree with them:

Z. Li, B. Huang, A. Ajoudani, C. Yang, C.-Y. Su, A. Bicchi, "Asymmetric Bimanual Control of
Dual-Arm Exoskeletons for Human-Cooperative Manipulations," IEEE Trans. Robot., vol. 34,
no. 1, pp. 264-271, 2018.

- ``estimator``: the adaptive limb-impedance intention estimator, eqs. (12)-(19);
- ``bimanual``: the tan-BLF adaptive robust law on the constrained reduced dynamics with
  force control, eqs. (23)-(33);
- ``components``: both as engine components with the FMUs' ports;
- ``rigid``: a rigid model of the drawing task for closed loops;
- ``harness``: open-loop and closed-loop runs.

Every choice the paper leaves open is a comment "READING: eq. (n): ... because ...";
the list:
  estimator: F_m = -f_sensor (6); X^_r(0) = X_m(0), Xi^(0) = 0 (14), (17), (18); X^_e of (19)
  is X^_r of (14); X_m in the board-plane coordinates given (14); (14) and (19) solved
  together at each sample; Xi of (19) is Xi^ of (15); F~_m = F^_m - F_m, sgn(0) = 0 (15);
  td_hat the full time derivative of (16); forward Euler (12)-(15); K^, B^ kept in the
  declared bounds (13), (12); tdd_hat by a backward-Euler derivative filter.
  controller: q_1 = (q_2, q_3); dOmega/dq_1 by the implicit function theorem; J_1 = J_t A;
  J_1^+ the pseudo-inverse (23); the law's domain |e2| < rho / sqrt(lambda_max);
  lambda_max, lambda_min the constants of Sec. VI; Phi_1 from the backward difference of
  vartheta_1; Phi of four entries, |q'| over all five joints (29); omega, sigma as in
  Sec. VI with t from the start; tau_m = A (A^T A)^-1 T (Sec. V); the force loop through
  dh_1/dq alone, the sign of (33), not (31); the tilt hold of the FMU's K_h, D_h; forward
  Euler for c^; the safe mode of the FMU's safe_damping.
"""
