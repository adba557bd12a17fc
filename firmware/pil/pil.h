/*
 * Processor-in-the-loop harness: the record formats and the platform interface.
 *
 * One program (pil_main.c) replays a recorded flight through one controller
 * adapter and writes every output.  It builds twice: for the Cortex-M4F under
 * QEMU (pil_target.c: semihosting files, SysTick, stack painting) and for the
 * host (pil_host.c: stdio, no counters), so that the two output files can be
 * compared word for word.
 *
 * Input file "pil_in.bin" (little endian):
 *   char     magic[8]   "PSTAPIL1"
 *   uint32_t n_steps
 *   uint32_t n_fields   (must equal PIL_INPUT_FIELDS)
 *   float    dt         control period, s
 *   uint32_t n_params   bytes of the controller's parameter image (0: its defaults)
 *   then the parameter image (at most PIL_PARAMS_CAPACITY bytes; for psta's core a
 *   psta_params_t as psta.firmware.params.c_params fills it), then n_steps records
 *   of struct pil_input.
 *
 * Output file "pil_out.bin":
 *   char     magic[8]   "PSTAPILO"
 *   uint32_t n_steps, n_out (PIL_OUTPUT_FIELDS), counted (1 on the target)
 *   uint32_t calibration[PIL_CALIBRATION_WORDS]   counter ticks, see pil_main.c
 *   then n_steps records of struct pil_output.
 *
 * Frames and units of the input: world ENU (z up), body FLU, SI units; the
 * attitude is the body -> world rotation as a Hamilton quaternion, scalar
 * first.  Each adapter converts to its controller's conventions.
 */
#ifndef PSTA_PIL_H
#define PSTA_PIL_H

#include <stdint.h>

#define PIL_INPUT_FIELDS 28
#define PIL_OUTPUT_FIELDS 8
#define PIL_CALIBRATION_WORDS 5
#define PIL_PARAMS_CAPACITY 2048

/* One control period of a recorded flight (a measurement and a reference). */
struct pil_input {
    float t;            /* time, s */
    float p[3];         /* position, m, world */
    float v[3];         /* velocity, m/s, world */
    float q[4];         /* attitude body -> world, (w, x, y, z) */
    float w[3];         /* angular velocity, rad/s, body */
    float ref_p[3];     /* reference position, m, world */
    float ref_v[3];     /* reference velocity, m/s */
    float ref_a[3];     /* reference acceleration, m/s^2 */
    float ref_j[3];     /* reference jerk, m/s^3 */
    float ref_yaw;      /* reference yaw, rad */
    float ref_yaw_rate; /* reference yaw rate, rad/s */
};

/* One controller output; the adapter names the meaning of u (pil_adapter.h). */
struct pil_output {
    float u[PIL_OUTPUT_FIELDS];
    uint32_t flags;        /* adapter-defined status bits (bit 0: output held) */
    uint32_t ticks;        /* counter ticks of the step call (0 on the host) */
    uint32_t stack_bytes;  /* stack the step call used, bytes (0 on the host) */
};

/* Platform: one input and one output file, read and written in order; messages; exit. */
int pil_open(const char *input_name, const char *output_name);
int pil_read(void *buf, uint32_t length);
int pil_write(const void *buf, uint32_t length);
void pil_close(void);
void pil_message(const char *text);
void pil_exit(int status) __attribute__((noreturn));

/* The counter: pil_counter_start arms it; pil_ticks reads it (counting down on the target). */
void pil_counter_start(void);
uint32_t pil_ticks(void);
uint32_t pil_ticks_elapsed(uint32_t before, uint32_t after);
extern const uint32_t pil_counted;

/* Stack painting: fill the free stack below the caller's frame, then find the low water. */
void pil_stack_paint(void);
uint32_t pil_stack_used(void);

/* Loops of known length for the counter's calibration (pil_calib.S on the target). */
void pil_calib_loop(uint32_t n);
void pil_nop(void);

#endif
