/*
 * psta_oot_map.c -- the Crazyflie firmware's structs <-> psta's C core (psta_oot_map.h).
 */
#include "psta_oot_map.h"

#include <math.h>

#define PSTA_CF_DEG2RAD 0.017453292519943295f

static float clampf(float x, float lo, float hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}

/* yaw (rad) of a body -> world quaternion (x, y, z, w): ZYX Euler angle */
static float quat_yaw(float x, float y, float z, float w)
{
    return atan2f(2.0f * (w * z + x * y), 1.0f - 2.0f * (y * y + z * z));
}

void psta_cf_memory_reset(psta_cf_memory_t *mem)
{
    int i;
    for (i = 0; i < 3; ++i) {
        mem->p[i] = 0.0f;
        mem->p_on[i] = 0;
    }
    mem->yaw = 0.0f;
    mem->yaw_on = 0;
}

void psta_cf_measurement(const state_t *state, const sensorData_t *sensors,
                         psta_measurement_t *m)
{
    const quaternion_t *q = &state->attitudeQuaternion;
    const float wxyz[4] = {q->w, q->x, q->y, q->z};
    m->p[0] = state->position.x;
    m->p[1] = state->position.y;
    m->p[2] = state->position.z;
    m->v[0] = state->velocity.x;
    m->v[1] = state->velocity.y;
    m->v[2] = state->velocity.z;
    psta_quat_to_rotation(wxyz, m->R);
    m->w[0] = sensors->gyro.x * PSTA_CF_DEG2RAD;
    m->w[1] = sensors->gyro.y * PSTA_CF_DEG2RAD;
    m->w[2] = sensors->gyro.z * PSTA_CF_DEG2RAD;
}

int32_t psta_cf_reference(const setpoint_t *sp, const state_t *state, float dt,
                          psta_cf_memory_t *mem, psta_reference_t *r)
{
    const stab_mode_t mode[3] = {sp->mode.x, sp->mode.y, sp->mode.z};
    const float pos[3] = {state->position.x, state->position.y, state->position.z};
    const float sp_p[3] = {sp->position.x, sp->position.y, sp->position.z};
    const float sp_a[3] = {sp->acceleration.x, sp->acceleration.y, sp->acceleration.z};
    const float sp_j[3] = {sp->jerk.x, sp->jerk.y, sp->jerk.z};
    const quaternion_t *q = &state->attitudeQuaternion;
    const float yaw_now = quat_yaw(q->x, q->y, q->z, q->w);
    float sp_v[3] = {sp->velocity.x, sp->velocity.y, sp->velocity.z};
    int i;

    if (mode[0] == modeDisable && mode[1] == modeDisable && mode[2] == modeDisable) {
        psta_cf_memory_reset(mem);
        return 0;
    }
    if (!mem->yaw_on) {
        mem->yaw = yaw_now;
        mem->yaw_on = 1;
    }
    if (sp->velocity_body) { /* body-frame velocity: rotate by the current yaw */
        const float c = cosf(yaw_now), s = sinf(yaw_now);
        const float vx = sp_v[0], vy = sp_v[1];
        sp_v[0] = c * vx - s * vy;
        sp_v[1] = s * vx + c * vy;
    }
    for (i = 0; i < 3; ++i) {
        r->a[i] = 0.0f;
        r->j[i] = 0.0f;
        if (mode[i] == modeAbs) {
            r->p[i] = sp_p[i];
            r->v[i] = sp_v[i];
            r->a[i] = sp_a[i];
            r->j[i] = sp_j[i];
            mem->p_on[i] = 0;
            continue;
        }
        if (!mem->p_on[i]) {
            mem->p[i] = pos[i];
            mem->p_on[i] = 1;
        }
        r->v[i] = mode[i] == modeVelocity ? sp_v[i] : 0.0f;
        mem->p[i] = clampf(mem->p[i] + r->v[i] * dt, pos[i] - PSTA_CF_CARROT_M,
                           pos[i] + PSTA_CF_CARROT_M);
        r->p[i] = mem->p[i];
    }

    r->yaw_rate = sp->attitudeRate.yaw * PSTA_CF_DEG2RAD;
    if (sp->mode.yaw == modeAbs) {
        mem->yaw = sp->attitude.yaw * PSTA_CF_DEG2RAD;
    } else if (sp->mode.yaw == modeVelocity) {
        mem->yaw += r->yaw_rate * dt;
    } else if (sp->mode.quat == modeAbs) {
        const quaternion_t *qs = &sp->attitudeQuaternion;
        mem->yaw = quat_yaw(qs->x, qs->y, qs->z, qs->w);
    } else {
        r->yaw_rate = 0.0f;
    }
    mem->yaw = atan2f(sinf(mem->yaw), cosf(mem->yaw));
    r->yaw = mem->yaw;
    return 1;
}

void psta_cf_control(const psta_output_t *out, float thrust_max_n, control_t *control)
{
    control->controlMode = controlModeForceTorque;
    control->thrustSi = clampf(out->thrust, 0.0f, thrust_max_n);
    control->torqueX = out->moment[0];
    control->torqueY = out->moment[1];
    control->torqueZ = out->moment[2];
}
