/* CAN rings between the application and a CAN peripheral's interrupts (cm_can.h). */
#include "cm_can.h"

/* Each index is written by one side only (head by the producer, tail by the consumer), so the
 * rings need no lock; the barrier orders the slot's write before the index that publishes it. */
#if defined(__arm__)
#define CM_BARRIER() __asm__ volatile("dmb" ::: "memory")
#else
#define CM_BARRIER() __asm__ volatile("" ::: "memory") /* host build of the golden runner: one thread */
#endif

typedef struct {
    proto_frame_t slot[CM_CAN_RX_SLOTS];
    volatile uint32_t head, tail;
} rx_ring_t;

typedef struct {
    proto_frame_t slot[CM_CAN_TX_SLOTS];
    volatile uint32_t head, tail;
} tx_ring_t;

static rx_ring_t rx;
static tx_ring_t tx;
static volatile cm_can_stats_t stats;

__attribute__((weak)) void cm_can_hw_init(uint32_t bitrate)
{
    (void)bitrate;
}

__attribute__((weak)) void cm_can_hw_kick(void)
{
}

void cm_can_init(uint32_t bitrate)
{
    rx.head = rx.tail = 0u;
    tx.head = tx.tail = 0u;
    stats.rx_frames = stats.rx_overflow = stats.tx_frames = stats.tx_overflow = 0u;
    cm_can_hw_init(bitrate);
}

int cm_can_isr_rx_push(const proto_frame_t *f)
{
    const uint32_t h = rx.head;
    if (h - rx.tail >= CM_CAN_RX_SLOTS) {
        stats.rx_overflow++;
        return -1;
    }
    rx.slot[h % CM_CAN_RX_SLOTS] = *f;
    CM_BARRIER();
    rx.head = h + 1u;
    stats.rx_frames++;
    return 0;
}

int cm_can_rx(proto_frame_t *f)
{
    const uint32_t t = rx.tail;
    if (t == rx.head) {
        return 0;
    }
    CM_BARRIER();
    *f = rx.slot[t % CM_CAN_RX_SLOTS];
    CM_BARRIER();
    rx.tail = t + 1u;
    return 1;
}

int cm_can_tx(const proto_frame_t *f)
{
    const uint32_t h = tx.head;
    if (h - tx.tail >= CM_CAN_TX_SLOTS) {
        stats.tx_overflow++;
        return -1;
    }
    tx.slot[h % CM_CAN_TX_SLOTS] = *f;
    CM_BARRIER();
    tx.head = h + 1u;
    stats.tx_frames++;
    cm_can_hw_kick();
    return 0;
}

int cm_can_isr_tx_pop(proto_frame_t *f)
{
    const uint32_t t = tx.tail;
    if (t == tx.head) {
        return 0;
    }
    CM_BARRIER();
    *f = tx.slot[t % CM_CAN_TX_SLOTS];
    CM_BARRIER();
    tx.tail = t + 1u;
    return 1;
}

void cm_can_get_stats(cm_can_stats_t *s)
{
    s->rx_frames = stats.rx_frames;
    s->rx_overflow = stats.rx_overflow;
    s->tx_frames = stats.tx_frames;
    s->tx_overflow = stats.tx_overflow;
}
