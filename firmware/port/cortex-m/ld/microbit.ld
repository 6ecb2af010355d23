/*
 * BBC micro:bit v1 = Nordic nRF51822-QFAA (Cortex-M0): 256 KiB flash at 0x00000000,
 * 16 KiB RAM at 0x20000000 (nRF51822 product specification v3.x, memory map). QEMU's
 * `-M microbit` models the same sizes.
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 256K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 16K
}
__stack_size = DEFINED(__stack_size) ? __stack_size : 2K;
INCLUDE cortex-m-sections.ld
