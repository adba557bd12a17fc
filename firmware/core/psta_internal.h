/*
 * psta_internal.h -- helpers shared by the core's translation units (not public API).
 *
 * Small float32 vector helpers (3-vectors, row-major 3x3 matrices) and the prototypes of the
 * control-math pieces (psta.controllers.control_math), the cascade (cascade.py) and the
 * observer (observer.py).  psta_min / psta_max / psta_clip are plain compares (a NaN in b
 * is returned, a NaN in a is not); psta_min_nan / psta_max_nan propagate a NaN from either
 * side as jnp.minimum / jnp.maximum do.  The laws' projections and the thrust clip use the
 * latter, so a non-finite value on the way to a command makes the command non-finite and
 * the step is dropped (psta_cascade_step, as controllers.safety.guarded).
 */
#ifndef PSTA_INTERNAL_H
#define PSTA_INTERNAL_H

#include <math.h>

#include "psta_core.h"

/* helpers of a few instructions: inlined at -Os too (a call would cost more than the body) */
#if defined(__GNUC__)
#define PSTA_INLINE static inline __attribute__((always_inline))
#else
#define PSTA_INLINE static inline
#endif

#define PSTA_TINY 1e-30f /* floor of divisors: a normal float32 (psta.laws.inclusion.TINY) */

PSTA_INLINE float psta_min(float a, float b) { return a < b ? a : b; }
PSTA_INLINE float psta_max(float a, float b) { return a > b ? a : b; }
PSTA_INLINE float psta_clip(float x, float lo, float hi) { return psta_min(psta_max(x, lo), hi); }
PSTA_INLINE float psta_min_nan(float a, float b) { return (a < b || a != a) ? a : b; }
PSTA_INLINE float psta_max_nan(float a, float b) { return (a > b || a != a) ? a : b; }
PSTA_INLINE float psta_clip_nan(float x, float lo, float hi)
{
    return psta_min_nan(psta_max_nan(x, lo), hi);
}
/* jnp.sign: -1, 0 or 1 (NaN stays NaN) */
PSTA_INLINE float psta_sign(float x) { return x > 0.0f ? 1.0f : (x < 0.0f ? -1.0f : x); }
PSTA_INLINE float psta_sel(int c, float a, float b) { return c ? a : b; }

PSTA_INLINE float psta_dot3(const float a[3], const float b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
PSTA_INLINE float psta_norm3(const float a[3]) { return sqrtf(psta_dot3(a, a)); }
PSTA_INLINE void psta_cross3(const float a[3], const float b[3], float out[3])
{
    float x = a[1] * b[2] - a[2] * b[1];
    float y = a[2] * b[0] - a[0] * b[2];
    float z = a[0] * b[1] - a[1] * b[0];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}
/* out = M v (M row-major) */
PSTA_INLINE void psta_mat_vec(const float M[9], const float v[3], float out[3])
{
    float x = M[0] * v[0] + M[1] * v[1] + M[2] * v[2];
    float y = M[3] * v[0] + M[4] * v[1] + M[5] * v[2];
    float z = M[6] * v[0] + M[7] * v[1] + M[8] * v[2];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}
/* out = M^T v */
PSTA_INLINE void psta_mat_t_vec(const float M[9], const float v[3], float out[3])
{
    float x = M[0] * v[0] + M[3] * v[1] + M[6] * v[2];
    float y = M[1] * v[0] + M[4] * v[1] + M[7] * v[2];
    float z = M[2] * v[0] + M[5] * v[1] + M[8] * v[2];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}
/* (A^T B)_ij, summed as psta_mat_t_mat() sums it */
PSTA_INLINE float psta_mat_t_mat_ij(const float A[9], const float B[9], int i, int j)
{
    return A[i] * B[j] + A[3 + i] * B[3 + j] + A[6 + i] * B[6 + j];
}
/* psta_vee(A^T B) from its six off-diagonal entries only */
PSTA_INLINE void psta_vee_mat_t_mat(const float A[9], const float B[9], float out[3])
{
    out[0] = 0.5f * (psta_mat_t_mat_ij(A, B, 2, 1) - psta_mat_t_mat_ij(A, B, 1, 2));
    out[1] = 0.5f * (psta_mat_t_mat_ij(A, B, 0, 2) - psta_mat_t_mat_ij(A, B, 2, 0));
    out[2] = 0.5f * (psta_mat_t_mat_ij(A, B, 1, 0) - psta_mat_t_mat_ij(A, B, 0, 1));
}
/* out = A^T B (out must not alias A or B) */
PSTA_INLINE void psta_mat_t_mat(const float A[9], const float B[9], float out[9])
{
    int i, j;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j)
            out[3 * i + j] = A[i] * B[j] + A[3 + i] * B[3 + j] + A[6 + i] * B[6 + j];
}
/* vee of the antisymmetric part: 1/2 (S_21 - S_12, S_02 - S_20, S_10 - S_01) (so3.vee) */
PSTA_INLINE void psta_vee(const float S[9], float out[3])
{
    out[0] = 0.5f * (S[7] - S[5]);
    out[1] = 0.5f * (S[2] - S[6]);
    out[2] = 0.5f * (S[3] - S[1]);
}
/* x - x is 0 for a finite x and NaN for an infinite or NaN one; a sum of such terms is 0
 * exactly when every term is (NaN propagates through the additions) */
PSTA_INLINE float psta_nonfinite3(const float x[3])
{
    return (x[0] - x[0]) + (x[1] - x[1]) + (x[2] - x[2]);
}
/* --- the 1-D laws (psta_law.c), split at their bounds ----------------------------------- */

/** A law's unsaturated step: what does not depend on the run-time bounds [lo, hi]. */
typedef struct {
    float a, v; /* the proxy state a_2 and the STA integrator v, unsaturated */
    float u;    /* the unbounded output, the law's unit */
    float model; /* explicit PSTA: (K a0 + L a1_0) / B; PSMC: G = K + B/h + L h */
} psta_law_free_t;

void psta_law_propose(const psta_law_params_t *p, const psta_law_state_t *s, int32_t scheme,
                      float sigma, psta_law_free_t *f);
/* u* = Proj_[lo, hi](f->u) into next (may alias s); *saturated = 1 when projected */
float psta_law_bound(const psta_law_params_t *p, const psta_law_state_t *s, int32_t scheme,
                     const psta_law_free_t *f, float lo, float hi, psta_law_state_t *next,
                     int *saturated);
void psmc_law_propose(const psta_law_params_t *p, const psta_law_state_t *s, float sigma,
                      psta_law_free_t *f);
float psmc_law_bound(const psta_law_params_t *p, const psta_law_state_t *s,
                     const psta_law_free_t *f, float lo, float hi, psta_law_state_t *next,
                     int *saturated);

/* --- control math (psta_control_math.c, psta.controllers.control_math) ---------------------- */

/** The thrust envelope per unit mass and the horizontal reserve (cascade.position_loop). */
typedef struct {
    float a_top;    /* T_max / m, m/s^2 */
    float a_floor;  /* T_floor / m, m/s^2 */
    float g;        /* m/s^2 */
    float tan_tilt; /* tan(theta_max) */
    /* derived by psta_envelope_derive(), once per step: */
    float side;     /* lateral budget at hover (psta_lateral_budget), m/s^2 */
    float reserve;  /* horizontal reserve r, m/s^2 */
    float up, down; /* vertical braking decelerations, m/s^2 */
} psta_envelope_t;

void psta_envelope_derive(psta_envelope_t *env, float horizontal_reserve);

float psta_lateral_budget(float a_top, float g, float tan_tilt);
void psta_vertical_bounds(float demand_xy, const psta_envelope_t *env, float *lo, float *hi);
float psta_lateral_ceiling(float a_z, float a_top, float tan_tilt);
float psta_braking_shape(float e, float e0);
void psta_shaped_error(const float e[3], const float H[3], const psta_envelope_t *env,
                       const float braking[3], float phi[3], float a_brake[3]);
float psta_descent_floor(float lo, float e_z, float v_rel_z, float ff_z, float H_z,
                         float a_brake_z, const psta_envelope_t *env, float ratio);
/* the heading b1 = (cos psi, sin psi, 0 psi) of a desired attitude
 * (control_math.desired_attitude) */
PSTA_INLINE void psta_heading(float yaw, float b1[3])
{
    b1[0] = cosf(yaw);
    b1[1] = sinf(yaw);
    b1[2] = 0.0f * yaw;
}
void psta_desired_attitude(const float force[3], const float b1[3], float R[9]);
void psta_desired_attitude_rate(const float force[3], const float b1[3],
                                const float force_dot[3], float yaw_rate, float R[9],
                                float omega[3]);
void psta_so3_log(const float R[9], float phi[3]);
void psta_rate_filter(const float w0[3], const float wdot0[3], const float raw[3], float alpha,
                      float dt, float w[3], float wdot[3]);
void psta_moment_headroom(const psta_params_t *p, float thrust, const float roll_pitch[2],
                          float out[3]);

/* --- the cascade (psta_cascade.c) and the observer (psta_observer.c): each writes its new
 * state into s only with a finite command, else returns PSTA_FLAG_HELD_OUTPUT ------------ */
uint32_t psta_cascade_step(const psta_params_t *p, psta_state_t *s,
                           const psta_measurement_t *m, const psta_reference_t *r,
                           const float f_ff[3], const float m_ff[3], float *thrust,
                           float moment[3]);
uint32_t psta_obs_step(const psta_params_t *p, psta_state_t *s, const psta_measurement_t *m,
                       const psta_reference_t *r, float *thrust, float moment[3]);

#endif /* PSTA_INTERNAL_H */
