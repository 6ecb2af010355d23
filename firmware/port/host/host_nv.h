/*
 * host_nv.h - the host port's non-volatile store for learned parameters: one file per slot,
 * DIR/cpg_params_<slot>.bin, written atomically (temporary file, fsync, rename) and read back
 * with checks that never block: the file is opened non-blocking and must be a regular file of
 * exactly the expected size (fstat on the open descriptor, so what is checked is what is read).
 * A FIFO, a directory or a device given as the file is refused at once, with its reason.
 *
 * Every function returns HOST_NV_OK or a HOST_NV_E_* code, and on failure writes a one-line
 * message naming the file and the reason into err (host_nv_strerror() has the reason alone).
 * Fuzzed by tests/fuzz/param_file (with cpg_import on what it reads).
 */
#ifndef HOST_NV_H
#define HOST_NV_H

#include <stddef.h>
#include <stdint.h>

#define HOST_NV_OK 0
#define HOST_NV_E_PATH (-1)        /* the path does not fit */
#define HOST_NV_E_OPEN (-2)        /* cannot open (missing, no permission, ...; errno in the message) */
#define HOST_NV_E_NOT_REGULAR (-3) /* a directory, FIFO, socket or device, not a regular file */
#define HOST_NV_E_SIZE (-4)        /* not exactly the expected number of bytes */
#define HOST_NV_E_READ (-5)        /* a read error, or the file shrank while being read */
#define HOST_NV_E_WRITE (-6)       /* cannot create, write, sync or rename the file */

/* DIR/cpg_params_<slot>.bin<suffix> into buf; HOST_NV_E_PATH if it does not fit. */
int host_nv_path(const char *dir, unsigned slot, const char *suffix, char *buf, size_t n);
/* Reads exactly len bytes of the regular file at path into data. */
int host_nv_read_file(const char *path, uint8_t *data, uint32_t len, char *err, size_t errlen);
/* Writes len bytes to path atomically (path.tmp, fsync, rename; the old file stays on failure). */
int host_nv_write_file(const char *path, const uint8_t *data, uint32_t len, char *err, size_t errlen);
/* HOST_NV_* codes in words. Never NULL. */
const char *host_nv_strerror(int rc);

#endif /* HOST_NV_H */
