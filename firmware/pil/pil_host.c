/*
 * The host side of the harness: the same program with stdio files and no counters,
 * the float32 reference the target's outputs are compared with.
 */
#include <stdio.h>
#include <stdlib.h>

#include "pil.h"

static FILE *file_in;
static FILE *file_out;

int pil_open(const char *input_name, const char *output_name)
{
    file_in = fopen(input_name, "rb");
    file_out = fopen(output_name, "wb");
    return (file_in == NULL || file_out == NULL) ? -1 : 0;
}

int pil_read(void *buf, uint32_t length)
{
    return fread(buf, 1, length, file_in) == length ? 0 : -1;
}

int pil_write(const void *buf, uint32_t length)
{
    return fwrite(buf, 1, length, file_out) == length ? 0 : -1;
}

void pil_close(void)
{
    fclose(file_in);
    fclose(file_out);
}

void pil_message(const char *text)
{
    fputs(text, stderr);
}

void pil_exit(int status)
{
    exit(status);
}

const uint32_t pil_counted = 0u;

void pil_counter_start(void) {}

uint32_t pil_ticks(void)
{
    return 0u;
}

uint32_t pil_ticks_elapsed(uint32_t before, uint32_t after)
{
    return before - after;
}

void pil_stack_paint(void) {}

uint32_t pil_stack_used(void)
{
    return 0u;
}

void pil_calib_loop(uint32_t n)
{
    (void)n;
}

void pil_nop(void) {}
