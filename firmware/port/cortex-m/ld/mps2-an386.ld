/*
 * Arm MPS2 FPGA board with the AN386 image (Cortex-M4 with FPv4-SP): code in ZBT SSRAM1,
 * 4 MiB at 0x00000000; data in ZBT SSRAM2/3, 4 MiB at 0x20000000 (Arm Application Note 386,
 * memory map; QEMU `-M mps2-an386` models the same). A production M4F part has far less; the
 * figures in `make bench` show what this firmware actually needs.
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
__stack_size = DEFINED(__stack_size) ? __stack_size : 4K;
INCLUDE cortex-m-sections.ld
