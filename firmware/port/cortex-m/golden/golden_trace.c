/* Trace writer and formatting for the golden runners (golden_trace.h). */
#include "golden_trace.h"

#include <stddef.h>

#include "golden_io.h"

#define BUF_BYTES 1024u
static uint8_t buf[BUF_BYTES];
static size_t buf_len;
static uint64_t digest;

/* FNV-1a, 64 bit (offset basis and prime of the published FNV definition). */
#define FNV64_OFFSET 0xcbf29ce484222325ull
#define FNV64_PRIME 0x100000001b3ull

void golden_trace_start(void)
{
    buf_len = 0u;
    digest = FNV64_OFFSET;
}

int golden_trace_flush(void)
{
    int rc = golden_io_write(buf, buf_len);
    buf_len = 0u;
    return rc;
}

int golden_trace_u32(uint32_t v)
{
    if (buf_len + 4u > BUF_BYTES && golden_trace_flush() != 0) {
        return -1;
    }
    for (unsigned i = 0; i < 4u; i++) {
        const uint8_t b = (uint8_t)(v >> (8u * i));
        buf[buf_len++] = b;
        digest = (digest ^ b) * FNV64_PRIME;
    }
    return 0;
}

uint64_t golden_trace_digest(void)
{
    return digest;
}

char *golden_fmt_str(char *p, const char *s)
{
    while (*s != '\0') {
        *p++ = *s++;
    }
    *p = '\0';
    return p;
}

char *golden_fmt_u32(char *p, uint32_t v)
{
    char tmp[10];
    unsigned n = 0;
    do {
        tmp[n++] = (char)('0' + (char)(v % 10u));
        v /= 10u;
    } while (v != 0u);
    while (n > 0u) {
        *p++ = tmp[--n];
    }
    *p = '\0';
    return p;
}

char *golden_fmt_i32(char *p, int32_t v)
{
    if (v < 0) {
        *p++ = '-';
        return golden_fmt_u32(p, 0u - (uint32_t)v);
    }
    return golden_fmt_u32(p, (uint32_t)v);
}

char *golden_fmt_hex64(char *p, uint64_t v)
{
    static const char hex[] = "0123456789abcdef";
    for (int i = 15; i >= 0; i--) {
        *p++ = hex[(v >> (4 * i)) & 0xFu];
    }
    *p = '\0';
    return p;
}

void golden_log_kv(const char *key, int32_t v)
{
    char line[96];
    char *p = golden_fmt_str(line, "golden: ");
    p = golden_fmt_str(p, key);
    p = golden_fmt_str(p, " ");
    p = golden_fmt_i32(p, v);
    (void)golden_fmt_str(p, "\n");
    golden_io_log(line);
}

int golden_fail(int status, const char *what)
{
    char line[96];
    char *p = golden_fmt_str(line, "golden: FAIL ");
    p = golden_fmt_str(p, what);
    (void)golden_fmt_str(p, "\n");
    golden_io_log(line);
    return status;
}

void golden_log_digest(void)
{
    char line[48];
    char *p = golden_fmt_str(line, "golden: digest ");
    p = golden_fmt_hex64(p, digest);
    (void)golden_fmt_str(p, "\n");
    golden_io_log(line);
}
