/*
 * psta_cascade.c -- the cascaded proxy-based controller of the paper's Section III-C
 * (src/psta/controllers/cascade.py), generic over the 1-D law (PSTA or PSMC).
 *
 * Outer loop (world, per axis): sigma_tran = phi(p_d - p) + H (v_d - v),
 *   a_des = LAW(sigma_tran) + g e3 + a_d (erratum 6), thrust f_u = m a_des . R e3,
 * with vertical priority, the horizontal reserve, the tilt limit and braking shaping fed
 * back to the laws as run-time bounds.  Desired attitude R_d (Lee et al. 2010) and omega_d.
 * Inner loop (body, per axis): e_R = 1/2 (R_d^T R - R^T R_d)^vee, e_w = w - R^T R_d w_d,
 *   sigma_rot = -(phi(e_R) + H e_w) (errata 7, 8), M_u = J LAW(sigma_rot) + w x J w + ff.
 */
#include "psta_internal.h"

/* the 1-D law of params.kind, split at its bounds (psta_law.c) */
PSTA_INLINE void law_propose(const psta_params_t *p, const psta_law_params_t *lp,
                             const psta_law_state_t *s, float sigma, psta_law_free_t *f)
{
    if (p->kind == PSTA_KIND_PSMC)
        psmc_law_propose(lp, s, sigma, f);
    else
        psta_law_propose(lp, s, p->scheme, sigma, f);
}

PSTA_INLINE float law_bound(const psta_params_t *p, const psta_law_params_t *lp,
                            const psta_law_state_t *s, const psta_law_free_t *f, float lo,
                            float hi, psta_law_state_t *next, int *sat)
{
    if (p->kind == PSTA_KIND_PSMC)
        return psmc_law_bound(lp, s, f, lo, hi, next, sat);
    return psta_law_bound(lp, s, p->scheme, f, lo, hi, next, sat);
}

/*
 * Outer loop (cascade.position_loop): the position laws' next states and a_des (world,
 * m/s^2).  accel_ff (m/s^2) joins the feed-forward (-f_hat / m from the observer).
 */
static uint32_t position_loop(const psta_params_t *p, const psta_law_state_t pos[3],
                              const psta_measurement_t *m, const psta_reference_t *r,
                              const float accel_ff[3], float a_des[3],
                              psta_law_state_t next[3])
{
    psta_envelope_t env;
    float H[3], e[3], phi[3], a_brake[3], sigma[3], ff[3], u_free[2], a_xy[2];
    float lo, hi, u_z, a_z, ceiling, n_xy, scale, u_xy[2];
    int i, sat, limited;
    psta_law_free_t free_xy[2], free_z;

    for (i = 0; i < 3; ++i)
        H[i] = p->pos[i].H;
    env.a_top = p->thrust_max / p->mass;
    env.a_floor = p->thrust_min / p->mass;
    env.g = p->g;
    env.tan_tilt = p->tan_tilt_max;
    psta_envelope_derive(&env, p->horizontal_reserve);
    for (i = 0; i < 3; ++i)
        e[i] = r->p[i] - m->p[i]; /* e = p_d - p */
    /* 1. the error shaped for braking (control_math.shaped_error) */
    psta_shaped_error(e, H, &env, p->braking, phi, a_brake);
    for (i = 0; i < 3; ++i) {
        sigma[i] = phi[i] + H[i] * (r->v[i] - m->v[i]);             /* sigma_tran */
        ff[i] = r->a[i] + (i == 2 ? p->g : 0.0f) + accel_ff[i];      /* erratum 6 */
    }
    /* 2. a dry run of the horizontal laws: their unlimited demand (kept if not limited) */
    for (i = 0; i < 2; ++i) {
        law_propose(p, &p->pos[i], &pos[i], sigma[i], &free_xy[i]);
        u_free[i] = law_bound(p, &p->pos[i], &pos[i], &free_xy[i], -INFINITY, INFINITY,
                              &next[i], &sat);
        a_xy[i] = ff[i] + u_free[i];
    }
    n_xy = sqrtf(a_xy[0] * a_xy[0] + a_xy[1] * a_xy[1]);
    /* 3. the vertical law inside vertical_bounds, raised by descent_floor */
    psta_vertical_bounds(n_xy, &env, &lo, &hi);
    lo = psta_descent_floor(lo, e[2], m->v[2] - r->v[2], ff[2], H[2], a_brake[2], &env,
                            p->approach_ratio);
    law_propose(p, &p->pos[2], &pos[2], sigma[2], &free_z);
    u_z = law_bound(p, &p->pos[2], &pos[2], &free_z, lo - ff[2], hi - ff[2], &next[2], &sat);
    a_z = ff[2] + u_z;
    /* 4. the horizontal laws with their output projected onto lateral_ceiling(a_z): the
     * same unsaturated step, bounded again */
    ceiling = psta_lateral_ceiling(a_z, env.a_top, env.tan_tilt);
    limited = n_xy > ceiling;
    scale = limited ? ceiling / n_xy : 1.0f;
    for (i = 0; i < 2; ++i) {
        float target = a_xy[i] * scale - ff[i];
        u_xy[i] = limited ? law_bound(p, &p->pos[i], &pos[i], &free_xy[i], target, target,
                                      &next[i], &sat)
                          : u_free[i];
        a_des[i] = ff[i] + u_xy[i];
    }
    a_des[2] = a_z;
    return limited ? PSTA_FLAG_TILT_LIMIT : 0u;
}

uint32_t psta_cascade_step(const psta_params_t *p, psta_state_t *s,
                           const psta_measurement_t *m, const psta_reference_t *r,
                           const float f_ff[3], const float m_ff[3], float *thrust_out,
                           float moment_out[3])
{
    float accel_ff[3], a_des[3], thrust_raw, thrust, R_d[9], a_ff[3], R_an[9];
    const float *R_ff;
    float w_ff[3], RtR[9], diff[3], raw[3], nrm, shrink, w_d[3], e_R[3], RdtR[9], t[3];
    float w_d_body[3], e_w[3], H[3], Jd[3], sigma_rot[3], wdot_d[3], ff_att[3], Jw[3], gyro[3];
    float rp_prev[2], head[3], m_max[3], alpha[3], b1[3];
    psta_law_state_t pos_next[3], att_next[3];
    psta_law_free_t f;
    uint32_t flags;
    int i, sat;

    for (i = 0; i < 3; ++i)
        accel_ff[i] = -f_ff[i] / p->mass;
    flags = position_loop(p, s->pos, m, r, accel_ff, a_des, pos_next);

    /* thrust f_u = m a_des . R e3, clipped to [thrust_min, thrust_max] */
    thrust_raw = p->mass * (a_des[0] * m->R[2] + a_des[1] * m->R[5] + a_des[2] * m->R[8]);
    thrust = psta_clip_nan(thrust_raw, p->thrust_min, p->thrust_max);
    if (thrust != thrust_raw)
        flags |= PSTA_FLAG_THRUST_LIMIT;

    /* desired attitude R_d (Lee et al. 2010), its heading shared with omega_d's attitude */
    psta_heading(r->yaw, b1);
    psta_desired_attitude(a_des, b1, R_d);

    /* omega_d: its source attitude R_ff -- the command R_d, the reference's own attitude,
     * or the reference plus the cancelled wrench estimate -- and its rate */
    for (i = 0; i < 3; ++i)
        a_ff[i] = r->a[i] + (i == 2 ? p->g : 0.0f)
                  - (float)p->omega_d_include_estimate * f_ff[i] / p->mass;
    if (p->omega_d_from_reference || p->omega_d_analytic)
        psta_desired_attitude_rate(a_ff, b1, r->j, r->yaw_rate, R_an, w_ff);
    R_ff = p->omega_d_from_reference ? R_an : R_d;
    if (p->omega_d_analytic) {
        /* the feed-forward attitude's exact rate along (jerk, yaw rate) */
        for (i = 0; i < 3; ++i)
            raw[i] = w_ff[i];
    } else {
        /* finite difference: log(R_d,prev^T R_ff) / dt */
        psta_mat_t_mat(s->R_d, R_ff, RtR);
        psta_so3_log(RtR, diff);
        for (i = 0; i < 3; ++i)
            raw[i] = diff[i] / p->dt * (float)s->started;
    }
    nrm = psta_norm3(raw);
    shrink = psta_min(1.0f, p->omega_d_max / psta_max(nrm, 1e-12f));
    for (i = 0; i < 3; ++i)
        raw[i] = raw[i] * shrink;
    /* w_d and its rate dw_d/dt from the critically damped filter (omega_d_filter_s) */
    psta_rate_filter(s->w_d, s->wdot_d, raw, p->omega_d_alpha, p->dt, w_d, wdot_d);
    for (i = 0; i < 3; ++i)
        wdot_d[i] = wdot_d[i] * (float)s->started;

    /* attitude errors: e_R = vee(R_d^T R) (actual - desired), e_w = w - R^T R_d w_d */
    psta_mat_t_mat(R_d, m->R, RdtR);
    psta_vee(RdtR, e_R);
    psta_mat_t_vec(RdtR, w_d, w_d_body); /* R^T R_d w_d, R^T R_d = (R_d^T R)^T */
    for (i = 0; i < 3; ++i) {
        e_w[i] = m->w[i] - w_d_body[i];
        H[i] = p->att[i].H;
        Jd[i] = p->J[4 * i];
    }
    /* sigma_rot = -(phi(e_R) + H e_w), phi braking-shaped at e0 = b M_max / J H^2
     * (erratum 7: the sign) */
    for (i = 0; i < 3; ++i) {
        float e0 = p->braking[3] * p->moment_max[i] / Jd[i] * H[i] * H[i];
        sigma_rot[i] = -(psta_braking_shape(e_R[i], e0) + H[i] * e_w[i]);
    }

    /* Lee et al. 2010's feed-forward: J (R^T R_d dw_d/dt - w x R^T R_d w_d), clipped at
     * b M_max (control_math.rotation_feedforward) */
    {
        float a[3], c[3], d[3];
        psta_mat_t_vec(RdtR, wdot_d, a);
        psta_cross3(m->w, w_d_body, c);
        for (i = 0; i < 3; ++i)
            d[i] = a[i] - c[i];
        psta_mat_vec(p->J, d, ff_att);
        for (i = 0; i < 3; ++i) {
            float lim = p->braking[3] * p->moment_max[i];
            ff_att[i] = psta_clip(ff_att[i], -lim, lim);
        }
    }
    /* gyro = w x J w - M_hat + ff (the gyroscopic feed-forward of Lee et al.) */
    psta_mat_vec(p->J, m->w, Jw);
    psta_cross3(m->w, Jw, t);
    for (i = 0; i < 3; ++i)
        gyro[i] = t[i] - m_ff[i] + (float)p->angular_ff * ff_att[i];

    /* the moment the rotors can still make at this thrust bounds the attitude laws */
    {
        float u_prev[3] = {s->att[0].u, s->att[1].u, s->att[2].u}, Ju[3];
        psta_mat_vec(p->J, u_prev, Ju);
        rp_prev[0] = Ju[0] + gyro[0]; /* the previous step's roll and pitch moments */
        rp_prev[1] = Ju[1] + gyro[1];
    }
    psta_moment_headroom(p, thrust, rp_prev, head);
    for (i = 0; i < 3; ++i) {
        m_max[i] = psta_min(p->moment_max[i], head[i]);
        law_propose(p, &p->att[i], &s->att[i], sigma_rot[i], &f);
        alpha[i] = law_bound(p, &p->att[i], &s->att[i], &f, (-m_max[i] - gyro[i]) / Jd[i],
                             (m_max[i] - gyro[i]) / Jd[i], &att_next[i], &sat);
        if (sat)
            flags |= PSTA_FLAG_MOMENT_LIMIT;
    }
    /* M_u = J alpha + gyro */
    psta_mat_vec(p->J, alpha, t);
    for (i = 0; i < 3; ++i)
        moment_out[i] = t[i] + gyro[i];
    *thrust_out = thrust;
    /* a non-finite command is dropped with the step's new state (safety.guarded) */
    if ((thrust - thrust) + psta_nonfinite3(moment_out) != 0.0f)
        return flags | PSTA_FLAG_HELD_OUTPUT;

    for (i = 0; i < 3; ++i) {
        s->pos[i] = pos_next[i];
        s->att[i] = att_next[i];
        s->w_d[i] = w_d[i];
        s->wdot_d[i] = wdot_d[i];
    }
    for (i = 0; i < 9; ++i)
        s->R_d[i] = R_ff[i];
    s->started = 1;
    return flags;
}
