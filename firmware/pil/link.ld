/* Memory of the STM32F405 as QEMU's netduinoplus2 maps it: 1 MiB flash at 0x08000000
 * (aliased at 0, where the core fetches its vector table), 128 KiB SRAM at 0x20000000.
 * The top PIL_STACK_SIZE bytes of SRAM are the stack; pil_stack_paint fills them. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 1024K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 128K
}

PIL_STACK_SIZE = 16K;
ENTRY(pil_reset)

SECTIONS
{
    .text : {
        KEEP(*(.vectors))
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
    } > FLASH
    .ARM.exidx : { *(.ARM.exidx*) } > FLASH
    .data : {
        . = ALIGN(4);
        __data_start = .;
        *(.data*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > FLASH
    __data_load = LOADADDR(.data);
    .bss (NOLOAD) : {
        . = ALIGN(4);
        __bss_start = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM
    __stack_top = ORIGIN(RAM) + LENGTH(RAM);
    __stack_bottom = __stack_top - PIL_STACK_SIZE;
    ASSERT(__bss_end <= __stack_bottom, "pil: .data and .bss overlap the stack")
}
