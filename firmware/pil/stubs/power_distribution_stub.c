/*
 * The one symbol the firmware's controller_lee.c uses outside the controller math:
 * powerDistributionGetMaxThrust, needed only for attitude setpoints without a
 * position mode.  The harness sends position setpoints, so reaching it is an error:
 * the run stops with status 4 instead of inventing a thrust limit.
 */
#include "pil.h"
#include "power_distribution.h"

float powerDistributionGetMaxThrust(void)
{
    pil_message("pil: powerDistributionGetMaxThrust reached (attitude-only setpoint)\n");
    pil_exit(4);
}
