/* QEMU mps2-an386 (ARM AN386, Cortex-M4): code in ZBT SSRAM1 at 0 (4 MiB), data in SSRAM2/3 at
 * 0x20000000. Only 64 KiB of RAM is given to the harness, as on the Teensy, so a stack or static
 * that would not fit there does not fit here either. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 64K
}
