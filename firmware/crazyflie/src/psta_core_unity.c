/*
 * psta_core_unity.c -- psta's float32 C core (firmware/core, $(PSTA_CORE)) compiled inside
 * the app: Kbuild builds only sources below the app's folder, so this file includes the
 * core's sources (found through -I$(PSTA_CORE), see the Makefile). The hummingbird and
 * paper presets of psta_params_presets.c are not included: the app brings its own
 * parameters (psta_cf_params.c).
 */
#include "psta_law.c"
#include "psta_control_math.c"
#include "psta_cascade.c"
#include "psta_observer.c"
#include "psta_core.c"
