/*
 * Stand-in for the firmware's param.h in the processor-in-the-loop harness: the
 * parameter-table macros expand to nothing, so the controllers' PARAM_GROUP blocks
 * add no table to the image and need no parameter subsystem.  The controllers'
 * default gains are their own initialisers; nothing here changes the control math.
 */
#ifndef PSTA_PIL_STUB_PARAM_H
#define PSTA_PIL_STUB_PARAM_H

#define PARAM_GROUP_START(NAME)
#define PARAM_GROUP_STOP(NAME)
#define PARAM_ADD(TYPE, NAME, ADDRESS)
#define PARAM_ADD_CORE(TYPE, NAME, ADDRESS)
#define PARAM_ADD_WITH_CALLBACK(TYPE, NAME, ADDRESS, CALLBACK)

#endif
