/* port.h for Cortex-M (cm_port.h). */
#include "cm_port.h"

#include <stddef.h>

#include "cm_can.h"
#include "cm_timer.h"

static uint64_t now_us(void *user)
{
    (void)user;
    return cm_timer_now_us();
}

static int can_tx(void *user, const proto_frame_t *f)
{
    (void)user;
    return cm_can_tx(f) == 0 ? PORT_OK : PORT_E_IO;
}

void cm_port_make(port_t *p, cm_port_log_fn log)
{
    p->user = NULL;
    p->now_us = now_us;
    p->can_tx = can_tx;
    p->log = log;
    p->nv_write = NULL;
    p->nv_read = NULL;
}
