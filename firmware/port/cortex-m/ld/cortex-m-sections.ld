/*
 * Section layout shared by every Cortex-M target. The per-target script defines the MEMORY
 * regions FLASH and RAM and the symbol __stack_size, then INCLUDEs this file.
 * Vector table at the start of FLASH (address 0 on both QEMU boards), .data copied from FLASH,
 * .bss zeroed, the main stack at the top of RAM. There is deliberately no heap: nothing may
 * grow into the space between .bss and the stack, and nothing provides `end`/_sbrk, so a
 * malloc dragged in by accident fails to link.
 */
ENTRY(Reset_Handler)

SECTIONS
{
    .isr_vector ORIGIN(FLASH) :
    {
        KEEP(*(.isr_vector))
    } > FLASH

    .text :
    {
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    /* Unwind tables (none with -fno-unwind-tables, but libgcc may bring some). */
    .ARM.exidx :
    {
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    } > FLASH

    .data : ALIGN(4)
    {
        __data_start = .;
        *(.data .data.*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > FLASH
    __data_load = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(4)
    {
        __bss_start = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM

    /* The main stack fills the top __stack_size bytes of RAM. */
    .stack (ORIGIN(RAM) + LENGTH(RAM) - __stack_size) (NOLOAD) :
    {
        __stack_limit = .;
        . = . + __stack_size;
        __stack_top = .;
    } > RAM

    ASSERT(__bss_end <= __stack_limit, "cortex-m: .data + .bss + stack do not fit in RAM")
    ASSERT((__stack_top & 7) == 0, "cortex-m: the stack top must be 8-byte aligned (AAPCS)")

    /DISCARD/ :
    {
        *(.init) *(.fini) *(.init_array*) *(.fini_array*) *(.preinit_array*)
    }
}
