/*
 * Stand-in for the firmware's log.h in the processor-in-the-loop harness: the
 * log-table macros expand to nothing (no log subsystem, no table in the image).
 */
#ifndef PSTA_PIL_STUB_LOG_H
#define PSTA_PIL_STUB_LOG_H

#define LOG_GROUP_START(NAME)
#define LOG_GROUP_STOP(NAME)
#define LOG_ADD(TYPE, NAME, ADDRESS)
#define LOG_ADD_CORE(TYPE, NAME, ADDRESS)
#define LOG_ADD_BY_FUNCTION(TYPE, NAME, ADDRESS)

#endif
