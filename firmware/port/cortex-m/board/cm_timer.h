/*
 * Time base of the Cortex-M port, prefix cm_timer_: the SysTick timer (present on every
 * Cortex-M0/M3/M4/M7) interrupting every millisecond. It gives port.h's now_us and the
 * controller's tick deadline (the controller produces SYNC in real-time mode).
 * A board port calls cm_timer_init() with its real core clock; a part with a free-running 32-bit
 * timer could take now_us from that instead (finer and cheaper), the interface stays the same.
 */
#ifndef CM_TIMER_H
#define CM_TIMER_H

#include <stdint.h>

/* core_hz: SysTick's clock (the processor clock, CLKSOURCE = 1); tick_us: controller tick, a
 * multiple of 1000. Returns 0, or -1 when core_hz/1000 does not fit SysTick's 24-bit reload. */
int cm_timer_init(uint32_t core_hz, uint32_t tick_us);
/* Microseconds since cm_timer_init (monotonic; wraps after 584 000 years). */
uint64_t cm_timer_now_us(void);
/* 1 (and consumes it) when a tick deadline has passed since the last call, else 0. */
int cm_timer_take_tick(void);
/* Deadlines that passed while one was still pending (the loop was late): counted, not queued. */
uint32_t cm_timer_overruns(void);
/* Sleeps until the next interrupt (WFI) unless a deadline is already pending; frames received
 * meanwhile wake it too (their interrupt). */
void cm_timer_idle(void);

#endif /* CM_TIMER_H */
