/*
 * psta_oot.c -- psta's PSTA / PSTA-obs cascade as the Crazyflie's out-of-tree controller
 * (controller.h: controllerOutOfTreeInit, controllerOutOfTreeTest, controllerOutOfTree).
 *
 * Rate: the stabilizer calls controllerOutOfTree every tick (RATE_MAIN_LOOP, 1000 Hz), and
 * the cascade (position and attitude loops in one psta_step) runs on every tick, at
 * RATE_MAIN_LOOP. Why not ATTITUDE_RATE (500 Hz, the rate of the firmware's own Mellinger
 * and Lee): the state estimate is new every tick, and a cascade that uses every estimate
 * averages twice as many samples of its noise (docs/firmware/crazyflie.md, "Rate", has the
 * measurements); the step fits a tick with room for the estimator (docs/firmware/timing.md);
 * the parameters are designed for that period (psta_cf_params.c).
 *
 * Parameters (group "psta", from cfclient): kind (0 PSTA, 1 PSTA-obs) and latencyMs pick
 * one of the sets psta's design rule made for this vehicle (psta_cf_params.c); the gains of
 * the active set can be changed in flight (posXK ... attZF2: K, B, H, F1, F2 of each
 * position axis x, y, z in m/s^2 and attitude axis in rad/s^2) and take effect at the next
 * step; reload = 1 re-checks them (psta_init) and restarts the controller; thrustMax (N)
 * caps the commanded thrust. A set is reloaded, and its gains restored, when kind or
 * latencyMs changes.
 *
 * Log group "psta": the proxy offsets a (m, rad) and super-twisting integrators v of the
 * position and attitude laws, the observer's estimated force (N, world) and moment
 * (N m, body), the core's flags and its count of held steps.
 */
#include <stdbool.h>
#include <stdint.h>

#include "controller.h"
#include "log.h"
#include "param.h"

#include "psta_cf_params.h"
#include "psta_core.h"
#include "psta_oot_map.h"

#define PSTA_CF_DT (1.0f / (float)RATE_MAIN_LOOP)
#if PSTA_CF_RATE_HZ != RATE_MAIN_LOOP
#error "psta_cf_params.c was designed for another rate than RATE_MAIN_LOOP: regenerate it"
#endif

static psta_params_t params;   /* the active set, gains editable */
static psta_state_t core;      /* the core's state */
static psta_output_t out;      /* the last command */
static psta_cf_memory_t mem;   /* integrated references */
static int32_t init_code = PSTA_ERR_NULL;

static uint8_t kind = 1;        /* 0: PSTA, 1: PSTA-obs */
static uint8_t latency_ms = 2;  /* latency budget the gains are designed for, ms */
static uint8_t reload = 0;      /* set to 1 to re-check the gains and restart */
static float thrust_max = 4.0f * PSTA_CF_THRUST_MAX_N; /* N, cap of the commanded thrust */
static uint8_t loaded_kind = 255, loaded_latency = 255;

/* the designed set nearest to the latency budget, of the selected kind */
static const psta_params_t *design(void)
{
    int i, best = 0;
    const uint8_t k = kind < PSTA_CF_N_KINDS ? kind : 0;
    for (i = 1; i < PSTA_CF_N_LATENCIES; ++i) {
        const int d = (int)psta_cf_latencies_ms[i] - (int)latency_ms;
        const int b = (int)psta_cf_latencies_ms[best] - (int)latency_ms;
        if (d * d < b * b) {
            best = i;
        }
    }
    return psta_cf_designs[k][best];
}

static void restart(void)
{
    init_code = psta_init(&core, &params);
    psta_cf_memory_reset(&mem);
    out.thrust = 0.0f;
    out.moment[0] = out.moment[1] = out.moment[2] = 0.0f;
    out.flags = 0u;
}

static void load_design(void)
{
    params = *design();
    loaded_kind = kind;
    loaded_latency = latency_ms;
    restart();
}

void controllerOutOfTreeInit(void)
{
    load_design();
}

bool controllerOutOfTreeTest(void)
{
    return init_code == PSTA_OK;
}

void controllerOutOfTree(control_t *control, const setpoint_t *setpoint,
                         const sensorData_t *sensors, const state_t *state,
                         const stabilizerStep_t tick)
{
    psta_measurement_t m;
    psta_reference_t r;

    (void)tick; /* every tick: the cascade runs at RATE_MAIN_LOOP */
    if (kind != loaded_kind || latency_ms != loaded_latency) {
        load_design();
    }
    if (reload) {
        reload = 0;
        restart();
    }
    if (init_code != PSTA_OK || !psta_cf_reference(setpoint, state, PSTA_CF_DT, &mem, &r)) {
        /* refused gains, or idle (no position or velocity commanded): motors off, the next
         * flight fresh */
        psta_reset(&core, &params);
        out.thrust = 0.0f;
        out.moment[0] = out.moment[1] = out.moment[2] = 0.0f;
        psta_cf_control(&out, 0.0f, control);
        return;
    }
    psta_cf_measurement(state, sensors, &m);
    psta_step(&params, &core, &m, &r, &out);
    psta_cf_control(&out, thrust_max, control);
}

PARAM_GROUP_START(psta)
PARAM_ADD(PARAM_UINT8, kind, &kind)
PARAM_ADD(PARAM_UINT8, latencyMs, &latency_ms)
PARAM_ADD(PARAM_UINT8, reload, &reload)
PARAM_ADD(PARAM_FLOAT, thrustMax, &thrust_max)
PARAM_ADD(PARAM_FLOAT, posXK, &params.pos[0].K)
PARAM_ADD(PARAM_FLOAT, posXB, &params.pos[0].B)
PARAM_ADD(PARAM_FLOAT, posXH, &params.pos[0].H)
PARAM_ADD(PARAM_FLOAT, posXF1, &params.pos[0].F1)
PARAM_ADD(PARAM_FLOAT, posXF2, &params.pos[0].F2)
PARAM_ADD(PARAM_FLOAT, posYK, &params.pos[1].K)
PARAM_ADD(PARAM_FLOAT, posYB, &params.pos[1].B)
PARAM_ADD(PARAM_FLOAT, posYH, &params.pos[1].H)
PARAM_ADD(PARAM_FLOAT, posYF1, &params.pos[1].F1)
PARAM_ADD(PARAM_FLOAT, posYF2, &params.pos[1].F2)
PARAM_ADD(PARAM_FLOAT, posZK, &params.pos[2].K)
PARAM_ADD(PARAM_FLOAT, posZB, &params.pos[2].B)
PARAM_ADD(PARAM_FLOAT, posZH, &params.pos[2].H)
PARAM_ADD(PARAM_FLOAT, posZF1, &params.pos[2].F1)
PARAM_ADD(PARAM_FLOAT, posZF2, &params.pos[2].F2)
PARAM_ADD(PARAM_FLOAT, attXK, &params.att[0].K)
PARAM_ADD(PARAM_FLOAT, attXB, &params.att[0].B)
PARAM_ADD(PARAM_FLOAT, attXH, &params.att[0].H)
PARAM_ADD(PARAM_FLOAT, attXF1, &params.att[0].F1)
PARAM_ADD(PARAM_FLOAT, attXF2, &params.att[0].F2)
PARAM_ADD(PARAM_FLOAT, attYK, &params.att[1].K)
PARAM_ADD(PARAM_FLOAT, attYB, &params.att[1].B)
PARAM_ADD(PARAM_FLOAT, attYH, &params.att[1].H)
PARAM_ADD(PARAM_FLOAT, attYF1, &params.att[1].F1)
PARAM_ADD(PARAM_FLOAT, attYF2, &params.att[1].F2)
PARAM_ADD(PARAM_FLOAT, attZK, &params.att[2].K)
PARAM_ADD(PARAM_FLOAT, attZB, &params.att[2].B)
PARAM_ADD(PARAM_FLOAT, attZH, &params.att[2].H)
PARAM_ADD(PARAM_FLOAT, attZF1, &params.att[2].F1)
PARAM_ADD(PARAM_FLOAT, attZF2, &params.att[2].F2)
PARAM_GROUP_STOP(psta)

LOG_GROUP_START(psta)
LOG_ADD(LOG_FLOAT, posXa, &core.pos[0].a)
LOG_ADD(LOG_FLOAT, posYa, &core.pos[1].a)
LOG_ADD(LOG_FLOAT, posZa, &core.pos[2].a)
LOG_ADD(LOG_FLOAT, posXv, &core.pos[0].v)
LOG_ADD(LOG_FLOAT, posYv, &core.pos[1].v)
LOG_ADD(LOG_FLOAT, posZv, &core.pos[2].v)
LOG_ADD(LOG_FLOAT, attXa, &core.att[0].a)
LOG_ADD(LOG_FLOAT, attYa, &core.att[1].a)
LOG_ADD(LOG_FLOAT, attZa, &core.att[2].a)
LOG_ADD(LOG_FLOAT, attXv, &core.att[0].v)
LOG_ADD(LOG_FLOAT, attYv, &core.att[1].v)
LOG_ADD(LOG_FLOAT, attZv, &core.att[2].v)
LOG_ADD(LOG_FLOAT, fX, &core.f_hat[0])
LOG_ADD(LOG_FLOAT, fY, &core.f_hat[1])
LOG_ADD(LOG_FLOAT, fZ, &core.f_hat[2])
LOG_ADD(LOG_FLOAT, mX, &core.M_hat[0])
LOG_ADD(LOG_FLOAT, mY, &core.M_hat[1])
LOG_ADD(LOG_FLOAT, mZ, &core.M_hat[2])
LOG_ADD(LOG_UINT32, flags, &out.flags)
LOG_ADD(LOG_UINT32, faults, &core.faults)
LOG_GROUP_STOP(psta)
