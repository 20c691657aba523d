/* Arm MPS2 AN386 (Cortex-M4) as emulated by QEMU: 4 MiB SSRAM1 at 0x0 holds the code,
   4 MiB SSRAM2/3 at 0x20000000 the data. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
