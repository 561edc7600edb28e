/* MK20DX256VLH7 (Teensy 3.2): 256 KiB flash at 0, 64 KiB RAM as SRAM_L 0x1FFF8000..0x1FFFFFFF
 * and SRAM_U 0x20000000..0x20007FFF. Accesses must not straddle 0x20000000, so statics live in
 * SRAM_L and the stack grows down from the top of SRAM_U (it would need 32 KiB to cross). */
MEMORY
{
  FLASH  : ORIGIN = 0x00000000, LENGTH = 256K
  RAM    : ORIGIN = 0x1FFF8000, LENGTH = 32K
  SRAM_U : ORIGIN = 0x20000000, LENGTH = 32K
}

_stack_start = ORIGIN(SRAM_U) + LENGTH(SRAM_U);
/* The lowest address the stack may reach (src/stack.rs reports its capacity from it; xtask's
 * STACK_LIMIT_BYTES checks the image's stack bound against the same 32 KiB). */
_stack_floor = ORIGIN(SRAM_U);

/* Kinetis Flash Configuration Field, 0x400..0x40F (reference manual "Flash configuration
 * field"): backdoor key, FPROT, FSEC, FOPT, FEPROT, FDPROT. The bytes are the static
 * FLASH_CONFIG in startup.rs; code starts right after the field. */
_stext = 0x410;

SECTIONS
{
  .flash_config 0x400 :
  {
    KEEP(*(.flash_config));
  } > FLASH
}
INSERT AFTER .vector_table;

ASSERT(ADDR(.flash_config) == 0x400 && SIZEOF(.flash_config) == 16,
  "the flash configuration field must be exactly 0x400..0x40F");
