/* busfast.c - the simulator side's per-frame hot path (see busfast.h). */
#define _GNU_SOURCE
#include "busfast.h"

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>


/* ------------------------------------------------------------------ the log */
int bf_frame_bits(int n)
{
    /* ISO 11898-1 classic standard data frame, worst-case stuffing (sim/bus/buslog.py) */
    return 47 + 8 * n + (34 + 8 * n - 1) / 4;
}

int bf_log_open(bf_log_t *l, const char *path)
{
    FILE *fp;
    l->fp = NULL;
    l->write_error = 0;
    if (path == NULL)
        return 0;
    fp = fopen(path, "w");
    if (fp == NULL)
        return -1;
    setvbuf(fp, NULL, _IOFBF, 1 << 20);
    l->fp = fp;
    return 0;
}

void bf_log_cycle(bf_log_t *l, double t)
{
    t += l->offset;
    if (t > l->cycle_t + 1e-12) {
        if (l->frames && l->wire_t > t + 1e-12)
            l->overrun_cycles++; /* the last cycle's frames did not fit in it */
        l->cycle_t = t;
    }
    if (t > l->wire_t)
        l->wire_t = t;
}

static void account(bf_log_t *l, int n)
{
    int bits = bf_frame_bits(n > 8 ? 8 : n);
    l->busy_bits += bits;
    l->wire_t += (double)bits / l->bitrate;
    l->frames++;
}

static void put_line(bf_log_t *l, const char *s, size_t n)
{
    if (l->fp != NULL && fwrite(s, 1, n, (FILE *)l->fp) != n && !l->write_error)
        l->write_error = errno ? errno : EIO;
}

void bf_log_frame(bf_log_t *l, const bf_frame_t *f, int rx)
{
    static const char hex[] = "0123456789ABCDEF";
    char line[512];         /* a stamp of up to ~400 digits, a 63-byte channel, 8 data bytes */
    int n, i, len;
    account(l, f->len);
    if (l->fp == NULL)
        return;
    /* python-can 4.6 CanutilsLogWriter.on_message_received: "(%f) chan ID#DATA R|T"; the
     * stamp never goes back in time here (the wire only moves forward), so its "earlier than
     * the first message" rule never applies */
    n = snprintf(line, sizeof line, "(%f) %s ", l->wire_t, l->channel);
    if (n < 0 || n > 470)
        n = 0;
    if (f->flags & BF_ERR)
        n += snprintf(line + n, sizeof line - (size_t)n, "%08X#", 0x20000000u | 0x80u);
    else if (f->flags & BF_EXT)
        n += snprintf(line + n, sizeof line - (size_t)n, "%08X#", (unsigned)f->id);
    else
        n += snprintf(line + n, sizeof line - (size_t)n, "%03X#", (unsigned)f->id);
    if (f->flags & BF_RTR) {
        line[n++] = 'R';
    } else {
        len = f->len > 8 ? 8 : f->len;
        for (i = 0; i < len; i++) {
            line[n++] = hex[f->data[i] >> 4];
            line[n++] = hex[f->data[i] & 15];
        }
    }
    if (!(f->flags & BF_ERR)) {
        line[n++] = ' ';
        line[n++] = rx ? 'R' : 'T';
    }
    line[n++] = '\n';
    put_line(l, line, (size_t)n);
}

void bf_log_line(bf_log_t *l, int len, const char *line)
{
    account(l, len);
    put_line(l, line, strlen(line));
}

int bf_log_close(bf_log_t *l)
{
    int rc = 0;
    if (l->fp != NULL) {
        if (fclose((FILE *)l->fp) != 0)
            rc = -1;
        l->fp = NULL;
    }
    if (rc == 0 && l->write_error) {
        errno = l->write_error;
        rc = -1;
    }
    return rc;
}

/* ------------------------------------------------------------------ python-can's frame map */
/* msgpack-python's packb of pack_message's dict (can/interfaces/udp_multicast/utils.py): a fixmap
 * of 11 entries in that order; ints as the smallest msgpack int, floats as float64, bytes as bin */
static const char *const KEYS[11] = {"timestamp", "arbitration_id", "is_extended_id", "is_remote_frame",
                                     "is_error_frame", "channel", "dlc", "data", "is_fd",
                                     "bitrate_switch", "error_state_indicator"};

static uint8_t *key(uint8_t *p, int k)
{
    size_t n = strlen(KEYS[k]);
    *p++ = (uint8_t)(0xA0u | n);
    memcpy(p, KEYS[k], n);
    return p + n;
}

static uint8_t *uint_(uint8_t *p, uint32_t v)
{
    if (v < 128u) {
        *p++ = (uint8_t)v;
    } else if (v < 256u) {
        *p++ = 0xCCu;
        *p++ = (uint8_t)v;
    } else if (v < 65536u) {
        *p++ = 0xCDu;
        *p++ = (uint8_t)(v >> 8);
        *p++ = (uint8_t)v;
    } else {
        *p++ = 0xCEu;
        *p++ = (uint8_t)(v >> 24);
        *p++ = (uint8_t)(v >> 16);
        *p++ = (uint8_t)(v >> 8);
        *p++ = (uint8_t)v;
    }
    return p;
}

int bf_pack(const bf_frame_t *f, double ts, uint8_t *out)
{
    uint8_t *p = out;
    uint64_t bits;
    int i, len = f->len > 8 ? 8 : f->len;
    memcpy(&bits, &ts, sizeof bits);
    *p++ = 0x8Bu;
    p = key(p, 0);
    *p++ = 0xCBu;
    for (i = 7; i >= 0; i--)
        *p++ = (uint8_t)(bits >> (8 * i));
    p = key(p, 1);
    p = uint_(p, f->id);
    p = key(p, 2);
    *p++ = (f->flags & BF_EXT) ? 0xC3u : 0xC2u;
    p = key(p, 3);
    *p++ = (f->flags & BF_RTR) ? 0xC3u : 0xC2u;
    p = key(p, 4);
    *p++ = (f->flags & BF_ERR) ? 0xC3u : 0xC2u;
    p = key(p, 5);
    *p++ = 0xC0u; /* channel None */
    p = key(p, 6);
    p = uint_(p, f->dlc);
    p = key(p, 7);
    *p++ = 0xC4u;
    *p++ = (uint8_t)len;
    memcpy(p, f->data, (size_t)len);
    p += len;
    for (i = 8; i < 11; i++) {
        p = key(p, i);
        *p++ = 0xC2u;
    }
    return (int)(p - out);
}

static int want_key(const uint8_t *in, int len, int *at, int k)
{
    size_t n = strlen(KEYS[k]);
    if (*at + 1 + (int)n > len || in[*at] != (uint8_t)(0xA0u | n) || memcmp(in + *at + 1, KEYS[k], n) != 0)
        return 0;
    *at += 1 + (int)n;
    return 1;
}

static int want_bool(const uint8_t *in, int len, int *at, int *v)
{
    if (*at >= len || (in[*at] != 0xC2u && in[*at] != 0xC3u))
        return 0;
    *v = in[*at] == 0xC3u;
    (*at)++;
    return 1;
}

static int want_uint(const uint8_t *in, int len, int *at, uint32_t *v)
{
    uint8_t t;
    if (*at >= len)
        return 0;
    t = in[(*at)++];
    if (t < 0x80u) {
        *v = t;
        return 1;
    }
    if (t == 0xCCu && *at + 1 <= len) {
        *v = in[*at];
        *at += 1;
        return 1;
    }
    if (t == 0xCDu && *at + 2 <= len) {
        *v = (uint32_t)in[*at] << 8 | in[*at + 1];
        *at += 2;
        return 1;
    }
    if (t == 0xCEu && *at + 4 <= len) {
        *v = (uint32_t)in[*at] << 24 | (uint32_t)in[*at + 1] << 16 | (uint32_t)in[*at + 2] << 8 | in[*at + 3];
        *at += 4;
        return 1;
    }
    return 0;
}

int bf_unpack(const uint8_t *in, int len, bf_frame_t *f)
{
    /* only the map both ends write (python-can, the firmware's udp_wire.c), and only what
     * python-can's Message(check=True) accepts as a classic data frame; anything else goes to
     * python-can's own unpack_message, so a datagram means here exactly what it meant there */
    int at = 1, ext, rtr, err, fd, brs, esi;
    uint32_t id, dlc;
    if (len < 1 || in[0] != 0x8Bu)
        return 0;
    if (!want_key(in, len, &at, 0) || at + 9 > len || in[at] != 0xCBu)
        return 0;
    {   /* the timestamp: python-can replaces it with the time of reception before its checks */
        at += 9;
    }
    if (!want_key(in, len, &at, 1) || !want_uint(in, len, &at, &id))
        return 0;
    if (!want_key(in, len, &at, 2) || !want_bool(in, len, &at, &ext))
        return 0;
    if (!want_key(in, len, &at, 3) || !want_bool(in, len, &at, &rtr))
        return 0;
    if (!want_key(in, len, &at, 4) || !want_bool(in, len, &at, &err))
        return 0;
    if (!want_key(in, len, &at, 5) || at >= len || in[at] != 0xC0u)
        return 0;
    at++;
    if (!want_key(in, len, &at, 6) || !want_uint(in, len, &at, &dlc))
        return 0;
    if (!want_key(in, len, &at, 7) || at + 2 > len || in[at] != 0xC4u)
        return 0;
    {
        int n = in[at + 1];
        at += 2;
        if (n > 8 || at + n > len || (uint32_t)n != dlc)
            return 0;
        memcpy(f->data, in + at, (size_t)n);
        if (n < 8)
            memset(f->data + n, 0, (size_t)(8 - n));
        f->len = (uint8_t)n;
        at += n;
    }
    if (!want_key(in, len, &at, 8) || !want_bool(in, len, &at, &fd))
        return 0;
    if (!want_key(in, len, &at, 9) || !want_bool(in, len, &at, &brs))
        return 0;
    if (!want_key(in, len, &at, 10) || !want_bool(in, len, &at, &esi))
        return 0;
    if (at != len || rtr || err || fd || brs || esi)
        return 0;
    if (ext ? id >= 0x20000000u : id >= 0x800u)
        return 0;
    f->id = id;
    f->dlc = (uint8_t)dlc;
    f->flags = (uint8_t)(ext ? BF_EXT : 0u);
    return 1;
}

/* ------------------------------------------------------------------ UDP */
int bf_udp_wait(bf_udp_t *u, double timeout_s)
{
    struct pollfd p;
    int ms, r;
    if (u->q_at < u->q_n)
        return 1;
    if (!(timeout_s > 0.0))
        ms = 0;
    else if (timeout_s > 3600.0)
        ms = 3600000;
    else
        ms = (int)ceil(timeout_s * 1000.0);
    p.fd = u->rx_fd;
    p.events = POLLIN;
    p.revents = 0;
    u->polls++;
    r = poll(&p, 1, ms);
    if (r < 0) {
        u->err = errno;
        return -1;
    }
    return r > 0;
}

static int refill(bf_udp_t *u)
{
    struct mmsghdr mm[BF_RXQ];
    struct iovec iov[BF_RXQ];
    struct sockaddr_in src[BF_RXQ];
    int i, r, k = 0;
    memset(mm, 0, sizeof mm);
    for (i = 0; i < BF_RXQ; i++) {
        iov[i].iov_base = u->q_buf[i];
        iov[i].iov_len = BF_DGRAM + 1;
        mm[i].msg_hdr.msg_iov = &iov[i];
        mm[i].msg_hdr.msg_iovlen = 1;
        mm[i].msg_hdr.msg_name = &src[i];
        mm[i].msg_hdr.msg_namelen = sizeof src[i];
    }
    u->rx_calls++;
    r = recvmmsg(u->rx_fd, mm, BF_RXQ, MSG_DONTWAIT, NULL);
    if (r < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)
            return 0;
        u->err = errno;
        return -1;
    }
    for (i = 0; i < r; i++) {
        if (src[i].sin_port == u->own_port && src[i].sin_addr.s_addr == u->own_addr) {
            u->own_dropped++; /* our own datagram, looped back by IP_MULTICAST_LOOP */
            continue;
        }
        if (k != i)
            memcpy(u->q_buf[k], u->q_buf[i], mm[i].msg_len);
        u->q_len[k++] = (int)mm[i].msg_len;
    }
    u->q_n = k;
    u->q_at = 0;
    return r;
}

int bf_udp_next(bf_udp_t *u, bf_frame_t *f, const uint8_t **raw, int *raw_len)
{
    for (;;) {
        if (u->q_at >= u->q_n) {
            int r = refill(u);
            if (r < 0)
                return -1;
            if (r == 0)
                return 0;
            continue; /* maybe only our own */
        }
        {
            int i = u->q_at++;
            if (u->q_len[i] <= BF_DGRAM && bf_unpack(u->q_buf[i], u->q_len[i], f))
                return 1;
            *raw = u->q_buf[i];
            *raw_len = u->q_len[i] > BF_DGRAM ? BF_DGRAM : u->q_len[i];   /* python-can reads 4096 */
            return 2;
        }
    }
}

int bf_udp_send(bf_udp_t *u, const bf_frame_t *f, int n, double ts, int *sent)
{
    uint8_t (*buf)[BF_MAPMAX] = u->tx_buf;
    struct mmsghdr *mm = u->tx_mm;
    struct iovec *iov = u->tx_iov;
    struct sockaddr_in dst;
    int i, done = 0;
    *sent = 0;
    if (n > BF_TXQ)
        n = BF_TXQ;
    memset(&dst, 0, sizeof dst);
    dst.sin_family = AF_INET;
    dst.sin_addr.s_addr = u->dst_addr;
    dst.sin_port = u->dst_port;
    memset(mm, 0, sizeof(struct mmsghdr) * (size_t)n);
    for (i = 0; i < n; i++) {
        iov[i].iov_base = buf[i];
        iov[i].iov_len = (size_t)bf_pack(&f[i], ts, buf[i]);
        mm[i].msg_hdr.msg_iov = &iov[i];
        mm[i].msg_hdr.msg_iovlen = 1;
        mm[i].msg_hdr.msg_name = &dst;
        mm[i].msg_hdr.msg_namelen = sizeof dst;
    }
    while (done < n) {
        int r;
        u->tx_calls++;
        r = sendmmsg(u->tx_fd, mm + done, (unsigned)(n - done), 0);
        if (r < 0) {
            if (errno == EINTR)
                continue;
            u->err = errno;
            *sent = done;
            return -1;
        }
        for (i = done; i < done + r; i++) {
            if (mm[i].msg_len != iov[i].iov_len) {
                u->err = EMSGSIZE; /* a short datagram */
                *sent = i;
                return -1;
            }
        }
        done += r;
    }
    *sent = done;
    return 0;
}

/* ------------------------------------------------------------------ a tick's frames, batched */
int bf_tx_add(bf_udp_t *u, uint32_t id, int flags, int dlc, const uint8_t *data, int len)
{
    bf_frame_t *f;
    if (u->tx_n >= BF_TXQ || len < 0 || len > 8 || dlc < 0 || dlc > 15)
        return -1;
    f = &u->txq[u->tx_n++];
    f->id = id;
    f->flags = (uint8_t)flags;
    f->dlc = (uint8_t)dlc;
    f->len = (uint8_t)len;
    memset(f->data, 0, 8);
    if (len > 0)
        memcpy(f->data, data, (size_t)len);
    return 0;
}

int bf_tx_flush(bf_udp_t *u, bf_log_t *log, double ts)
{
    int i, sent = 0, rc = 0;
    if (u->tx_n > 0)
        rc = bf_udp_send(u, u->txq, u->tx_n, ts, &sent);
    for (i = 0; i < sent; i++)
        if (log != NULL)
            bf_log_frame(log, &u->txq[i], 0);
    u->tx_sent = sent;
    if (rc == 0) {
        u->tx_n = 0;
    } else {
        /* the first frame that did not go out, for Python's error line; the rest are dropped */
        if (sent > 0)
            u->txq[0] = u->txq[sent];
        u->tx_n = 0;
    }
    return rc;
}
