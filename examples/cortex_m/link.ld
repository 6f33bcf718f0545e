/*
 * Linker script for a Cortex-M4F on QEMU's mps2-an386 (ARM's MPS2 board with the AN386
 * image). QEMU maps (`info mtree` in its monitor):
 *   0x00000000  4 MB  ZBT SSRAM1   code: vectors, .text, .rodata, .data's load image
 *   0x20000000  4 MB  ZBT SSRAM2/3 data: .data, .bss, the stack at the top
 * The vector table sits at 0x0, where the core fetches the initial SP and the reset
 * vector (VTOR = 0). For a real part change the two regions to its flash and RAM.
 */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 4M
}

ENTRY(Reset_Handler)

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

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
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM

    __stack_top = ORIGIN(RAM) + LENGTH(RAM);
    /* At least 64 KB between .bss and the top of RAM for the stack. */
    ASSERT(__bss_end + 0x10000 <= __stack_top, "no room left for the stack")
}
