/*
 * The Cortex-M4F side of the harness: ARM semihosting for files and exit, SysTick as
 * the step counter, stack painting.  Runs on QEMU's netduinoplus2 (STM32F405, the
 * Crazyflie's microcontroller) started with -semihosting-config enable=on,target=native.
 *
 * Semihosting calls (ARM "Semihosting for AArch32 and AArch64", v3): BKPT 0xAB with
 * the operation in r0 and a pointer to its argument block in r1, result in r0.
 */
#include <stddef.h>
#include <stdint.h>

#include "pil.h"

enum {
    SYS_OPEN = 0x01,
    SYS_CLOSE = 0x02,
    SYS_WRITE0 = 0x04,
    SYS_WRITE = 0x05,
    SYS_READ = 0x06,
    SYS_EXIT = 0x18,
    ADP_STOPPED_APPLICATION_EXIT = 0x20026,
    ADP_STOPPED_RUN_TIME_ERROR = 0x20023,
    OPEN_MODE_RB = 1,
    OPEN_MODE_WB = 5
};

static int semihost(int op, const void *arg)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static uint32_t string_length(const char *s)
{
    uint32_t n = 0;
    while (s[n] != '\0') {
        ++n;
    }
    return n;
}

static int handle_in = -1;
static int handle_out = -1;

static int open_file(const char *name, uint32_t mode)
{
    uint32_t args[3] = {(uint32_t)(uintptr_t)name, mode, string_length(name)};
    return semihost(SYS_OPEN, args);
}

int pil_open(const char *input_name, const char *output_name)
{
    handle_in = open_file(input_name, OPEN_MODE_RB);
    handle_out = open_file(output_name, OPEN_MODE_WB);
    return (handle_in < 0 || handle_out < 0) ? -1 : 0;
}

int pil_read(void *buf, uint32_t length)
{
    uint32_t args[3] = {(uint32_t)handle_in, (uint32_t)(uintptr_t)buf, length};
    return semihost(SYS_READ, args) == 0 ? 0 : -1; /* r0: bytes NOT read */
}

int pil_write(const void *buf, uint32_t length)
{
    uint32_t args[3] = {(uint32_t)handle_out, (uint32_t)(uintptr_t)buf, length};
    return semihost(SYS_WRITE, args) == 0 ? 0 : -1;
}

void pil_close(void)
{
    uint32_t args[1];
    args[0] = (uint32_t)handle_in;
    (void)semihost(SYS_CLOSE, args);
    args[0] = (uint32_t)handle_out;
    (void)semihost(SYS_CLOSE, args);
}

void pil_message(const char *text)
{
    (void)semihost(SYS_WRITE0, text);
}

void pil_exit(int status)
{
    /* AArch32 SYS_EXIT takes the reason itself in r1; QEMU exits 0 for ApplicationExit. */
    uintptr_t reason = status == 0 ? ADP_STOPPED_APPLICATION_EXIT : ADP_STOPPED_RUN_TIME_ERROR;
    (void)semihost(SYS_EXIT, (const void *)reason);
    for (;;) {
    }
}

/* SysTick (ARMv7-M ARM B3.3): 24-bit down counter on the processor clock, no interrupt. */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_MASK 0x00FFFFFFu

const uint32_t pil_counted = 1u;

void pil_counter_start(void)
{
    SYST_CSR = 0u;
    SYST_RVR = SYST_MASK;
    SYST_CVR = 0u;
    SYST_CSR = 0x5u; /* CLKSOURCE = processor clock, ENABLE */
}

uint32_t pil_ticks(void)
{
    return SYST_CVR;
}

uint32_t pil_ticks_elapsed(uint32_t before, uint32_t after)
{
    return (before - after) & SYST_MASK;
}

/* Stack painting: pil_stack_paint (pil_calib.S, no stack of its own) fills
 * [__stack_bottom, sp) with PIL_PAINT and remembers sp; pil_stack_used finds
 * the lowest word that changed since. */
#define PIL_PAINT 0xC5C5C5C5u
extern uint32_t __stack_bottom[];
extern uint32_t pil_painted_top;

uint32_t pil_stack_used(void)
{
    const uint32_t *word = __stack_bottom;
    while ((uint32_t)(uintptr_t)word < pil_painted_top && *word == PIL_PAINT) {
        ++word;
    }
    return pil_painted_top - (uint32_t)(uintptr_t)word;
}
