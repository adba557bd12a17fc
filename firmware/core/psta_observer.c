/*
 * psta_observer.c -- PSTA-obs: the generalised-momentum observer of Ruggiero et al.
 * (ICRA 2014) in discrete time, its estimate fed forward into the PSTA cascade
 * (src/psta/controllers/observer.py).
 *
 *   f_hat_k = K_f (m v_k - m v_0 - sum_{j<k} h (f_u,j 1/2 (R_j + R_{j+1}) e3 - m g e3 + f_hat_j))
 *   M_hat_k = K_M (J w_k - J w_0 - sum_{j<k} h (M_u,j - 1/2 (w_j x J w_j + w_{j+1} x J w_{j+1})
 *                                             + M_hat_j))
 * (world N, body N m; trapezoidal over the held step), the "known" wrench being the previous
 * command as the nominal actuators can produce it (achievable()).  The cascade cancels the
 * estimate: a_des += -f_hat / m, M_u += -M_hat.
 */
#include "psta_internal.h"

/* the wrench the nominal actuators make of a command: A clip(A^-1 [f; M], 0, Omega_max^2),
 * then the model's clamps (observer.achievable, quadrotor.clamp_wrench) */
static void achievable(const psta_params_t *p, float thrust, const float moment[3],
                       float *thrust_out, float moment_out[3])
{
    float vec[4] = {thrust, moment[0], moment[1], moment[2]}, out[4], sq[PSTA_MAX_ROTORS];
    int r, k;
    if (p->rotors) {
        for (r = 0; r < p->n_rotors; ++r) {
            const float *row = &p->allocation_inv[4 * r];
            float x = row[0] * vec[0] + row[1] * vec[1] + row[2] * vec[2] + row[3] * vec[3];
            sq[r] = psta_clip(x, 0.0f, p->rotor_sq_max);
        }
        for (k = 0; k < 4; ++k) {
            float acc = 0.0f;
            for (r = 0; r < p->n_rotors; ++r)
                acc += p->allocation[PSTA_MAX_ROTORS * k + r] * sq[r];
            out[k] = acc;
        }
    } else {
        for (k = 0; k < 4; ++k)
            out[k] = vec[k];
    }
    *thrust_out = psta_clip(out[0], p->model_thrust_min, p->model_thrust_max);
    for (k = 0; k < 3; ++k)
        moment_out[k] = psta_clip(out[k + 1], -p->model_moment_max[k], p->model_moment_max[k]);
}

/* the observer's part of the state after this step (committed with the cascade's) */
typedef struct {
    float f_hat[3], M_hat[3], sum_f[3], sum_m[3], p0[3], q0[3];
} observer_next_t;

/* the wrench estimate at this step (observer.observer_update) */
static void observer_update(const psta_params_t *p, const psta_state_t *s,
                            const psta_measurement_t *m, observer_next_t *o)
{
    const float h = p->dt, mass = p->mass, go = (float)s->obs_started;
    float axis[3], gyro[3], Jw_prev[3], Jw[3], c_prev[3], c_now[3], p_now;
    int i;
    for (i = 0; i < 3; ++i) /* thrust axis over the held step: 1/2 (R_prev + R) e3 */
        axis[i] = 0.5f * (s->R_prev[3 * i + 2] + m->R[3 * i + 2]);
    psta_mat_vec(p->J, s->w_prev, Jw_prev);
    psta_mat_vec(p->J, m->w, Jw);
    psta_cross3(s->w_prev, Jw_prev, c_prev);
    psta_cross3(m->w, Jw, c_now);
    for (i = 0; i < 3; ++i) {
        float known_f, known_M;
        gyro[i] = 0.5f * (c_prev[i] + c_now[i]);
        known_f = s->prev_thrust * axis[i] - (i == 2 ? mass * p->g : 0.0f);
        known_M = s->prev_moment[i] - gyro[i];
        o->sum_f[i] = go * (s->sum_f[i] + h * (known_f + s->f_hat[i]));
        o->sum_m[i] = go * (s->sum_m[i] + h * (known_M + s->M_hat[i]));
        p_now = mass * m->v[i];                      /* momentum, kg m/s */
        o->p0[i] = s->obs_started ? s->p0[i] : p_now; /* Jw: angular momentum, body */
        o->q0[i] = s->obs_started ? s->q0[i] : Jw[i];
        o->f_hat[i] = p->K_f * (p_now - o->p0[i] - o->sum_f[i]);
        o->M_hat[i] = p->K_M * (Jw[i] - o->q0[i] - o->sum_m[i]);
    }
}

uint32_t psta_obs_step(const psta_params_t *p, psta_state_t *s, const psta_measurement_t *m,
                       const psta_reference_t *r, float *thrust, float moment[3])
{
    observer_next_t o;
    uint32_t flags;
    int i;
    observer_update(p, s, m, &o);
    flags = psta_cascade_step(p, s, m, r, o.f_hat, o.M_hat, thrust, moment);
    if (flags & PSTA_FLAG_HELD_OUTPUT)
        return flags; /* the cascade dropped its step: drop the observer's too */
    for (i = 0; i < 3; ++i) {
        s->f_hat[i] = o.f_hat[i];
        s->M_hat[i] = o.M_hat[i];
        s->sum_f[i] = o.sum_f[i];
        s->sum_m[i] = o.sum_m[i];
        s->p0[i] = o.p0[i];
        s->q0[i] = o.q0[i];
    }
    achievable(p, *thrust, moment, &s->prev_thrust, s->prev_moment);
    for (i = 0; i < 9; ++i)
        s->R_prev[i] = m->R[i];
    for (i = 0; i < 3; ++i)
        s->w_prev[i] = m->w[i];
    s->obs_started = 1;
    return flags;
}
