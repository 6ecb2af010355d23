/* Measurement markers (cm_marker.h). noipa keeps them out of inlining, cloning and identical-
 * code folding (two folded markers would share one address); the different asm bodies are a
 * second guard against folding. */
#include "cm_marker.h"

__attribute__((noipa, used)) void cm_mark_begin(void)
{
    __asm__ volatile("nop" ::: "memory");
}

__attribute__((noipa, used)) void cm_mark_end(void)
{
    __asm__ volatile("nop\n nop" ::: "memory");
}
