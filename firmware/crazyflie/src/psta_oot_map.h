/*
 * psta_oot_map.h -- the Crazyflie firmware's structs (stabilizer_types.h) <-> psta's C core
 * (psta_core.h). Pure functions, no firmware services: compiled for the firmware and, in
 * psta's tests, for the host against the same headers.
 *
 * Frames: the firmware's world frame is z up and its body frame FLU, as psta's; positions
 * m, velocities m/s. Its gyro is in deg/s (body), its yaw setpoints in deg; its quaternion
 * is (x, y, z, w), body -> world. Its Euler angles (state->attitude) are not used: their
 * pitch is inverted (legacy CF2 convention); the quaternion is unambiguous.
 */
#ifndef PSTA_OOT_MAP_H
#define PSTA_OOT_MAP_H

#include <stdint.h>

#include "psta_core.h"
#include "stabilizer_types.h"

/* How far a velocity-mode position reference may lead the vehicle, m */
#define PSTA_CF_CARROT_M 0.2f

/* What the reference remembers between calls (velocity and yaw-rate modes integrate). */
typedef struct {
    float p[3];       /* position reference of an axis in velocity mode, m, world */
    int32_t p_on[3];  /* 1 while axis i is in velocity mode and p[i] is its reference */
    float yaw;        /* yaw reference when yaw is in rate mode or not commanded, rad */
    int32_t yaw_on;   /* 1 once yaw has a value */
} psta_cf_memory_t;

/* Forget the integrated references (a new flight). */
void psta_cf_memory_reset(psta_cf_memory_t *mem);

/* state_t and sensorData_t -> psta_measurement_t: p, v as they are, R from the quaternion,
 * w = gyro in rad/s. */
void psta_cf_measurement(const state_t *state, const sensorData_t *sensors,
                         psta_measurement_t *m);

/*
 * setpoint_t -> psta_reference_t. Returns 1 when the setpoint commands a position or a
 * velocity on some axis, 0 when it commands none (x, y and z modeDisable: the commander's
 * idle setpoint, or an attitude/thrust setpoint, which the core does not fly).
 *
 * Per axis: modeAbs takes position, velocity, acceleration and jerk (the high-level
 * commander's and the full-state setpoints, as controller_mellinger.c and controller_lee.c
 * read them); modeVelocity takes the velocity (rotated by the yaw when velocity_body) and
 * integrates a position reference from the current position, kept within PSTA_CF_CARROT_M
 * of it; an axis in modeDisable while others fly holds its position.
 * Yaw: modeAbs -> attitude.yaw (deg) and attitudeRate.yaw (deg/s); modeVelocity ->
 * integrated attitudeRate.yaw; quat modeAbs (full state) -> the quaternion's yaw and
 * attitudeRate.yaw; otherwise held.
 */
int32_t psta_cf_reference(const setpoint_t *setpoint, const state_t *state, float dt,
                          psta_cf_memory_t *mem, psta_reference_t *r);

/* psta_output_t -> control_t in force-torque mode (thrustSi N, torque N m body), the thrust
 * clipped to [0, thrust_max_n]. */
void psta_cf_control(const psta_output_t *out, float thrust_max_n, control_t *control);

#endif /* PSTA_OOT_MAP_H */
