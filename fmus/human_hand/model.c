/* human_hand: one human partner's perception and motor command.
 *
 * Perception: the target is seen solver_step by solver_step through an exact ring
 * buffer, visual_delay late, with white visual noise. With `prediction` the human
 * extrapolates what it sees over the delay at constant acceleration:
 *     p = t~ + D td~ + D^2/2 tdd~,  v = td~ + D tdd~,  a = tdd~.
 * Tracking law, paper A eq. (1) on the error dynamics (5) with E = [e, ed, edd]:
 *     jerk command w = -(K_p e + K_v ed + K_a edd),  e = x_h - p, ed = xd_h - v,
 *     edd = u/m - a   (the human's own acceleration from its efference copy; the
 *                      target jerk is not perceived and taken as zero),
 * and the muscle force follows u' = m w, i.e. first-order activation with time
 * constant 1/K_a, integrated exactly over each sample (zero-order hold):
 *     u' = -K_a u + m (-K_p e - K_v ed + K_a a).
 * Output: u_out = s u + motor_noise |s u| xi + A sin(2 pi f t + phi), s = strength.
 *
 * mode = limb_impedance (paper B): the limb is the impedance of paper B eq. (6) around
 * the location X_e(t) the subject moves towards, sampled like the tracking law:
 *     u = -F_m,  F_m = B_e (xd_hand - Xd_e) + (K + Delta K(t)) (x_hand - X_e)   (Xi = Delta K (X_m - X_e))
 * (u, the muscles' force on the hand, balances the force F_m the exoskeleton applies to
 * it). X_e runs along a circle, X_e = path_centre + t + r (cos phi, sin phi), with the
 * subject's own timing: phi' = (2 pi / path_lap_time) |F_d(t)| / (1 N), F_d = fd_a + fd_b t
 * (a larger intention, a faster lap: paper B's completion times), until path_laps laps
 * are done. Delta K(t) = stiffness_variation K s(t), s a seeded mean of three sinusoids.
 * Weakness, motor noise, tremor and passive act on u as in the tracking mode. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmu_glue.h"

#define M DIM_m

static const double TWO_PI = 6.283185307179586476925286766559;

static const TargetSample *seen_sample(const Instance *c, int64_t j)
{
    /* negative j: the history before the start, filled with the initial target */
    return &S(seen)[(uint64_t)(j % DELAY_CAPACITY + DELAY_CAPACITY) % DELAY_CAPACITY];
}

static void record_target(Instance *c, uint64_t j)
{
    TargetSample *s = &S(seen)[j % DELAY_CAPACITY];
    int k;
    for (k = 0; k < M; k++) {
        s->t[k] = V(t)[k] + (V(visual_noise) > 0.0 ? V(visual_noise) * rng_gauss(&S(rng)) : 0.0);
        s->td[k] = V(td)[k] + (V(visual_noise_velocity) > 0.0 ? V(visual_noise_velocity) * rng_gauss(&S(rng)) : 0.0);
        s->tdd[k] = V(tdd)[k];
    }
}

/* What the human sees at step k, and where it aims (p, v, a). */
static const TargetSample *perceive(const Instance *c, int64_t k, double p[M], double v[M], double a[M])
{
    const TargetSample *s;
    double D = V(prediction) ? S(delay_samples) * c->core.h_internal : 0.0;
    int i;
    /* a sample not recorded yet (zero delay, between steps): the latest one */
    if (k - S(delay_samples) >= (int64_t)S(next)) k = (int64_t)S(next) - 1 + S(delay_samples);
    s = seen_sample(c, k - S(delay_samples));
    for (i = 0; i < M; i++) {
        p[i] = s->t[i] + D * s->td[i] + 0.5 * D * D * s->tdd[i];
        v[i] = s->td[i] + D * s->tdd[i];
        a[i] = s->tdd[i];
    }
    return s;
}

fmi2Status model_validate(Instance *c)
{
    fmi2Status st = fmi2OK;
    double samples = V(visual_delay) / V(solver_step);
    int i;
    if (V(mode) == MODE_LIMB_IMPEDANCE) {
        for (i = 0; i < M; i++)
            st = fmu_worst(st, fmu_require(c, V(limb_stiffness)[i] > 0.0, VR_limb_stiffness + i,
                                           "must be > 0 in mode limb_impedance"));
        st = fmu_worst(st, fmu_require(c, V(path_lap_time) > 0.0, VR_path_lap_time, "must be > 0"));
    }
    st = fmu_worst(st, fmu_require(c, V(K_a) > 0.0, VR_K_a, "must be > 0 (it is the muscle activation rate)"));
    st = fmu_worst(st, fmu_require(c, V(design_mass) > 0.0, VR_design_mass, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, fabs(samples - floor(samples + 0.5)) <= 1e-9 * fmax(1.0, samples),
                                   VR_visual_delay, "must be a whole number of solver_step samples (the delay "
                                   "is an exact ring buffer)"));
    if (floor(samples + 0.5) > DELAY_CAPACITY - 1) {
        LOG_ERROR(c, "parameter %s: %g s is %g samples; the delay buffer holds at most %d samples of "
                     "solver_step = %g s", fmu_var_name(VR_visual_delay), V(visual_delay), samples,
                  DELAY_CAPACITY - 1, V(solver_step));
        st = fmi2Error;
    }
    return st;
}

fmi2Status model_initialize(Instance *c)
{
    int j, k;
    memset(&c->core.s, 0, sizeof c->core.s);
    rng_seed(&S(rng), (uint64_t)(int64_t)V(seed));
    S(delay_samples) = (int)floor(V(visual_delay) / V(solver_step) + 0.5);
    S(decay) = exp(-V(K_a) * V(solver_step));
    for (k = 0; k < M; k++) S(tremor_phase)[k] = TWO_PI * rng_uniform(&S(rng));
    /* before the start the human has been seeing the initial target */
    for (j = 0; j < DELAY_CAPACITY; j++) record_target(c, (uint64_t)j);
    S(next) = 0;
    S(path_phase) = V(path_phase0);
    if (V(mode) == MODE_LIMB_IMPEDANCE) /* drawn last: the tracking mode's sequence is untouched */
        for (k = 0; k < M; k++)
            for (j = 0; j < 3; j++) {
                S(dk_freq)[k][j] = V(stiffness_variation_frequency) * (0.5 + rng_uniform(&S(rng)));
                S(dk_phase)[k][j] = TWO_PI * rng_uniform(&S(rng));
            }
    return fmi2OK;
}

/* ---- limb impedance (paper B eq. (6)) */
static double intention_norm(const Instance *c, double t)
{
    double s = 0.0;
    int k;
    for (k = 0; k < M; k++) s += (V(fd_a)[k] + V(fd_b)[k] * t) * (V(fd_a)[k] + V(fd_b)[k] * t);
    return sqrt(s);
}

static int path_done(const Instance *c, double phase)
{
    return V(path_laps) > 0 && phase >= V(path_phase0) + TWO_PI * V(path_laps);
}

/* X_e and its velocity at time t with X_e's angle phase. */
static void intended_location(const Instance *c, double t, double phase, double xe[M], double xde[M])
{
    double rate = path_done(c, phase) ? 0.0 : TWO_PI / V(path_lap_time) * intention_norm(c, t);
    double r = V(path_radius), cs[2] = {cos(phase), sin(phase)}, ds[2] = {-sin(phase), cos(phase)};
    int k;
    for (k = 0; k < M; k++) {
        xe[k] = V(path_centre)[k] + V(t)[k] + (k < 2 ? r * cs[k] : 0.0);
        xde[k] = V(td)[k] + (k < 2 ? r * rate * ds[k] : 0.0);
    }
}

static double stiffness_now(const Instance *c, int k, double t)
{
    double s = 0.0;
    int j;
    for (j = 0; j < 3; j++) s += sin(TWO_PI * S(dk_freq)[k][j] * t + S(dk_phase)[k][j]);
    return V(limb_stiffness)[k] * (1.0 + V(stiffness_variation) * s / 3.0);
}

static void limb_substep(Instance *c, double t, double h)
{
    double xe[M], xde[M], end = V(path_phase0) + TWO_PI * V(path_laps);
    int k;
    intended_location(c, t, S(path_phase), xe, xde);
    for (k = 0; k < M; k++)
        S(u_cmd)[k] = -(V(limb_damping)[k] * (V(xd_hand)[k] - xde[k]) +
                        stiffness_now(c, k, t) * (V(x_hand)[k] - xe[k]));
    /* the angle over the sample, |F_d| at its midpoint */
    if (!path_done(c, S(path_phase))) {
        S(path_phase) += h * TWO_PI / V(path_lap_time) * intention_norm(c, t + 0.5 * h);
        if (V(path_laps) > 0 && S(path_phase) > end) S(path_phase) = end;
    }
}

static fmi2Status substep(Instance *c, double t, double h) /* model_substep, at the end, checks it */
{
    double p[M], v[M], a[M];
    uint64_t k = c->core.ticks + (uint64_t)llround((t - fmu_time(c)) / h);
    int i;
    record_target(c, k);
    S(next) = k + 1;
    if (V(mode) == MODE_LIMB_IMPEDANCE) {
        limb_substep(c, t, h);
        return fmi2OK;
    }
    if (V(passive)) return fmi2OK;
    perceive(c, (int64_t)k, p, v, a);
    for (i = 0; i < M; i++) {
        double e = V(x_hand)[i] - p[i], ed = V(xd_hand)[i] - v[i];
        /* steady state of u' = -K_a u + m(-K_p e - K_v ed + K_a a), then exact decay toward it */
        double target = V(design_mass) * (-V(K_p) * e - V(K_v) * ed + V(K_a) * a[i]) / V(K_a);
        S(u_cmd)[i] = target + (S(u_cmd)[i] - target) * S(decay);
    }
    return fmi2OK;
}

void model_end_step(Instance *c)
{
    int k;
    for (k = 0; k < M; k++) S(motor_noise)[k] = V(motor_noise) > 0.0 ? rng_gauss(&S(rng)) : 0.0;
}

void model_update_outputs(Instance *c)
{
    double p[M], v[M], a[M], t = fmu_time(c);
    const TargetSample *s = perceive(c, (int64_t)c->core.ticks, p, v, a);
    int k;
    for (k = 0; k < M; k++) {
        double force = V(strength) * S(u_cmd)[k];
        V(t_perceived)[k] = s->t[k];
        V(td_perceived)[k] = s->td[k];
        V(intention)[k] = p[k];
        V(u)[k] = V(passive) ? 0.0
                             : force + V(motor_noise) * fabs(force) * S(motor_noise)[k] +
                                   (V(tremor_amplitude) > 0.0 /* else sin(inf) at t >= 1e307 */
                                        ? V(tremor_amplitude) * sin(TWO_PI * V(tremor_frequency) * t + S(tremor_phase)[k])
                                        : 0.0);
        V(stiffness)[k] = 0.0;
        V(F_d)[k] = 0.0;
    }
    if (V(mode) == MODE_LIMB_IMPEDANCE) {
        double xe[M], xde[M];
        intended_location(c, t, S(path_phase), xe, xde);
        for (k = 0; k < M; k++) {
            V(intention)[k] = xe[k];
            V(stiffness)[k] = stiffness_now(c, k, t);
            V(F_d)[k] = V(fd_a)[k] + V(fd_b)[k] * t;
        }
    }
}

/* A restored state: the delay fits the ring buffer, the next sample follows the glue's
 * step count, every number is finite and, past initialization, the generator can go on
 * (that the delay is the parameters' is model_derive_state's). */
fmi2Status model_validate_state(Instance *c, int initialized)
{
    fmi2Status st;
    int j;
    char why[160];
    st = fmu_state_require(c, S(delay_samples) >= 0 && S(delay_samples) <= DELAY_CAPACITY - 1, "delay_samples",
                           "is outside the ring buffer [0, 1023]");
    snprintf(why, sizeof why, "= %llu is beyond the step count %llu + 1", (unsigned long long)S(next),
             (unsigned long long)c->core.ticks);
    st = fmu_worst(st, fmu_state_require(c, S(next) <= c->core.ticks + 1, "next", why));
    st = fmu_worst(st, fmu_state_require(c, S(decay) >= 0.0 && S(decay) <= 1.0, "decay", "is outside [0, 1]"));
    for (j = 0; j < DELAY_CAPACITY && st <= fmi2Warning; j++) {
        st = fmu_worst(st, fmu_state_finite(c, S(seen)[j].t, M, "seen.t"));
        st = fmu_worst(st, fmu_state_finite(c, S(seen)[j].td, M, "seen.td"));
        st = fmu_worst(st, fmu_state_finite(c, S(seen)[j].tdd, M, "seen.tdd"));
    }
    st = fmu_worst(st, fmu_state_finite(c, S(u_cmd), M, "u_cmd"));
    st = fmu_worst(st, fmu_state_finite(c, S(motor_noise), M, "motor_noise"));
    st = fmu_worst(st, fmu_state_finite(c, S(tremor_phase), M, "tremor_phase"));
    st = fmu_worst(st, fmu_state_finite(c, &S(path_phase), 1, "path_phase"));
    st = fmu_worst(st, fmu_state_finite(c, &S(dk_freq)[0][0], 3 * M, "dk_freq"));
    st = fmu_worst(st, fmu_state_finite(c, &S(dk_phase)[0][0], 3 * M, "dk_phase"));
    if (!initialized) return st;
    return fmu_worst(st, FMU_STATE_RNG(c, S(rng), "rng"));
}

/* What the parameters and the seed give at initialization and no step changes: the delay
 * in samples, the activation's step response, the tremor phases and Delta K's sinusoids
 * (rad, Hz, of order one; decay relative only, it may be tiny). */
static const FmuDerivedField DERIVED[] = {
    FMU_DERIVED_INT(delay_samples), FMU_DERIVED_REAL(decay, 0.0), FMU_DERIVED_REAL(tremor_phase, 1.0),
    FMU_DERIVED_REAL(dk_freq, 1.0), FMU_DERIVED_REAL(dk_phase, 1.0)};

/* Initialization itself, on the copy: it draws the tremor phases and Delta K's sinusoids
 * from the seed after the noise of the samples seen before the start, so the draws are
 * those of model_initialize only if everything is drawn again in its order. */
fmi2Status model_derive_state(Instance *c, const FmuDerivedField **fields, size_t *n)
{
    *fields = DERIVED;
    *n = sizeof DERIVED / sizeof DERIVED[0];
    return model_initialize(c);
}

/* One sample (substep above); a command that is not finite (huge inputs) discards the
 * step and leaves the state as it was: everything after the ring buffer, and the ring
 * buffer's slot the sample wrote. */
fmi2Status model_substep(Instance *c, double t, double h)
{
    char rest[sizeof(ModelState) - offsetof(ModelState, next)];
    uint64_t slot = (c->core.ticks + (uint64_t)llround((t - fmu_time(c)) / h)) % DELAY_CAPACITY;
    TargetSample seen = S(seen)[slot];
    fmi2Status st;
    int k;
    memcpy(rest, (char *)&c->core.s + offsetof(ModelState, next), sizeof rest);
    st = substep(c, t, h);
    for (k = 0; k < M; k++) {
        char what[48];
        double bad = S(u_cmd)[k];
        if (isfinite(bad)) continue;
        memcpy((char *)&c->core.s + offsetof(ModelState, next), rest, sizeof rest);
        S(seen)[slot] = seen;
        snprintf(what, sizeof what, "output u[%d]", k + 1); /* the motor command is u's source */
        return fmu_discard_nonfinite(c, what, bad);
    }
    return st;
}
