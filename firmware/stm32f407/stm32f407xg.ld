/* STM32F407xG (the ZGT6 and the VG) and the F405RG of the emulation: 1 MiB flash (the last two
 * 128 KiB sectors are the boot counter's log, never code), 128 KiB SRAM
 * (SRAM1 112 KiB + SRAM2 16 KiB, contiguous) and 64 KiB core-coupled memory (RM0090 2.3).  The
 * stack sits at the top of SRAM (QEMU's netduinoplus2 maps no CCM); .ccmram is available for
 * data the DMA never touches. */
ENTRY(Reset_Handler)

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 768K  /* sectors 0..9; 10 and 11: the boot log (bootlog.c) */
  SRAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
  CCM   (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}

_estack = ORIGIN(SRAM) + LENGTH(SRAM);
_min_stack = 8K;                 /* reserved for the stack: the link fails if it cannot fit */

SECTIONS
{
  .isr_vector : { KEEP(*(.isr_vector)) } > FLASH

  .text : {
    *(.text .text.*)
    *(.rodata .rodata.*)
    . = ALIGN(4);
  } > FLASH

  .ARM.exidx : { *(.ARM.exidx .ARM.exidx.* .gnu.linkonce.armexidx.*) } > FLASH

  _sidata = LOADADDR(.data);
  .data : {
    . = ALIGN(4);
    _sdata = .;
    *(.data .data.*)
    . = ALIGN(4);
    _edata = .;
  } > SRAM AT > FLASH

  .bss (NOLOAD) : {
    . = ALIGN(4);
    _sbss = .;
    *(.bss .bss.* COMMON)
    . = ALIGN(4);
    _ebss = .;
  } > SRAM

  .noinit (NOLOAD) : { *(.noinit .noinit.*) } > SRAM   /* kept across a reset: not zeroed */

  .stack_reserve (NOLOAD) : {
    . = ALIGN(8);
    . = . + _min_stack;
  } > SRAM

  .ccmram (NOLOAD) : { *(.ccmram .ccmram.*) } > CCM

  /DISCARD/ : { *(.ARM.attributes.discard) }
}
