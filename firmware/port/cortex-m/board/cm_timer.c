/* SysTick time base (cm_timer.h). Registers: ARMv6-M / ARMv7-M Architecture Reference Manual,
 * "The system timer, SysTick" (SYST_CSR 0xE000E010, SYST_RVR 0xE000E014, SYST_CVR 0xE000E018). */
#include "cm_timer.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SCB_ICSR (*(volatile uint32_t *)0xE000ED04u) /* Interrupt Control and State Register */
#define SCB_ICSR_PENDSTSET (1u << 26)                 /* SysTick exception pending */
#define SYST_CSR_ENABLE 0x1u
#define SYST_CSR_TICKINT 0x2u
#define SYST_CSR_CLKSOURCE 0x4u

static volatile uint32_t ms_lo, ms_hi;   /* milliseconds since init, 64 bits in two words */
static volatile uint32_t ms_in_tick;
static volatile uint32_t tick_pending;
static volatile uint32_t overruns;
static uint32_t tick_ms = 1u;
static uint32_t reload;

int cm_timer_init(uint32_t core_hz, uint32_t tick_us)
{
    const uint32_t per_ms = core_hz / 1000u;
    if (per_ms < 2u || per_ms - 1u > 0x00FFFFFFu || tick_us < 1000u || tick_us % 1000u != 0u) {
        return -1;
    }
    SYST_CSR = 0u;
    reload = per_ms - 1u;
    tick_ms = tick_us / 1000u;
    ms_lo = ms_hi = 0u;
    ms_in_tick = 0u;
    tick_pending = 0u;
    overruns = 0u;
    SYST_RVR = reload;
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_ENABLE | SYST_CSR_TICKINT | SYST_CSR_CLKSOURCE;
    return 0;
}

void SysTick_Handler(void)
{
    const uint32_t lo = ms_lo + 1u;
    if (lo == 0u) {
        ms_hi = ms_hi + 1u;
    }
    ms_lo = lo;
    if (++ms_in_tick >= tick_ms) {
        ms_in_tick = 0u;
        if (tick_pending) {
            overruns = overruns + 1u;
        }
        tick_pending = 1u;
    }
}

uint64_t cm_timer_now_us(void)
{
    uint32_t hi, lo, cvr, pend;
    /* Re-read until no millisecond interrupt was taken between the reads. The counter can also
     * wrap before its interrupt is taken (interrupts masked, or not yet delivered): then SysTick
     * is pending, the millisecond has not been counted yet, and CVR is read again after the wrap. */
    do {
        hi = ms_hi;
        lo = ms_lo;
        cvr = SYST_CVR;
        pend = (SCB_ICSR & SCB_ICSR_PENDSTSET) != 0u;
        if (pend) {
            cvr = SYST_CVR;
        }
    } while (lo != ms_lo || hi != ms_hi);
    const uint64_t ms = (((uint64_t)hi << 32) | lo) + (pend ? 1u : 0u);
    /* the counter runs down from reload to 0 within the millisecond */
    const uint32_t sub_us = (uint32_t)(((uint64_t)(reload - cvr) * 1000u) / (reload + 1u));
    return ms * 1000u + sub_us;
}

int cm_timer_take_tick(void)
{
    int r = 0;
    __asm__ volatile("cpsid i" ::: "memory");
    if (tick_pending) {
        tick_pending = 0u;
        r = 1;
    }
    __asm__ volatile("cpsie i" ::: "memory");
    return r;
}

uint32_t cm_timer_overruns(void)
{
    return overruns;
}

void cm_timer_idle(void)
{
    /* Interrupts masked around the check: a deadline that comes after it still ends the WFI (a
     * pending interrupt wakes the core even with PRIMASK set), and is taken right after. */
    __asm__ volatile("cpsid i" ::: "memory");
    if (!tick_pending) {
        __asm__ volatile("wfi" ::: "memory");
    }
    __asm__ volatile("cpsie i" ::: "memory");
}
