/*
 * Replays a recorded flight (pil_in.bin) through one controller adapter and writes its
 * outputs, with the counter ticks and stack bytes of every step (pil_out.bin); formats
 * in pil.h.
 *
 * Counting: every counted call goes through timed(), so the overhead is the same for
 * all of them.  The calibration words are the ticks of timed(pil_nop) and of
 * timed() over pil_calib_loop(CALIB_SHORT) and pil_calib_loop(CALIB_LONG); the two
 * loops differ by exactly 2 (CALIB_LONG - CALIB_SHORT) instructions (pil_calib.S),
 * which is how the reader checks that a tick is an instruction and scales ticks to
 * instructions.  The last word is the stack timed(pil_nop) uses, bytes: the probe's
 * own share of every step's stack figure.
 */
#include <stdint.h>
#include <string.h>

#include "pil.h"
#include "pil_adapter.h"

_Static_assert(sizeof(struct pil_input) == 4 * PIL_INPUT_FIELDS, "pil_input has padding");
_Static_assert(sizeof(struct pil_output) == 4 * (PIL_OUTPUT_FIELDS + 3), "pil_output has padding");

#define CALIB_SHORT 1000u
#define CALIB_LONG 10000u

static void calib_short(void)
{
    pil_calib_loop(CALIB_SHORT);
}

static void calib_long(void)
{
    pil_calib_loop(CALIB_LONG);
}

static __attribute__((noinline)) uint32_t timed(void (*volatile fn)(void))
{
    uint32_t before = pil_ticks();
    fn();
    uint32_t after = pil_ticks();
    return pil_ticks_elapsed(before, after);
}

static int fail(const char *why)
{
    pil_message(why);
    return 1;
}

int main(void)
{
    struct {
        char magic[8];
        uint32_t n_steps;
        uint32_t n_fields;
        float dt;
        uint32_t n_params;
    } head;
    static uint32_t params[PIL_PARAMS_CAPACITY / 4];
    if (pil_open("pil_in.bin", "pil_out.bin") != 0) {
        return fail("pil: cannot open pil_in.bin or pil_out.bin\n");
    }
    if (pil_read(&head, sizeof head) != 0 || memcmp(head.magic, "PSTAPIL1", 8) != 0 ||
        head.n_fields != PIL_INPUT_FIELDS) {
        return fail("pil: pil_in.bin is not a PSTAPIL1 file with PIL_INPUT_FIELDS fields\n");
    }
    if (head.n_params > sizeof params || pil_read(params, head.n_params) != 0) {
        return fail("pil: the parameter image is larger than PIL_PARAMS_CAPACITY or cut\n");
    }
    if (pil_adapter_init(head.dt, params, head.n_params) != 0) {
        return fail("pil: the controller refused its parameters\n");
    }
    pil_counter_start();
    struct {
        char magic[8];
        uint32_t n_steps;
        uint32_t n_out;
        uint32_t counted;
        uint32_t calibration[PIL_CALIBRATION_WORDS];
    } out_head = {{'P', 'S', 'T', 'A', 'P', 'I', 'L', 'O'}, head.n_steps, PIL_OUTPUT_FIELDS,
                  pil_counted, {timed(pil_nop), timed(calib_short), timed(calib_long),
                                CALIB_LONG - CALIB_SHORT, 0u}};
    pil_stack_paint();
    (void)timed(pil_nop);
    out_head.calibration[4] = pil_stack_used();
    if (pil_write(&out_head, sizeof out_head) != 0) {
        return fail("pil: cannot write pil_out.bin\n");
    }
    for (uint32_t k = 0; k < head.n_steps; ++k) {
        struct pil_input in;
        struct pil_output out;
        if (pil_read(&in, sizeof in) != 0) {
            return fail("pil: pil_in.bin ends early\n");
        }
        memset(&out, 0, sizeof out);
        pil_adapter_prepare(&in);
        pil_stack_paint();
        out.ticks = timed(pil_adapter_run);
        out.stack_bytes = pil_stack_used();
        pil_adapter_collect(&out);
        if (pil_write(&out, sizeof out) != 0) {
            return fail("pil: cannot write pil_out.bin\n");
        }
    }
    pil_close();
    return 0;
}
