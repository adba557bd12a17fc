/*
 * The recorded input mapped onto the Crazyflie firmware's structs (stabilizer_types.h),
 * shared by the Mellinger and Lee adapters.
 *
 * The firmware's world frame is z up and its body frame x forward, y left, z up, as in
 * psta, so positions, velocities and the quaternion pass unchanged (the quaternion
 * reordered to x, y, z, w).  Units differ: gyro in deg/s, attitude and yaw setpoints in
 * deg, state->attitude in the legacy convention with pitch inverted (stabilizer_types.h).
 * Setpoints: position mode (modeAbs) on x, y and z with velocity, acceleration and jerk
 * feed-forward, absolute yaw with its rate, as the firmware's high-level commander sends.
 */
#ifndef PSTA_PIL_CF_COMMON_H
#define PSTA_PIL_CF_COMMON_H

#include "pil.h"
#include "stabilizer_types.h"

void pil_cf_map(const struct pil_input *in, setpoint_t *setpoint, sensorData_t *sensors,
                state_t *state);

#endif
