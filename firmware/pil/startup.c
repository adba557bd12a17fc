/*
 * Reset for the harness on a Cortex-M4F (QEMU netduinoplus2, STM32F405): the vector
 * table, .data copied from flash, .bss cleared, the FPU enabled (CPACR CP10/CP11 full
 * access, ARMv7-M ARM B3.2.20), then main; main's return value is the exit status.
 * Every fault ends the run through semihosting with a non-zero status.
 */
#include <stdint.h>

#include "pil.h"

extern uint32_t __data_load[], __data_start[], __data_end[], __bss_start[], __bss_end[];
extern uint32_t __stack_top[];
int main(void);

void pil_reset(void) __attribute__((noreturn));
void pil_fault(void) __attribute__((noreturn));

void pil_reset(void)
{
    const uint32_t *src = __data_load;
    for (uint32_t *dst = __data_start; dst < __data_end; ++dst, ++src) {
        *dst = *src;
    }
    for (uint32_t *dst = __bss_start; dst < __bss_end; ++dst) {
        *dst = 0u;
    }
    volatile uint32_t *cpacr = (volatile uint32_t *)0xE000ED88u;
    *cpacr |= 0xFu << 20;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    pil_exit(main());
}

void pil_fault(void)
{
    pil_message("pil: fault\n");
    pil_exit(3);
}

/* Initial stack pointer, reset, then NMI, HardFault, MemManage, BusFault, UsageFault. */
__attribute__((section(".vectors"), used)) static void (*const vectors[8])(void) = {
    (void (*)(void))(uintptr_t)__stack_top, pil_reset, pil_fault, pil_fault, pil_fault,
    pil_fault, pil_fault, pil_fault,
};
