/* QEMU mps2-an386 (ARM MPS2 FPGA image AN386: Cortex-M4 with FPU). Code in ZBT SSRAM1
 * (4 MB at 0, where the core fetches its vector table), data, heap and stack in the
 * 16 MB PSRAM at 0x21000000 (the logged closed-loop trace needs about 2 MB). */
MEMORY
{
    CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM  (rwx) : ORIGIN = 0x21000000, LENGTH = 16M
}
ENTRY(qa_reset_handler)
_stack_top = ORIGIN(RAM) + LENGTH(RAM);
SECTIONS
{
    .text : {
        KEEP(*(.vectors))
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
        __preinit_array_start = .; KEEP(*(.preinit_array)) __preinit_array_end = .;
        __init_array_start = .; KEEP(*(SORT(.init_array.*))) KEEP(*(.init_array)) __init_array_end = .;
        __fini_array_start = .; KEEP(*(.fini_array)) __fini_array_end = .;
    } > CODE
    .ARM.exidx : { *(.ARM.exidx*) } > CODE
    _data_load = LOADADDR(.data);
    .data : { . = ALIGN(4); _data_start = .; *(.data*) . = ALIGN(4); _data_end = .; } > RAM AT > CODE
    .bss (NOLOAD) : { . = ALIGN(4); _bss_start = .; __bss_start__ = .; *(.bss*) *(COMMON) . = ALIGN(8); _bss_end = .; __bss_end__ = .; } > RAM
    . = ALIGN(8);
    end = .; __end__ = .;   /* newlib's _sbrk grows the heap from here towards the stack */
}
