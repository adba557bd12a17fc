/* See cf_common.h. */
#include <math.h>
#include <string.h>

#include "cf_common.h"

static float degrees_of(float rad)
{
    return rad * (180.0f / 3.14159265358979f);
}

void pil_cf_map(const struct pil_input *in, setpoint_t *setpoint, sensorData_t *sensors,
                state_t *state)
{
    memset(setpoint, 0, sizeof *setpoint);
    memset(sensors, 0, sizeof *sensors);
    memset(state, 0, sizeof *state);

    const float qw = in->q[0], qx = in->q[1], qy = in->q[2], qz = in->q[3];
    state->attitudeQuaternion.x = qx;
    state->attitudeQuaternion.y = qy;
    state->attitudeQuaternion.z = qz;
    state->attitudeQuaternion.w = qw;
    /* ZYX Euler angles of the body -> world rotation, then the legacy pitch sign. */
    state->attitude.roll = degrees_of(atan2f(2.0f * (qw * qx + qy * qz),
                                             1.0f - 2.0f * (qx * qx + qy * qy)));
    state->attitude.pitch = -degrees_of(asinf(fmaxf(-1.0f, fminf(1.0f, 2.0f * (qw * qy - qz * qx)))));
    state->attitude.yaw = degrees_of(atan2f(2.0f * (qw * qz + qx * qy),
                                            1.0f - 2.0f * (qy * qy + qz * qz)));
    state->position.x = in->p[0];
    state->position.y = in->p[1];
    state->position.z = in->p[2];
    state->velocity.x = in->v[0];
    state->velocity.y = in->v[1];
    state->velocity.z = in->v[2];

    sensors->gyro.x = degrees_of(in->w[0]);
    sensors->gyro.y = degrees_of(in->w[1]);
    sensors->gyro.z = degrees_of(in->w[2]);
    sensors->acc.z = 1.0f; /* g; read only by Mellinger's log copy */

    setpoint->mode.x = modeAbs;
    setpoint->mode.y = modeAbs;
    setpoint->mode.z = modeAbs;
    setpoint->mode.yaw = modeAbs;
    setpoint->position.x = in->ref_p[0];
    setpoint->position.y = in->ref_p[1];
    setpoint->position.z = in->ref_p[2];
    setpoint->velocity.x = in->ref_v[0];
    setpoint->velocity.y = in->ref_v[1];
    setpoint->velocity.z = in->ref_v[2];
    setpoint->acceleration.x = in->ref_a[0];
    setpoint->acceleration.y = in->ref_a[1];
    setpoint->acceleration.z = in->ref_a[2];
    setpoint->jerk.x = in->ref_j[0];
    setpoint->jerk.y = in->ref_j[1];
    setpoint->jerk.z = in->ref_j[2];
    setpoint->attitude.yaw = degrees_of(in->ref_yaw);
    setpoint->attitudeRate.yaw = degrees_of(in->ref_yaw_rate);
}
