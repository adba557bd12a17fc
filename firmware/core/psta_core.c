/*
 * psta_core.c -- init / reset / step of the controllers and the guard around them
 * (src/psta/controllers/safety.py): a non-finite input never reaches the actuators.
 */
#include "psta_internal.h"

static int finite_positive(float x) { return isfinite(x) && x > 0.0f; }
static int in_unit(float x) { return x > 0.0f && x <= 1.0f; }

static int law_ok(const psta_law_params_t *l)
{
    return finite_positive(l->B) && l->F > 0.0f && finite_positive(l->h) && l->K >= 0.0f
           && l->H >= 0.0f && l->F1 >= 0.0f && l->F2 >= 0.0f && l->L >= 0.0f
           && isfinite(l->K) && isfinite(l->H) && isfinite(l->F1) && isfinite(l->F2)
           && isfinite(l->L) && !isnan(l->F);
}

static int32_t check_params(const psta_params_t *p)
{
    int i;
    if (p->kind < PSTA_KIND_PSTA || p->kind > PSTA_KIND_PSTA_OBS)
        return PSTA_ERR_KIND;
    if (p->scheme < PSTA_SCHEME_IMPLICIT || p->scheme > PSTA_SCHEME_EXPLICIT)
        return PSTA_ERR_SCHEME;
    if (!finite_positive(p->dt))
        return PSTA_ERR_DT;
    if (!finite_positive(p->mass) || !finite_positive(p->g))
        return PSTA_ERR_MASS;
    for (i = 0; i < 3; ++i)
        if (!finite_positive(p->J[4 * i]))
            return PSTA_ERR_INERTIA;
    for (i = 0; i < 3; ++i)
        if (!law_ok(&p->pos[i]) || !law_ok(&p->att[i]))
            return PSTA_ERR_LAW;
    if (!(p->thrust_max > 0.0f) || !(p->thrust_min <= p->thrust_max)
        || !(p->model_thrust_min <= p->model_thrust_max))
        return PSTA_ERR_THRUST;
    if (p->rotors && (p->n_rotors < 1 || p->n_rotors > PSTA_MAX_ROTORS))
        return PSTA_ERR_ROTORS;
    if (!(p->omega_d_max > 0.0f) || !(p->omega_d_alpha > 0.0f && p->omega_d_alpha <= 1.0f)
        || (p->omega_d_analytic && !p->omega_d_from_reference))
        return PSTA_ERR_OMEGA_D;
    if (p->kind == PSTA_KIND_PSTA_OBS
        && !(p->K_f > 0.0f && p->K_f * p->dt < 2.0f && p->K_M > 0.0f && p->K_M * p->dt < 2.0f))
        return PSTA_ERR_OBSERVER;
    if (p->motor_lead
        && !(p->rotors && in_unit(p->motor_alpha_up) && in_unit(p->motor_alpha_down)
             && in_unit(p->motor_alpha_lead) && finite_positive(p->rotor_speed_max)))
        return PSTA_ERR_MOTOR_LEAD;
    return PSTA_OK;
}

void psta_reset(psta_state_t *s, const psta_params_t *p)
{
    int i, ok = s->params_ok;
    for (i = 0; i < 3; ++i) {
        psta_law1d_init(&s->pos[i]);
        psta_law1d_init(&s->att[i]);
        s->w_d[i] = s->wdot_d[i] = 0.0f;
        s->f_hat[i] = s->M_hat[i] = s->sum_f[i] = s->sum_m[i] = 0.0f;
        s->p0[i] = s->q0[i] = s->prev_moment[i] = s->w_prev[i] = s->last_moment[i] = 0.0f;
    }
    for (i = 0; i < 9; ++i)
        s->R_d[i] = s->R_prev[i] = (i % 4) == 0 ? 1.0f : 0.0f; /* identity */
    for (i = 0; i < PSTA_MAX_ROTORS; ++i)
        s->rotor_speed[i] = p->rotor_speed_hover[i];
    s->started = 0;
    s->obs_started = 0;
    s->prev_thrust = p->mass * p->g;   /* the observer's "previous command": hover */
    s->last_thrust = p->hover_thrust;  /* the guard's safe command before the first step */
    s->faults = 0u;
    s->params_ok = ok;
}

int32_t psta_init(psta_state_t *s, const psta_params_t *p)
{
    int32_t code;
    if (!s || !p)
        return PSTA_ERR_NULL;
    code = check_params(p);
    s->params_ok = code == PSTA_OK;
    psta_reset(s, p);
    return code;
}

/* every field of m and r finite (psta_nonfinite3: one subtraction and one addition each) */
static int inputs_finite(const psta_measurement_t *m, const psta_reference_t *r)
{
    float zero = psta_nonfinite3(m->p) + psta_nonfinite3(m->v) + psta_nonfinite3(&m->R[0])
                 + psta_nonfinite3(&m->R[3]) + psta_nonfinite3(&m->R[6])
                 + psta_nonfinite3(m->w) + psta_nonfinite3(r->p) + psta_nonfinite3(r->v)
                 + psta_nonfinite3(r->a) + psta_nonfinite3(r->j) + (r->yaw - r->yaw)
                 + (r->yaw_rate - r->yaw_rate);
    return zero == 0.0f;
}

/*
 * The motor lead (psta.controllers.motor_lead.lead_step): per rotor, the speed of the
 * controller's wrench Omega_d = sqrt(clip(A^-1 [f; M], 0, Omega_max^2)), the command
 * Omega_c = clip(Omega_hat + a_r / a_m (Omega_d - Omega_hat), 0, Omega_max) (a_m = a_up when
 * speeding up, a_down otherwise), the model Omega_hat += a_m (Omega_c - Omega_hat); the
 * wrench sent is A Omega_c^2, summed over the rotors in their order as the rotors are led.
 */
static void motor_lead(const psta_params_t *p, psta_state_t *s, float *thrust, float moment[3])
{
    const float w_max = p->rotor_speed_max, sq_max = w_max * w_max;
    const float a_up = p->motor_alpha_up, a_down = p->motor_alpha_down;
    const float gain_up = p->motor_alpha_lead / a_up, gain_down = p->motor_alpha_lead / a_down;
    const float f = *thrust, mx = moment[0], my = moment[1], mz = moment[2];
    float out0 = 0.0f, out1 = 0.0f, out2 = 0.0f, out3 = 0.0f;
    int r;
    for (r = 0; r < p->n_rotors; ++r) {
        const float *row = &p->allocation_inv[4 * r];
        const float speed = s->rotor_speed[r];
        const float sq = row[0] * f + row[1] * mx + row[2] * my + row[3] * mz;
        const float target = sqrtf(psta_clip(sq, 0.0f, sq_max));
        const int up = target > speed;
        const float sent = psta_clip(speed + (up ? gain_up : gain_down) * (target - speed), 0.0f,
                                     w_max);
        const float sent_sq = sent * sent;
        s->rotor_speed[r] = speed + (up ? a_up : a_down) * (sent - speed);
        out0 += p->allocation[r] * sent_sq;
        out1 += p->allocation[PSTA_MAX_ROTORS + r] * sent_sq;
        out2 += p->allocation[2 * PSTA_MAX_ROTORS + r] * sent_sq;
        out3 += p->allocation[3 * PSTA_MAX_ROTORS + r] * sent_sq;
    }
    *thrust = out0;
    moment[0] = out1;
    moment[1] = out2;
    moment[2] = out3;
}

static uint32_t hold(psta_state_t *s, psta_output_t *out, uint32_t flag)
{
    int i;
    s->faults += 1u;
    out->thrust = s->last_thrust;
    for (i = 0; i < 3; ++i)
        out->moment[i] = s->last_moment[i];
    out->flags = flag;
    return flag;
}

uint32_t psta_step(const psta_params_t *p, psta_state_t *s, const psta_measurement_t *m,
                   const psta_reference_t *r, psta_output_t *out)
{
    float thrust, moment[3];
    uint32_t flags;
    int i;
    if (!s->params_ok)
        return hold(s, out, PSTA_FLAG_BAD_PARAMS);
    if (!inputs_finite(m, r))
        return hold(s, out, PSTA_FLAG_HELD_INPUT);
    /* the controllers commit their new state only with a finite command */
    if (p->kind == PSTA_KIND_PSTA_OBS) {
        flags = psta_obs_step(p, s, m, r, &thrust, moment);
    } else {
        static const float zero[3] = {0.0f, 0.0f, 0.0f};
        flags = psta_cascade_step(p, s, m, r, zero, zero, &thrust, moment);
    }
    if (flags & PSTA_FLAG_HELD_OUTPUT)
        return hold(s, out, PSTA_FLAG_HELD_OUTPUT);
    if (p->motor_lead)
        motor_lead(p, s, &thrust, moment);
    s->last_thrust = out->thrust = thrust;
    for (i = 0; i < 3; ++i)
        s->last_moment[i] = out->moment[i] = moment[i];
    out->flags = flags;
    return flags;
}

void psta_quat_to_rotation(const float q_in[4], float R[9])
{
    float n = sqrtf(q_in[0] * q_in[0] + q_in[1] * q_in[1] + q_in[2] * q_in[2]
                    + q_in[3] * q_in[3]);
    float w = q_in[0] / n, x = q_in[1] / n, y = q_in[2] / n, z = q_in[3] / n;
    R[0] = 1.0f - 2.0f * (y * y + z * z);
    R[1] = 2.0f * (x * y - w * z);
    R[2] = 2.0f * (x * z + w * y);
    R[3] = 2.0f * (x * y + w * z);
    R[4] = 1.0f - 2.0f * (x * x + z * z);
    R[5] = 2.0f * (y * z - w * x);
    R[6] = 2.0f * (x * z - w * y);
    R[7] = 2.0f * (y * z + w * x);
    R[8] = 1.0f - 2.0f * (x * x + y * y);
}

const char *psta_error_name(int32_t code)
{
    switch (code) {
    case PSTA_OK: return "ok";
    case PSTA_ERR_NULL: return "null pointer";
    case PSTA_ERR_KIND: return "kind";
    case PSTA_ERR_SCHEME: return "scheme";
    case PSTA_ERR_DT: return "dt";
    case PSTA_ERR_MASS: return "mass";
    case PSTA_ERR_INERTIA: return "J";
    case PSTA_ERR_LAW: return "pos/att law gains";
    case PSTA_ERR_THRUST: return "thrust_min/thrust_max";
    case PSTA_ERR_ROTORS: return "n_rotors";
    case PSTA_ERR_OBSERVER: return "K_f/K_M";
    case PSTA_ERR_OMEGA_D: return "omega_d_max/omega_d_alpha/omega_d_analytic";
    case PSTA_ERR_MOTOR_LEAD: return "motor_lead/motor_alpha_*/rotor_speed_max";
    default: return "unknown";
    }
}
