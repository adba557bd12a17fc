/*
 * psta's float32 core (firmware/core, psta_core.h) in the harness: psta_step for the
 * controller that params.kind names (PSTA cascade, PSTA-obs or PSMC).
 *
 * The parameter image is a psta_params_t as psta.firmware.params.c_params fills it
 * (every field 4 bytes wide, so the host's ctypes image is the target's struct).  The
 * input's quaternion becomes the row-major R with psta_quat_to_rotation, outside the
 * count.  Outputs: u[0] thrust, N; u[1..3] moment, N m, body FLU; flags: psta_output_t.
 */
#include <string.h>

#include "pil_adapter.h"
#include "psta_core.h"

static psta_params_t params;
static psta_state_t state;
static psta_measurement_t meas;
static psta_reference_t ref;
static psta_output_t output;

int pil_adapter_init(float dt, const void *image, uint32_t n_params)
{
    if (n_params != sizeof params) {
        return 1;
    }
    memcpy(&params, image, sizeof params);
    if (params.dt != dt) {
        return 1;
    }
    return psta_init(&state, &params) == PSTA_OK ? 0 : 1;
}

void pil_adapter_prepare(const struct pil_input *in)
{
    for (int i = 0; i < 3; ++i) {
        meas.p[i] = in->p[i];
        meas.v[i] = in->v[i];
        meas.w[i] = in->w[i];
        ref.p[i] = in->ref_p[i];
        ref.v[i] = in->ref_v[i];
        ref.a[i] = in->ref_a[i];
        ref.j[i] = in->ref_j[i];
    }
    psta_quat_to_rotation(in->q, meas.R);
    ref.yaw = in->ref_yaw;
    ref.yaw_rate = in->ref_yaw_rate;
}

void pil_adapter_run(void)
{
    (void)psta_step(&params, &state, &meas, &ref, &output);
}

void pil_adapter_collect(struct pil_output *out)
{
    out->u[0] = output.thrust;
    for (int i = 0; i < 3; ++i) {
        out->u[1 + i] = output.moment[i];
    }
    out->flags = output.flags;
}
