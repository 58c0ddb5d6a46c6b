/*
 * birthsim microcontroller link: the memory map of Arm's MPS2 boards (AN500: Cortex-M7, AN386:
 * Cortex-M4, as QEMU's mps2-an500 / mps2-an386 model them): code and constants in ZBT SSRAM1 at
 * 0x00000000 (4 MB, standing in for flash), data, bss and the stack in ZBT SSRAM2&3 at
 * 0x20000000 (4 MB).  Sizes a real part needs are what arm-none-eabi-size reports (make mcu).
 */
ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

/* the stack the firmware reserves (bytes); the replay measures what it uses */
_stack_size = DEFINED(_stack_size) ? _stack_size : 0x4000;

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
    .text : {
        *(.text*)
        *(.rodata*)
        . = ALIGN(8);
    } > FLASH
    .ARM.exidx : { *(.ARM.exidx*) } > FLASH
    _sidata = LOADADDR(.data);
    .data : {
        . = ALIGN(8);
        _sdata = .;
        *(.data*)
        . = ALIGN(8);
        _edata = .;
    } > RAM AT > FLASH
    .bss (NOLOAD) : {
        . = ALIGN(8);
        _sbss = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(8);
        _ebss = .;
    } > RAM
    .stack (NOLOAD) : {
        . = ALIGN(8);
        _sstack = .;
        . = . + _stack_size;
        . = ALIGN(8);
        _estack = .;
    } > RAM
}
