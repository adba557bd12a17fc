/* Routines whose instruction counts are known exactly (Thumb-2, Cortex-M4).
 *
 * pil_calib_loop(n): for n > 0 it executes 2 n + 2 instructions
 *   (cbz, then n times subs + bne, then bx lr).
 * pil_nop(): one instruction (bx lr).
 * pil_stack_paint(): fills [__stack_bottom, sp) with 0xC5C5C5C5 without pushing
 *   anything, and stores sp in pil_painted_top.
 */
    .syntax unified
    .thumb
    .text

    .global pil_calib_loop
    .type pil_calib_loop, %function
    .thumb_func
pil_calib_loop:
    cbz r0, 2f
1:  subs r0, r0, #1
    bne 1b
2:  bx lr
    .size pil_calib_loop, . - pil_calib_loop

    .global pil_nop
    .type pil_nop, %function
    .thumb_func
pil_nop:
    bx lr
    .size pil_nop, . - pil_nop

    .global pil_stack_paint
    .type pil_stack_paint, %function
    .thumb_func
pil_stack_paint:
    ldr r0, =__stack_bottom
    mov r1, sp
    ldr r2, =pil_painted_top
    str r1, [r2]
    ldr r2, =0xC5C5C5C5
3:  cmp r0, r1
    bhs 4f
    str r2, [r0], #4
    b 3b
4:  bx lr
    .size pil_stack_paint, . - pil_stack_paint

    .bss
    .align 2
    .global pil_painted_top
pil_painted_top:
    .space 4
