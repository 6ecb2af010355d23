/* Run-time helpers common to every Cortex-M image (cm_runtime.h). */
#include "cm_runtime.h"

#include <stdint.h>

uint32_t cm_stack_high_water(void)
{
    const uint32_t *p = __stack_limit;
    while (p < __stack_top && *p == CM_STACK_PAINT_WORD) {
        p++;
    }
    return (uint32_t)((uintptr_t)__stack_top - (uintptr_t)p);
}
