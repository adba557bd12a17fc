/*
 * The firmware's Lee controller (controller_lee.c, compiled from the vendored tree) in
 * the harness.  Outputs (controlModeForceTorque): u[0] thrust, N; u[1..3] torque, N m,
 * body.  Every step is an attitude tick (stabilizerStep 0 passes RATE_DO_EXECUTE).
 */
#include "cf_common.h"
#include "math3d.h" /* controller_lee.h uses struct vec without including it */
#include "controller_lee.h"
#include "pil_adapter.h"

static controllerLee_t self;
static control_t control;
static setpoint_t setpoint;
static sensorData_t sensors;
static state_t state;

int pil_adapter_init(float dt, const void *params, uint32_t n_params)
{
    (void)dt; /* the controller uses 1 / ATTITUDE_RATE */
    (void)params;
    if (n_params != 0u) {
        return 1; /* the firmware's default gains only */
    }
    controllerLeeInit(&self);
    return 0;
}

void pil_adapter_prepare(const struct pil_input *in)
{
    pil_cf_map(in, &setpoint, &sensors, &state);
}

void pil_adapter_run(void)
{
    controllerLee(&self, &control, &setpoint, &sensors, &state, 0u);
}

void pil_adapter_collect(struct pil_output *out)
{
    out->u[0] = control.thrustSi;
    out->u[1] = control.torque[0];
    out->u[2] = control.torque[1];
    out->u[3] = control.torque[2];
}
