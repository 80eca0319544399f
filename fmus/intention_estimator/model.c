/* intention_estimator: the partner's goal from the master's haptic force.
 *
 * Both modes read the force in the papers' convention, F = -f_sensor: exo_arm's
 * f_sensor is the force of the hand on the end effector, and the papers' f_e / F_m
 * is the force that displaces the limb from its goal.
 *
 * goal_integration, paper A eq. (8): B_e (xd_m - td^) + K_e (x_m - t^) = f_e, i.e.
 *     td^ = xd_m + (K_e (x_m - t^) - f_e) / B_e,
 * integrated exactly over each sample with the inputs held.
 *
 * adaptive_impedance, paper B eqs. (12)-(19), per axis, reading X^_e of (19) as the
 * intention state X^_r of (14), with e = F^ - F:
 *     (12) B^' = -gamma_B xd e      (13) K^' = -gamma_K x e
 *     (14) X^_r' = q e,  q = [gamma_e + (gamma_K x + gamma_B xd) X^_r] / (K^ + B^)
 *     (15) Xi^' = alpha e sgn(xd - X^_r')
 *     (19) F^ = K^ (x - X^_r) + B^ (xd - X^_r') + Xi^
 * (14) and (19) are solved together, e = (K^ (x - X^_r) + B^ xd + Xi^ - F) / (1 + B^ q);
 * forward Euler at the sample rate, K^ and B^ projected onto [K_min, K_max], [B_min, B_max].
 * The reference is (16), X_r = X^_r + F_d / K^, with F_d = fd_a + fd_b t.
 *
 * tdd_hat passes td_hat through a first-order derivative filter of time constant
 * accel_filter_time: tdd = (td - z) / T, z' = (td - z) / T. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmu_glue.h"

#define M DIM_m
#define MIN_DENOMINATOR 1e-6

typedef struct {
    double t_hat, td_hat, e, q, f_hat;
} AxisEstimate;

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

static double sgn(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : 0.0); }

/* Everything the outputs and the next step need, at the current state and inputs. */
static AxisEstimate estimate(const Instance *c, int i, double t)
{
    AxisEstimate a;
    double x = V(x)[i], xd = V(xd)[i], F = -V(f_sensor)[i];
    if (V(mode) == MODE_GOAL_INTEGRATION) {
        a.t_hat = S(th)[i];
        a.td_hat = xd + (V(K_e)[i] * (x - S(th)[i]) - F) / V(B_e)[i];
        a.e = a.q = 0.0;
        a.f_hat = -(V(B_e)[i] * (xd - a.td_hat) + V(K_e)[i] * (x - S(th)[i]));
    } else {
        double K = S(K)[i], B = S(B)[i], Xr = S(th)[i];
        double den, rate, Kdot;
        a.q = (V(gamma_e) + (V(gamma_K) * x + V(gamma_B) * xd) * Xr) / (K + B);
        den = 1.0 + B * a.q;
        if (fabs(den) < MIN_DENOMINATOR) den = den < 0.0 ? -MIN_DENOMINATOR : MIN_DENOMINATOR;
        a.e = (K * (x - Xr) + B * xd + S(Xi)[i] - F) / den;
        rate = a.q * a.e;
        a.f_hat = -(K * (x - Xr) + B * (xd - rate) + S(Xi)[i]);
        /* (16) and its time derivative, with K^' from (13) */
        Kdot = -V(gamma_K) * x * a.e;
        a.t_hat = Xr + (V(fd_a)[i] + V(fd_b)[i] * t) / K;
        a.td_hat = rate + V(fd_b)[i] / K - (V(fd_a)[i] + V(fd_b)[i] * t) * Kdot / (K * K);
    }
    return a;
}

fmi2Status model_validate(Instance *c)
{
    fmi2Status st = fmi2OK;
    int i;
    for (i = 0; i < M; i++) {
        st = fmu_worst(st, fmu_require(c, V(K_e)[i] > 0.0, VR_K_e + i, "must be > 0"));
        st = fmu_worst(st, fmu_require(c, V(B_e)[i] > 0.0, VR_B_e + i, "must be > 0"));
        if (V(mode) == MODE_ADAPTIVE_IMPEDANCE) {
            st = fmu_worst(st, fmu_require(c, V(K_e)[i] >= V(K_min) && V(K_e)[i] <= V(K_max), VR_K_e + i,
                                           "the initial stiffness must lie in [K_min, K_max]"));
            st = fmu_worst(st, fmu_require(c, V(B_e)[i] >= V(B_min) && V(B_e)[i] <= V(B_max), VR_B_e + i,
                                           "the initial damping must lie in [B_min, B_max]"));
        }
    }
    st = fmu_worst(st, fmu_require(c, V(K_min) > 0.0 && V(K_min) <= V(K_max), VR_K_min,
                                   "must be > 0 and <= K_max (K^ is divided by)"));
    st = fmu_worst(st, fmu_require(c, V(B_min) > 0.0 && V(B_min) <= V(B_max), VR_B_min, "must be > 0 and <= B_max"));
    st = fmu_worst(st, fmu_require(c, V(accel_filter_time) >= V(solver_step), VR_accel_filter_time,
                                   "must be at least one solver_step"));
    return st;
}

fmi2Status model_initialize(Instance *c)
{
    int i;
    memset(&c->core.s, 0, sizeof c->core.s);
    for (i = 0; i < M; i++) {
        S(th)[i] = V(x)[i]; /* the master starts on its goal */
        S(K)[i] = V(K_e)[i];
        S(B)[i] = V(B_e)[i];
    }
    for (i = 0; i < M; i++) S(vel_lp)[i] = estimate(c, i, fmu_time(c)).td_hat; /* tdd_hat starts at 0 */
    return fmi2OK;
}

fmi2Status model_substep(Instance *c, double t, double h)
{
    ModelState next = c->core.s;
    double lp = exp(-h / V(accel_filter_time));
    int i;
    for (i = 0; i < M; i++) {
        AxisEstimate a = estimate(c, i, t);
        double x = V(x)[i], xd = V(xd)[i];
        if (V(mode) == MODE_GOAL_INTEGRATION) { /* exact solution of t^' = -(K/B) t^ + b, b held */
            double rate = V(K_e)[i] / V(B_e)[i];
            double b = xd + (V(K_e)[i] * x + V(f_sensor)[i]) / V(B_e)[i];
            next.th[i] = b / rate + (S(th)[i] - b / rate) * exp(-rate * h);
        } else {
            double xr_rate = a.q * a.e;
            next.B[i] = clamp(S(B)[i] - V(gamma_B) * xd * a.e * h, V(B_min), V(B_max));
            next.K[i] = clamp(S(K)[i] - V(gamma_K) * x * a.e * h, V(K_min), V(K_max));
            next.th[i] = S(th)[i] + xr_rate * h;
            next.Xi[i] = S(Xi)[i] + V(alpha) * a.e * sgn(xd - xr_rate) * h;
        }
        next.vel_lp[i] = a.td_hat + (S(vel_lp)[i] - a.td_hat) * lp;
        if (!isfinite(next.th[i]) || !isfinite(next.Xi[i]) || !isfinite(next.vel_lp[i]) || !isfinite(next.K[i]) ||
            !isfinite(next.B[i])) {
            const double values[5] = {next.th[i], next.Xi[i], next.vel_lp[i], next.K[i], next.B[i]};
            static const char *const names[5] = {"X^_r", "Xi^", "the velocity filter", "K^", "B^"};
            char what[64];
            int v = 0;
            while (isfinite(values[v])) v++;
            snprintf(what, sizeof what, "the estimate %s[%d]", names[v], i + 1);
            return fmu_discard_nonfinite(c, what, values[v]);
        }
    }
    c->core.s = next;
    return fmi2OK;
}

void model_end_step(Instance *c) { (void)c; }

void model_update_outputs(Instance *c)
{
    int i;
    for (i = 0; i < M; i++) {
        AxisEstimate a = estimate(c, i, fmu_time(c));
        V(t_hat)[i] = a.t_hat;
        V(td_hat)[i] = a.td_hat;
        V(tdd_hat)[i] = (a.td_hat - S(vel_lp)[i]) / V(accel_filter_time);
        V(K_hat)[i] = V(mode) == MODE_GOAL_INTEGRATION ? V(K_e)[i] : S(K)[i];
        V(B_hat)[i] = V(mode) == MODE_GOAL_INTEGRATION ? V(B_e)[i] : S(B)[i];
        V(Xi_hat)[i] = S(Xi)[i];
        V(f_hat)[i] = a.f_hat;
    }
}

/* A restored state: finite and, past initialization in adaptive_impedance, the
 * estimates K^ and B^ within their projection bounds (they are divided by). */
fmi2Status model_validate_state(Instance *c, int initialized)
{
    fmi2Status st = fmu_state_finite(c, S(th), M, "th");
    int i;
    st = fmu_worst(st, fmu_state_finite(c, S(vel_lp), M, "vel_lp"));
    st = fmu_worst(st, fmu_state_finite(c, S(K), M, "K"));
    st = fmu_worst(st, fmu_state_finite(c, S(B), M, "B"));
    st = fmu_worst(st, fmu_state_finite(c, S(Xi), M, "Xi"));
    if (!initialized || V(mode) != MODE_ADAPTIVE_IMPEDANCE) return st;
    for (i = 0; i < M; i++) {
        st = fmu_worst(st, fmu_state_require(c, S(K)[i] >= V(K_min) && S(K)[i] <= V(K_max), "K",
                                             "is outside [K_min, K_max]"));
        st = fmu_worst(st, fmu_state_require(c, S(B)[i] >= V(B_min) && S(B)[i] <= V(B_max), "B",
                                             "is outside [B_min, B_max]"));
    }
    return st;
}

/* Goal integration does not adapt: K^ and B^ stay the K_e and B_e initialization starts
 * them at (N/m, N.s/m) and Xi^ stays 0. adaptive_impedance adapts all three from there,
 * and derives nothing (its estimates are checked against their bounds above). */
static const FmuDerivedField DERIVED[] = {FMU_DERIVED_REAL(K, 1.0), FMU_DERIVED_REAL(B, 1.0), FMU_DERIVED_REAL(Xi, 1.0)};

fmi2Status model_derive_state(Instance *c, const FmuDerivedField **fields, size_t *n)
{
    *fields = DERIVED;
    *n = sizeof DERIVED / sizeof DERIVED[0];
    if (V(mode) == MODE_GOAL_INTEGRATION) {
        memcpy(S(K), V(K_e), sizeof S(K));
        memcpy(S(B), V(B_e), sizeof S(B));
        memset(S(Xi), 0, sizeof S(Xi));
    }
    return fmi2OK;
}
