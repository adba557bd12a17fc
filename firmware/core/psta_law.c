/*
 * psta_law.c -- the 1-D laws: PSTA (paper equ:u01_law) and PSMC (paper
 * PSMC_Continuous_Time, Kikuuwe et al. 2010), one channel per call.
 *
 * Mirrors src/psta/laws/psta.py (implicit / printed / explicit steps, the conditioned
 * super-twisting integrator while saturated, saturated_proxy = "coupled"),
 * src/psta/laws/psmc.py, src/psta/laws/inclusion.py (the scalar STA inclusion) and
 * src/psta/laws/saturation.py (projection, conditioned integrator, non-finite guard).
 * Names: a0 = a_{2,k-1}, v0 = v_{k-1}, a1_0 = a_{1,k-1}; k1 = kappa_1 = F1/B,
 * k2 = kappa_2 = F2/B.
 */
#include "psta_internal.h"

/* Proj_A(u), A = [max(-F, lo), min(F, hi)] (paper, text after equ:u01_law); a NaN in u or a
 * bound stays NaN (psta_internal.h) */
PSTA_INLINE float project(float u, float F, float lo, float hi)
{
    /* a plain max / min returns a NaN bound given second: the inner two need no NaN test */
    return psta_min_nan(psta_max_nan(u, psta_max(-F, lo)), psta_min(F, hi));
}

/*
 * w + beta |w|^(1/2) sgn(w) + gamma Sgn(w) ∋ r (docs/psta-discretization sec. 2): w and the
 * selected element of Sgn(w).  q^2 + beta q + gamma = |r| solved as
 * 2 e / (beta + hypot(beta, 2 sqrt(e))), e = |r| - gamma (no cancellation); hypot as jnp.hypot.
 */
static float solve_sta_inclusion(float r, float beta, float gamma, float *selection)
{
    float excess = psta_max(fabsf(r) - gamma, 0.0f);
    float x1 = fabsf(beta), x2 = 2.0f * sqrtf(excess);
    float big = psta_max(x1, x2), small = psta_min(x1, x2);
    float ratio_h = small / (big == 0.0f ? 1.0f : big);
    float hyp = big == 0.0f ? big : big * sqrtf(1.0f + ratio_h * ratio_h);
    /* x1 or x2 infinite (jnp.hypot's inf): big is +inf exactly then, as x2 is never NaN */
    float den = beta + (big == INFINITY ? INFINITY : hyp);
    float q = den > 0.0f ? 2.0f * excess / den : 0.0f;
    float w = psta_sign(r) * q * q;
    int inside = fabsf(r) <= gamma;
    float ratio = psta_clip(r / psta_max(gamma, PSTA_TINY), -1.0f, 1.0f);
    *selection = inside ? ratio : psta_sign(r);
    return w;
}

/* the model part m0 = ((K + h L) a0 + L a1_0) / B and 1 + h (K + h L) / B: L folded into the
 * implicit step (a1 = a1_0 + h a) */
static float model_part(const psta_law_params_t *p, float a0, float a1_0, float *one_hc)
{
    float c = (p->K + p->h * p->L) / p->B;
    *one_hc = 1.0f + p->h * c;
    return c * a0 + p->L / p->B * a1_0;
}

/*
 * unsaturated implicit-Euler step (equ:nominal_02 in closed form, docs/psta-discretization
 * sec. 2, the inclusion divided by h: in s = w / h): the proxy's rate a' from the implicit
 * ODE and v.  a' equals the note's (a - a0)/h without that difference of nearly equal
 * offsets (float32 rounding divided by h: laws.psta module docstring).
 */
static void implicit_free(const psta_law_params_t *p, float a0, float v0, float sigma,
                          float a1_0, float *a_dot, float *v)
{
    float h = p->h, H = p->H;
    float k1 = p->F1 / p->B, k2 = p->F2 / p->B;
    float one_hc, m0 = model_part(p, a0, a1_0, &one_hc);
    float lam1 = (H + h) / one_hc;
    float r = sigma - a0 - lam1 * (v0 - m0);
    float sel, s = solve_sta_inclusion(r, lam1 * k1, lam1 * h * k2, &sel);
    *v = v0 + h * k2 * sel;
    *a_dot = (*v - m0 + k1 * (psta_sign(s) * sqrtf(fabsf(s)))) / one_hc;
}

/* the paper's nominal_imp_lemma, errata 1-3 fixed, |y_k|^(1/2) -> |rho_{k-1}|^(1/2) kept;
 * rho and kappa_3 divided by h, a_k returned as its rate (a_k - a_{k-1})/h */
static void printed_free(const psta_law_params_t *p, float a0, float v0, float sigma,
                         float a1_0, float *a_dot, float *v)
{
    float h = p->h, H = p->H;
    float k1 = p->F1 / p->B, k2 = p->F2 / p->B;
    float one_hc, m0 = model_part(p, a0, a1_0, &one_hc);
    float lam1 = (H + h) / one_hc;
    float rho = lam1 * (v0 - m0) - (sigma - a0);                         /* erratum 1 */
    float kappa3 = lam1 * (k1 * sqrtf(fabsf(rho)) + h * k2);             /* erratum 2 */
    float proj = psta_clip(rho, -kappa3, kappa3);
    float sel = psta_clip(proj / psta_max(kappa3, PSTA_TINY), -1.0f, 1.0f);
    *a_dot = (v0 - m0) / one_hc - proj / (H + h);
    *v = v0 - h * k2 * sel;
}

/*
 * Each law step is split at its bounds: *_propose() is everything that does not depend on
 * [lo, hi] (the unsaturated step), *_bound() projects its output onto [lo, hi] and
 * conditions the state while saturated.  The cascade proposes a horizontal law once and
 * bounds it twice (its dry run and its final run).  bound() reads s and writes next
 * (they may alias).
 */
void psta_law_propose(const psta_law_params_t *p, const psta_law_state_t *s, int32_t scheme,
                      float sigma, psta_law_free_t *f)
{
    const float a0 = s->a, v0 = s->v, a1_0 = s->a1, h = p->h;
    if (scheme == PSTA_SCHEME_EXPLICIT) { /* forward Euler (the chattering reference) */
        float k1 = p->F1 / p->B, k2 = p->F2 / p->B;
        float model = (p->K * a0 + p->L * a1_0) / p->B;
        float unused, st = solve_sta_inclusion(sigma - a0 - p->H * (v0 - model), p->H * k1,
                                               0.0f, &unused);
        float a_dot = -model + k1 * (psta_sign(st) * sqrtf(fabsf(st))) + v0;
        f->u = p->B * (model + a_dot);
        f->a = a0 + h * a_dot;
        f->v = v0 + h * k2 * psta_sign(st);
        f->model = model;
        return;
    }
    float a_dot;
    if (scheme == PSTA_SCHEME_PRINTED)
        printed_free(p, a0, v0, sigma, a1_0, &a_dot, &f->v);
    else
        implicit_free(p, a0, v0, sigma, a1_0, &a_dot, &f->v);
    f->a = a0 + h * a_dot;
    f->u = p->L * (a1_0 + h * f->a) + p->K * f->a + p->B * a_dot; /* erratum 3 */
    f->model = 0.0f;
}

float psta_law_bound(const psta_law_params_t *p, const psta_law_state_t *s, int32_t scheme,
                     const psta_law_free_t *f, float lo, float hi, psta_law_state_t *next,
                     int *saturated)
{
    const float a0 = s->a, v0 = s->v, a1_0 = s->a1, h = p->h;
    const float u_star = project(f->u, p->F, lo, hi);
    const int sat = u_star != f->u;
    float a = f->a, v = f->v;
    if (sat && scheme == PSTA_SCHEME_EXPLICIT) {
        /* saturated_proxy = "coupled": the proxy moves as the bounded output allows */
        float a_dot = u_star / p->B - f->model;
        v = v0 + h * (p->F2 / p->B) * psta_sign(u_star / p->B - v0);
        a = a0 + h * a_dot;
    } else if (sat) {
        /* conditioned STA while saturated (sat_active02, erratum 5) */
        float step = h * p->F2 / p->B;
        v = v0 + psta_clip(u_star / p->B - v0, -step, step);
        /* saturated_proxy = "coupled": L a1_0 + K a + B (a - a0)/h = u*, a1 held */
        a = (h * u_star - h * p->L * a1_0 + p->B * a0) / (h * p->K + p->B);
    }
    next->a = a;
    next->v = v;
    next->u = u_star;
    /* held while saturated: no wind-up (the explicit scheme integrates the old a0) */
    next->a1 = sat ? a1_0 : a1_0 + h * (scheme == PSTA_SCHEME_EXPLICIT ? a0 : a);
    *saturated = sat;
    return u_star;
}

void psmc_law_propose(const psta_law_params_t *p, const psta_law_state_t *s, float sigma,
                      psta_law_free_t *f)
{
    /* implicit (proxy-based) PSMC step, psta.laws.psmc module docstring */
    const float G = p->K + p->B / p->h + p->L * p->h;
    f->a = (p->h * sigma + p->H * s->a) / (p->H + p->h); /* the unsaturated proxy */
    f->u = p->L * s->a1 - p->B / p->h * s->a + G * f->a;
    f->v = s->v;
    f->model = G;
}

float psmc_law_bound(const psta_law_params_t *p, const psta_law_state_t *s,
                     const psta_law_free_t *f, float lo, float hi, psta_law_state_t *next,
                     int *saturated)
{
    const float u = project(f->u, p->F, lo, hi), a1_0 = s->a1;
    const int sat = u != f->u;
    /* saturated: the proxy obeys L a_1 + K a_2 + B a_2' = u* with a_1 held */
    const float a2_sat = (u - p->L * a1_0 + p->B / p->h * s->a) / (p->K + p->B / p->h);
    next->a = sat ? a2_sat : f->a - (f->u - u) / f->model;
    next->a1 = sat ? a1_0 : a1_0 + p->h * next->a;
    next->u = u;
    next->v = f->v;
    *saturated = sat;
    return u;
}

/* keep the old state when sigma or the new state is not finite (saturation.guard) */
static float guarded(psta_law_state_t *s, const psta_law_state_t *next, float sigma)
{
    if (isfinite(sigma) && isfinite(next->a) && isfinite(next->v) && isfinite(next->u)
        && isfinite(next->a1))
        *s = *next;
    return s->u;
}

void psta_law1d_init(psta_law_state_t *state)
{
    state->a = 0.0f;
    state->v = 0.0f;
    state->u = 0.0f;
    state->a1 = 0.0f;
}

float psta_law1d_step(const psta_law_params_t *params, psta_law_state_t *state,
                      int32_t scheme, float sigma, float lo, float hi)
{
    psta_law_free_t f;
    psta_law_state_t next;
    int sat;
    psta_law_propose(params, state, scheme, sigma, &f);
    psta_law_bound(params, state, scheme, &f, lo, hi, &next, &sat);
    return guarded(state, &next, sigma);
}

float psmc_law1d_step(const psta_law_params_t *params, psta_law_state_t *state,
                      float sigma, float lo, float hi)
{
    psta_law_free_t f;
    psta_law_state_t next;
    int sat;
    psmc_law_propose(params, state, sigma, &f);
    psmc_law_bound(params, state, &f, lo, hi, &next, &sat);
    return guarded(state, &next, sigma);
}
