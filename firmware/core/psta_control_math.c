/*
 * psta_control_math.c -- thrust budget, tilt limit, error shaping, desired attitude and its
 * rate, SO(3) logarithm and the rotors' moment headroom.
 *
 * One function per function of src/psta/controllers/control_math.py (and
 * src/psta/geometry/so3.py's log), same names without the "psta_" prefix, same order of
 * operations; accelerations per unit mass in m/s^2, world frame z up.
 */
#include "psta_internal.h"

/* a_side = min(sqrt(a_top^2 - g^2), g tan(theta_max)): lateral acceleration at hover */
float psta_lateral_budget(float a_top, float g, float tan_tilt)
{
    return psta_min(sqrtf(psta_max(a_top * a_top - g * g, 0.0f)), g * tan_tilt);
}

/* sqrt(a_top^2 - min(d_xy, r)^2): vertical priority with a horizontal reserve */
static float vertical_ceiling(float demand_xy, float a_top, float reserve)
{
    float r = psta_min(demand_xy, reserve);
    return sqrtf(psta_max(a_top * a_top - r * r, 0.0f));
}

/* hi = sqrt(a_top^2 - min(d, r)^2), lo = min(hi, max(a_floor, min(d, a_side) / tan)) */
void psta_vertical_bounds(float demand_xy, const psta_envelope_t *env, float *lo, float *hi)
{
    float top = vertical_ceiling(demand_xy, env->a_top, env->reserve);
    float low = psta_max(env->a_floor, psta_min(demand_xy, env->side)
                                           * (1.0f / psta_max(env->tan_tilt, 1e-12f)));
    *lo = psta_min(low, top);
    *hi = top;
}

/* min(sqrt(a_top^2 - a_z^2), a_z tan(theta_max)): what the horizontal command may use */
float psta_lateral_ceiling(float a_z, float a_top, float tan_tilt)
{
    float thrust_xy = sqrtf(psta_max(a_top * a_top - a_z * a_z, 0.0f));
    return psta_min(thrust_xy, psta_max(a_z, 0.0f) * tan_tilt);
}

/* phi(e) = e for |e| <= e0, sgn(e) sqrt(2 e0 |e| - e0^2) beyond (the square-root shaping) */
/*
 * Critically damped low-pass of a rate that gives its derivative too (control_math.rate_filter):
 * backward Euler of tau^2 w'' + 2 tau w' + w = raw, alpha = dt / (tau + dt),
 * w'_k = (1 - alpha)^2 w'_{k-1} + alpha^2 / dt (raw - w_{k-1}), w_k = w_{k-1} + dt w'_k
 * (evaluated as alpha^2 raw + (1 - alpha^2) w_{k-1} + dt (1 - alpha)^2 w'_{k-1}).
 */
void psta_rate_filter(const float w0[3], const float wdot0[3], const float raw[3], float alpha,
                      float dt, float w[3], float wdot[3])
{
    const float keep = (1.0f - alpha) * (1.0f - alpha), gain = alpha * alpha;
    int i;
    for (i = 0; i < 3; ++i) {
        wdot[i] = keep * wdot0[i] + gain / dt * (raw[i] - w0[i]);
        w[i] = gain * raw[i] + (1.0f - gain) * w0[i] + dt * keep * wdot0[i];
    }
}

float psta_braking_shape(float e, float e0)
{
    int big = fabsf(e) > e0;
    float root = sqrtf(big ? 2.0f * e0 * fabsf(e) - e0 * e0 : 1.0f);
    return big ? psta_sign(e) * root : e;
}

/* the envelope's lateral budget, horizontal reserve and braking decelerations, m/s^2 */
void psta_envelope_derive(psta_envelope_t *env, float horizontal_reserve)
{
    env->side = psta_lateral_budget(env->a_top, env->g, env->tan_tilt);
    env->reserve = horizontal_reserve * env->side;
    env->up = psta_max(vertical_ceiling(env->reserve, env->a_top, env->reserve) - env->g, 0.0f);
    env->down = psta_max(env->g - env->a_floor, 0.0f);
}

/* phi = braking_shape(e, b a_brake H^2) per axis; a_brake for z by the target's side */
void psta_shaped_error(const float e[3], const float H[3], const psta_envelope_t *env,
                       const float braking[3], float phi[3], float a_brake[3])
{
    int i;
    a_brake[0] = braking[0] * env->side;
    a_brake[1] = braking[1] * env->side;
    a_brake[2] = braking[2] * (e[2] < 0.0f ? env->up : env->down);
    for (i = 0; i < 3; ++i)
        phi[i] = psta_braking_shape(e[i], a_brake[i] * H[i] * H[i]);
}

/* a_go = (1 - w) a_full + w min(a_full, kappa a_brake), w = clip(de_toward / v_eps, 0, 1) */
static float approach_limit(float e, float v_rel, float full, float brake, float ratio,
                            float v_eps)
{
    float w = psta_clip(psta_sign(e) * v_rel / psta_max(v_eps, 1e-9f), 0.0f, 1.0f);
    return (1.0f - w) * full + w * psta_min(full, ratio * brake);
}

/* lo raised in a descent toward the target (e_z < 0): no faster than the braking allows */
float psta_descent_floor(float lo, float e_z, float v_rel_z, float ff_z, float H_z,
                         float a_brake_z, const psta_envelope_t *env, float ratio)
{
    float go = approach_limit(-e_z, -v_rel_z, ff_z - lo, env->up, ratio, a_brake_z * H_z);
    return e_z < 0.0f ? psta_max(lo, ff_z - go) : lo;
}

/*
 * Lee et al. 2010: b3 = f/|f|, b1 = (cos psi, sin psi, 0), b2 = b3 x b1 / |.|,
 * R_d = [b2 x b3, b2, b3] (columns; body_d -> world).  The heading b1 is the caller's
 * (psta_heading(): one sinf and cosf per step for both desired attitudes).
 */
void psta_desired_attitude(const float force[3], const float b1[3], float R[9])
{
    float n = psta_norm3(force), b3[3], b2[3], c[3], m;
    int i;
    for (i = 0; i < 3; ++i)
        b3[i] = force[i] / n;
    psta_cross3(b3, b1, c);
    m = psta_norm3(c);
    for (i = 0; i < 3; ++i)
        b2[i] = c[i] / m;
    psta_cross3(b2, b3, c);
    for (i = 0; i < 3; ++i) {
        R[3 * i + 0] = c[i];
        R[3 * i + 1] = b2[i];
        R[3 * i + 2] = b3[i];
    }
}

/* d(x / |x|) along dx: dx / n - x (x . dx / n) / n^2 (the jvp of a normalisation) */
static void normalise_rate(const float x[3], const float dx[3], float out[3], float dout[3])
{
    float n = psta_norm3(x);
    float dn = psta_dot3(x, dx) * (1.0f / n);
    int i;
    for (i = 0; i < 3; ++i) {
        out[i] = x[i] / n;
        dout[i] = dx[i] / n - x[i] * dn / (n * n);
    }
}

/*
 * psta_desired_attitude() and its body-frame angular velocity omega = (R^T R_dot)^vee along
 * the rates (force_dot, yaw_rate): control_math.attitude_and_rate(desired_attitude, ...),
 * the forward-mode derivative written out (no finite difference of R_d); b1 the heading
 * (psta_heading()), db1 = (-sin psi, cos psi, 0) yaw_rate.
 */
void psta_desired_attitude_rate(const float force[3], const float b1[3],
                                const float force_dot[3], float yaw_rate, float R[9],
                                float omega[3])
{
    float b3[3], db3[3], db1[3], c[3], dc[3], t[3], b2[3], db2[3], b1d[3], db1d[3];
    float Rdot[9];
    int i;
    normalise_rate(force, force_dot, b3, db3);
    db1[0] = -b1[1] * yaw_rate;
    db1[1] = b1[0] * yaw_rate;
    db1[2] = 0.0f;
    psta_cross3(b3, b1, c);
    psta_cross3(db3, b1, dc);
    psta_cross3(b3, db1, t);
    for (i = 0; i < 3; ++i)
        dc[i] += t[i];
    normalise_rate(c, dc, b2, db2);
    psta_cross3(b2, b3, b1d);
    psta_cross3(db2, b3, db1d);
    psta_cross3(b2, db3, t);
    for (i = 0; i < 3; ++i) {
        db1d[i] += t[i];
        R[3 * i + 0] = b1d[i];
        R[3 * i + 1] = b2[i];
        R[3 * i + 2] = b3[i];
        Rdot[3 * i + 0] = db1d[i];
        Rdot[3 * i + 1] = db2[i];
        Rdot[3 * i + 2] = db3[i];
    }
    psta_vee_mat_t_mat(R, Rdot, omega); /* (R^T R_dot)^vee */
}

/* rotation vector phi with exp(phi^) = R, angle in [0, pi] (so3.log) */
void psta_so3_log(const float R[9], float phi[3])
{
    const float pi = 3.14159265358979f;
    float cosv = psta_clip(0.5f * ((R[0] + R[4] + R[8]) - 1.0f), -1.0f, 1.0f);
    float theta = acosf(cosv), v[3], sinv = sinf(theta), scale;
    int i;
    psta_vee(R, v); /* = sin(theta) axis */
    if (theta > pi - 1e-3f) {
        /* near pi: the axis from the largest diagonal entry of (R + I)/2 = a a^T */
        float B[9], diag[3], col[3], n, sgn;
        int k = 0;
        for (i = 0; i < 9; ++i)
            B[i] = 0.5f * (R[i] + ((i % 4) == 0 ? 1.0f : 0.0f));
        for (i = 0; i < 3; ++i)
            diag[i] = sqrtf(psta_max(B[4 * i], 0.0f));
        if (diag[1] > diag[k])
            k = 1;
        if (diag[2] > diag[k])
            k = 2;
        for (i = 0; i < 3; ++i)
            col[i] = B[3 * i + k];
        n = psta_norm3(col);
        sgn = psta_dot3(col, v) / n < 0.0f ? -1.0f : 1.0f;
        for (i = 0; i < 3; ++i)
            phi[i] = theta * sgn * (col[i] / n);
        return;
    }
    scale = theta < 1e-6f ? 1.0f + theta * theta / 6.0f : theta / sinv;
    for (i = 0; i < 3; ++i)
        phi[i] = scale * v[i];
}

/* room of a squared rotor speed x toward both of its limits: max(min(x, x_max - x), 0) */
PSTA_INLINE float rotor_room(float x, float x_max) { return psta_max(psta_min(x, x_max - x), 0.0f); }

/* the moment that room allows about one axis: room / |A^-1_{r,axis}| (INFINITY if 0) */
PSTA_INLINE float axis_room(float room, float coefficient)
{
    float c = fabsf(coefficient);
    return c > 1e-30f ? room / c : INFINITY;
}

/*
 * Largest moment the rotors can add per body axis at this thrust, yaw after roll and pitch:
 * the least over the rotors of axis_room() (roll, pitch about x_0 = A^-1 [T, 0, 0, 0], yaw
 * about x_1 = x_0 + A^-1 [0, M_roll, M_pitch, 0]), control_math.moment_headroom.
 */
void psta_moment_headroom(const psta_params_t *p, float thrust, const float roll_pitch[2],
                          float out[3])
{
    float roll = INFINITY, pitch = INFINITY, yaw = INFINITY;
    int r;
    for (r = 0; p->rotors && r < p->n_rotors; ++r) {
        const float *row = &p->allocation_inv[4 * r];
        float x0 = row[0] * thrust;
        float x1 = x0 + (row[1] * roll_pitch[0] + row[2] * roll_pitch[1]);
        float room0 = rotor_room(x0, p->rotor_sq_max);
        roll = psta_min(roll, axis_room(room0, row[1]));
        pitch = psta_min(pitch, axis_room(room0, row[2]));
        yaw = psta_min(yaw, axis_room(rotor_room(x1, p->rotor_sq_max), row[3]));
    }
    out[0] = roll;
    out[1] = pitch;
    out[2] = yaw;
}
