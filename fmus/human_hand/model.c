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
 * Output: u_out = s u + motor_noise |s u| xi + A sin(2 pi f t + phi), s = strength. */
#include <math.h>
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
    return fmi2OK;
}

fmi2Status model_substep(Instance *c, double t, double h)
{
    double p[M], v[M], a[M];
    uint64_t k = c->core.ticks + (uint64_t)llround((t - fmu_time(c)) / h);
    int i;
    record_target(c, k);
    S(next) = k + 1;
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
                                   V(tremor_amplitude) * sin(TWO_PI * V(tremor_frequency) * t + S(tremor_phase)[k]);
    }
}
