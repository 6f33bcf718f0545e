/* QEMU's mps2-an386 (a Cortex-M4F): 4 MB of code SRAM at 0x0, 4 MB of data SRAM at
   0x20000000 (the map of ../cortex_m/link.ld). Change both for your part's flash and
   RAM. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM : ORIGIN = 0x20000000, LENGTH = 4M
}
