/*
 * Trace writer and text formatting shared by the golden runners, prefix golden_trace_ / golden_fmt_.
 * Words go out little-endian whatever the target, through golden_io_write() in blocks, and
 * every byte also feeds an FNV-1a 64 digest (printed at the end of the log).
 * No printf: newlib's would drag in malloc.
 */
#ifndef GOLDEN_TRACE_H
#define GOLDEN_TRACE_H

#include <stdint.h>

void golden_trace_start(void);
/* Appends a word; returns 0 or -1 (write failed). */
int golden_trace_u32(uint32_t v);
int golden_trace_flush(void);
uint64_t golden_trace_digest(void);

/* Formatting into caller buffers; each returns the position of the terminating NUL. */
char *golden_fmt_str(char *p, const char *s);
char *golden_fmt_u32(char *p, uint32_t v);
char *golden_fmt_i32(char *p, int32_t v);
char *golden_fmt_hex64(char *p, uint64_t v);
/* Logs "golden: <key> <value>". */
void golden_log_kv(const char *key, int32_t v);
/* Logs "golden: FAIL <what>" and returns status. */
int golden_fail(int status, const char *what);
/* Logs "golden: digest <hex>". */
void golden_log_digest(void);

#endif /* GOLDEN_TRACE_H */
