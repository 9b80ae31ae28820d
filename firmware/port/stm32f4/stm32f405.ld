/* STM32F405xG memory map (RM0090 section 2.3): 1 MB flash, 112+16 KB SRAM (contiguous, 128 KB),
 * 64 KB CCM data RAM (CPU only, no DMA). Everything lives in SRAM: QEMU 7.2's netduinoplus2 does
 * not map the CCM (a stack there faults at the first push), and the image must run there too.
 * Sections with the attribute section(".ccmram") would go to CCM (none do today). */
ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
    CCM   (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}

_stack_size = DEFINED(_stack_size) ? _stack_size : 2K;

SECTIONS
{
    .isr_vector : ALIGN(512)
    {
        _svectors = .;
        KEEP(*(.isr_vector))
    } > FLASH

    .text :
    {
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx :
    {
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    } > FLASH

    _sidata = LOADADDR(.data);
    .data : ALIGN(4)
    {
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH

    .bss (NOLOAD) : ALIGN(4)
    {
        _sbss = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM

    /* Not cleared at reset: the fault record must survive it. */
    .noinit (NOLOAD) : ALIGN(4)
    {
        *(.noinit .noinit.*)
        . = ALIGN(4);
    } > RAM

    /* Reserved, so the size report counts it and the link fails if it does not fit. */
    .stack (NOLOAD) : ALIGN(8)
    {
        . = . + _stack_size;
        . = ALIGN(8);
        _estack = .;
    } > RAM

    .ccmram (NOLOAD) : ALIGN(4)
    {
        *(.ccmram .ccmram.*)
    } > CCM

}
