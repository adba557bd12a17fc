/*
 * psta_core.h -- float32 C99 core of psta's proxy-based controllers (public API).
 *
 * Controllers: the PSTA cascade (paper Sec. III-C, errata 6-8 fixed), the PSMC cascade
 * (Kikuuwe et al. 2010's law in the same cascade) and PSTA-obs (the PSTA cascade with the
 * momentum-based external wrench observer of Ruggiero et al. 2014), plus the 1-D laws
 * (PSTA: paper equ:u01_law, implicit / printed / explicit steps; PSMC: paper
 * PSMC_Continuous_Time).  It mirrors psta's Python (JAX) controllers
 * (src/psta/controllers/cascade.py, observer.py, control_math.py, src/psta/laws/) equation
 * for equation; tests/test_firmware_core*.py prove the equivalence.
 *
 * Rules: no heap, no double, no global state; every struct is owned by the caller; only the
 * single-precision maths functions (sqrtf, sinf, ...).  Build with
 *   -std=c99 -Wall -Wextra -Wdouble-promotion -Wfloat-conversion -Werror
 * (and -ffp-contract=off to reproduce the host build bit for bit: psta's JAX runs without
 * FMA contraction).
 *
 * Units and frames (as psta): SI units; world frame z up (x, y horizontal; ENU-like);
 * body frame FLU (x forward, y left, z up); the attitude R maps body to world and is stored
 * ROW-MAJOR: R[3*i + j] = R_ij, so the columns of R are the body axes in world
 * coordinates and the thrust axis is (R[2], R[5], R[8]).  psta_quat_to_rotation() converts a
 * unit quaternion (w, x, y, z), Hamilton convention, body -> world.
 *
 * Typical use:
 *   static psta_params_t params;   -- filled by psta's generator (psta_params_presets.c) or
 *                                     by the caller's own copy of the design rule
 *   static psta_state_t state;
 *   if (psta_init(&state, &params) != PSTA_OK) { ...bad parameter... }
 *   every control period dt = params.dt:
 *     psta_step(&params, &state, &meas, &ref, &out);   -- out.thrust N, out.moment N m
 *
 * A non-finite input (any field of the measurement or the reference) does not step the
 * controller: its state is kept, the last output is repeated and PSTA_FLAG_HELD_INPUT is
 * raised; a non-finite result is dropped the same way (PSTA_FLAG_HELD_OUTPUT).  Before the
 * first good step the "last output" is the hover command (params.hover_thrust, 0).
 */
#ifndef PSTA_CORE_H
#define PSTA_CORE_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PSTA_CORE_API_VERSION 1
#define PSTA_MAX_ROTORS 8 /* largest rotor count of the nominal allocation */

/* --- enumerations ------------------------------------------------------------------------ */

/** Which controller psta_step() runs (params.kind). */
enum psta_kind {
    PSTA_KIND_PSTA = 0,     /* PSTA cascade ("psta") */
    PSTA_KIND_PSMC = 1,     /* PSMC cascade ("psmc") */
    PSTA_KIND_PSTA_OBS = 2  /* PSTA cascade + wrench observer ("psta-obs") */
};

/** Discretisation of the PSTA law (params.scheme; psta.laws.psta SCHEMES). */
enum psta_scheme {
    PSTA_SCHEME_IMPLICIT = 0, /* exact implicit Euler (docs/psta-discretization sec. 2) */
    PSTA_SCHEME_PRINTED = 1,  /* the paper's nominal_imp_lemma, errata 1-3 fixed */
    PSTA_SCHEME_EXPLICIT = 2  /* forward Euler (the chattering reference) */
};

/** Bits of psta_output_t.flags. */
#define PSTA_FLAG_HELD_INPUT 0x1u    /* non-finite measurement/reference: last output held */
#define PSTA_FLAG_HELD_OUTPUT 0x2u   /* non-finite result: state dropped, last output held */
#define PSTA_FLAG_THRUST_LIMIT 0x4u  /* thrust clipped to [thrust_min, thrust_max] */
#define PSTA_FLAG_MOMENT_LIMIT 0x8u  /* an attitude law ran at its moment bound */
#define PSTA_FLAG_TILT_LIMIT 0x10u   /* the horizontal demand was projected (thrust/tilt) */
#define PSTA_FLAG_BAD_PARAMS 0x20u   /* psta_init() refused the params: hover output only */

/** Return codes of psta_init() (0 = accepted; negative: the named field is out of range). */
enum psta_error {
    PSTA_OK = 0,
    PSTA_ERR_NULL = -1,          /* a NULL pointer */
    PSTA_ERR_KIND = -2,          /* kind not a psta_kind */
    PSTA_ERR_SCHEME = -3,        /* scheme not a psta_scheme */
    PSTA_ERR_DT = -4,            /* dt must be finite and > 0 */
    PSTA_ERR_MASS = -5,          /* mass must be finite and > 0 */
    PSTA_ERR_INERTIA = -6,       /* J diagonal must be finite and > 0 */
    PSTA_ERR_LAW = -7,           /* a law gain: B, F, h > 0 and K, H, F1, F2, L >= 0 */
    PSTA_ERR_THRUST = -8,        /* thrust_min <= thrust_max, thrust_max > 0 */
    PSTA_ERR_ROTORS = -9,        /* n_rotors in 1..PSTA_MAX_ROTORS when rotors != 0 */
    PSTA_ERR_OBSERVER = -10,     /* PSTA-obs: 0 < K_f dt, K_M dt < 2 */
    PSTA_ERR_OMEGA_D = -11,      /* omega_d_max > 0, 0 < omega_d_alpha <= 1 */
    PSTA_ERR_MOTOR_LEAD = -12    /* motor lead: rotors, 0 < a_up, a_down, a_r <= 1, speed > 0 */
};

/* --- the 1-D laws -------------------------------------------------------------------------- */

/**
 * Gains of one channel of a 1-D law (psta.laws.psta.PSTAParams / psta.laws.psmc.PSMCParams),
 * in the channel's units: sigma in [s] (m or rad), u in [u] (m/s^2 or rad/s^2).
 * PSMC reads K, B, H, F, h, L and ignores F1, F2.
 */
typedef struct {
    float K;  /* proportional gain of the proxy coupling, [u]/[s]  (1/s^2), >= 0 */
    float B;  /* derivative gain, [u] s/[s] (1/s), > 0 */
    float H;  /* sliding-surface time constant, s, >= 0 */
    float F1; /* super-twisting proportional gain, [s]^(1/2)/s^2 units of u, >= 0 */
    float F2; /* super-twisting integral gain, [u]/s, >= 0 */
    float F;  /* saturation level of the output, [u], > 0 */
    float h;  /* control step, s, > 0 */
    float L;  /* integral gain on the proxy, [u]/([s] s), >= 0 (the paper: 0) */
} psta_law_params_t;

/**
 * State of one channel (psta.laws.psta.PSTAState; PSMC uses a = a_2, a1 = a_1, u and keeps
 * v = 0).
 */
typedef struct {
    float a;  /* proxy offset a_2 = q - p, [s] */
    float v;  /* super-twisting integrator v, [u]/B */
    float u;  /* last output u*, [u] */
    float a1; /* integral of the proxy offset a_1, [s] s */
} psta_law_state_t;

/** Zero state: proxy on the plant, integrator empty. */
void psta_law1d_init(psta_law_state_t *state);

/**
 * One PSTA step (psta.laws.psta.psta_step, saturated_proxy = "coupled"): the output
 * u*_k in [max(-F, lo), min(F, hi)] (pass -INFINITY / INFINITY for no run-time bound).
 * A non-finite sigma, or a non-finite new state, keeps the state and returns the previous
 * output.
 */
float psta_law1d_step(const psta_law_params_t *params, psta_law_state_t *state,
                      int32_t scheme, float sigma, float lo, float hi);

/** One PSMC step (psta.laws.psmc.psmc_step), same conventions. */
float psmc_law1d_step(const psta_law_params_t *params, psta_law_state_t *state,
                      float sigma, float lo, float hi);

/* --- the controllers -------------------------------------------------------------------- */

/**
 * Vehicle and gains of one controller: psta's CascadeParams (+ ObserverParams for
 * PSTA-obs), filled by the same design rule as the Python controllers
 * (psta.controllers.design; generator: python -m psta.firmware.generate).  Flags stored as
 * int32 are 0 (off) or 1 (on).
 */
typedef struct {
    int32_t kind;   /* enum psta_kind */
    int32_t scheme; /* enum psta_scheme (PSTA laws; ignored by PSMC) */

    psta_law_params_t pos[3]; /* position law per world axis x, y, z; u in m/s^2 */
    psta_law_params_t att[3]; /* attitude law per body axis 1, 2, 3; u in rad/s^2 */

    /* nominal model */
    float mass;          /* nominal total mass, kg */
    float J[9];          /* nominal inertia, body FLU, kg m^2, row-major */
    float g;             /* gravity, m/s^2 */
    float thrust_min;    /* lowest thrust the cascade commands, N (the thrust floor) */
    float thrust_max;    /* largest thrust, N */
    float moment_max[3]; /* moment clamp per body axis, N m (may be INFINITY) */
    float hover_thrust;  /* the guard's command before the first good step, N (model m g) */

    /* rotors: allocation [T, Mx, My, Mz] = A Omega^2 of the nominal model */
    int32_t rotors;   /* 1: the model has rotors (moment headroom, observer's wrench) */
    int32_t n_rotors; /* columns of A used, 1..PSTA_MAX_ROTORS */
    float allocation[4 * PSTA_MAX_ROTORS];     /* A, 4 x n_rotors, row-major, stride MAX */
    float allocation_inv[PSTA_MAX_ROTORS * 4]; /* A^-1 (or pseudo-inverse), n x 4, row-major */
    float rotor_sq_max;                        /* largest squared rotor speed, (rad/s)^2 */
    float model_thrust_min;                    /* the actuator clamps of the model, N */
    float model_thrust_max;                    /* N */
    float model_moment_max[3];                 /* N m */

    /* limits and shaping (psta.controllers.control_math) */
    float tan_tilt_max;       /* tangent of the largest commanded tilt */
    float braking[4];         /* braking share of the range: x, y, z, attitude */
    float horizontal_reserve; /* share of the hover lateral budget z may not take from xy */
    float approach_ratio;     /* descent speed-up at most this x braking (may be INFINITY) */

    /* desired angular velocity omega_d */
    float omega_d_max;                 /* rad/s, clip of omega_d */
    float omega_d_alpha;               /* rate filter's dt / (tau + dt), 1 = no filter */
    int32_t omega_d_from_reference;    /* 1: from the reference's attitude, 0: from R_d */
    int32_t omega_d_include_estimate;  /* 1: the reference plus the cancelled estimate */
    int32_t omega_d_analytic;          /* 1: exact rate from jerk and yaw rate (no difference) */
    int32_t angular_ff;                /* 1: Lee et al. 2010's angular-acceleration feed-forward */

    float dt; /* control period, s */

    /* PSTA-obs only (Ruggiero et al. 2014) */
    float K_f; /* force observer gain, 1/s */
    float K_M; /* moment observer gain, 1/s */

    /* motor lead (psta.controllers.motor_lead): the rotor speeds led over the motor lag */
    int32_t motor_lead;       /* 1: lead the command (rotors with a lag), 0: send it as is */
    float motor_alpha_up;     /* a_up = 1 - exp(-dt / tau_up) */
    float motor_alpha_down;   /* a_down = 1 - exp(-dt / tau_down) */
    float motor_alpha_lead;   /* a_r = 1 - exp(-dt / tau_r), tau_r the residual lag */
    float rotor_speed_max;    /* rad/s */
    float rotor_speed_hover[PSTA_MAX_ROTORS]; /* the modelled speeds' start, rad/s */
} psta_params_t;

/** The measured state of the base (psta.vehicles.types.Measurement). */
typedef struct {
    float p[3]; /* position of the centre of mass, m, world (z up) */
    float v[3]; /* velocity, m/s, world */
    float R[9]; /* attitude, body FLU -> world, row-major */
    float w[3]; /* angular velocity, rad/s, body FLU */
} psta_measurement_t;

/** The reference at this instant (psta.vehicles.types.Reference), world frame. */
typedef struct {
    float p[3];     /* position, m */
    float v[3];     /* velocity, m/s */
    float a[3];     /* acceleration, m/s^2 */
    float j[3];     /* jerk, m/s^3 (used by omega_d_analytic) */
    float yaw;      /* heading, rad */
    float yaw_rate; /* rad/s */
} psta_reference_t;

/** The command (psta.vehicles.types.Wrench) and this step's flags. */
typedef struct {
    float thrust;    /* collective thrust along +z body, N */
    float moment[3]; /* moment, N m, body FLU */
    uint32_t flags;  /* PSTA_FLAG_* */
} psta_output_t;

/** Everything a controller remembers between steps (psta's CascadeState, ObserverState and
 *  the guard's GuardState).  Treat as opaque; read it only for logging. */
typedef struct {
    /* cascade */
    psta_law_state_t pos[3]; /* position laws */
    psta_law_state_t att[3]; /* attitude laws */
    float R_d[9];            /* attitude omega_d is differenced from (body_d -> world) */
    float w_d[3];            /* filtered desired angular velocity, rad/s, desired body */
    float wdot_d[3];         /* its rate (the filter's state), rad/s^2 */
    int32_t started;         /* 0 before the first step */
    /* observer (PSTA-obs) */
    float f_hat[3];      /* estimated external force, N, world */
    float M_hat[3];      /* estimated external moment, N m, body */
    float sum_f[3];      /* running integral of the known force + f_hat, N s */
    float sum_m[3];      /* running integral of the known moment + M_hat, N m s */
    float p0[3];         /* initial linear momentum, kg m/s */
    float q0[3];         /* initial angular momentum, kg m^2/s, body */
    float prev_thrust;   /* previous command as the nominal actuators make it, N */
    float prev_moment[3];/* N m */
    float R_prev[9];     /* previous attitude */
    float w_prev[3];     /* previous body rate, rad/s */
    int32_t obs_started; /* 0 before the first step */
    /* guard */
    float last_thrust;    /* last command sent, N */
    float last_moment[3]; /* N m */
    uint32_t faults;      /* steps held so far */
    int32_t params_ok;    /* 1 once psta_init() accepted the params */
    /* motor lead */
    float rotor_speed[PSTA_MAX_ROTORS]; /* modelled rotor speeds, rad/s */
} psta_state_t;

/**
 * Check params and reset the state.  Returns PSTA_OK, or a psta_error naming the first bad
 * field (then psta_step() only repeats the hover command, with PSTA_FLAG_BAD_PARAMS).
 */
int32_t psta_init(psta_state_t *state, const psta_params_t *params);

/** Reset the state to the start of a flight (keeps the result of psta_init()). */
void psta_reset(psta_state_t *state, const psta_params_t *params);

/**
 * One control step of params->kind: fills out (thrust N, moment N m body FLU, flags) and
 * returns out->flags.  Call every params->dt seconds.
 */
uint32_t psta_step(const psta_params_t *params, psta_state_t *state,
                   const psta_measurement_t *meas, const psta_reference_t *ref,
                   psta_output_t *out);

/** R (body -> world, row-major) of a quaternion (w, x, y, z), Hamilton; q is normalised. */
void psta_quat_to_rotation(const float q[4], float R[9]);

/** The name of a psta_init() return code's field ("ok", "dt", "observer", ...). */
const char *psta_error_name(int32_t code);

#ifdef __cplusplus
}
#endif

#endif /* PSTA_CORE_H */
