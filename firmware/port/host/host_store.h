/*
 * host_store.h - the host port's non-volatile store (port.h nv_write / nv_read) for cpgwalk-fw:
 * slot N is the file --nv-dir/cpg_params_<N>.bin (host_nv.h: atomic write, non-blocking checked
 * read), and a file read back is checked against the controller's CPG (cpg_check_params) before
 * the application sees it, so a refusal is one line that names the file and says why.
 */
#ifndef HOST_STORE_H
#define HOST_STORE_H

#include <stdint.h>

#include "host_port.h"

/* port.h nv_write / nv_read; user is the host_t. PORT_E_NOSTORE without --nv-dir. */
int host_store_write(void *user, unsigned slot, const uint8_t *data, uint32_t len);
int host_store_read(void *user, unsigned slot, uint8_t *data, uint32_t len);
/* Reads slot's file into data and checks it (the line on refusal starts with `who`): PORT_OK,
 * PORT_E_IO / PORT_E_SIZE (the file), or the CPG_E_BLOB* reason (below every PORT_E_* code, so
 * the application's log tells them apart). */
int host_store_load(const host_t *h, unsigned slot, uint8_t *data, uint32_t len, const char *who);

#endif /* HOST_STORE_H */
