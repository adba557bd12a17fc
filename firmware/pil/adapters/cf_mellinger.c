/*
 * The firmware's Mellinger controller (controller_mellinger.c, compiled from the
 * vendored tree) in the harness.  Outputs: u[0] thrust command (the firmware's PWM
 * scale, massThrust * N), u[1..3] roll, pitch and yaw commands (int16 legacy units).
 * Every step is an attitude tick (stabilizerStep 0 passes RATE_DO_EXECUTE).
 */
#include "cf_common.h"
#include "controller_mellinger.h"
#include "pil_adapter.h"

static controllerMellinger_t self;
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
    controllerMellingerInit(&self);
    return 0;
}

void pil_adapter_prepare(const struct pil_input *in)
{
    pil_cf_map(in, &setpoint, &sensors, &state);
}

void pil_adapter_run(void)
{
    controllerMellinger(&self, &control, &setpoint, &sensors, &state, 0u);
}

void pil_adapter_collect(struct pil_output *out)
{
    out->u[0] = control.thrust;
    out->u[1] = (float)control.roll;
    out->u[2] = (float)control.pitch;
    out->u[3] = (float)control.yaw;
}
