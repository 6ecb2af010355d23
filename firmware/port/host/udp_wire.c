/* udp_wire.c - msgpack encode/decode of python-can's udp_multicast frame map (see udp_wire.h). */
#include "udp_wire.h"

#include <string.h>

/* ---- encoder ---- */
typedef struct {
    uint8_t *p;
    size_t n, cap;
    int ok;
} wbuf_t;

static void put(wbuf_t *w, const void *src, size_t len)
{
    if (!w->ok || w->cap - w->n < len) {
        w->ok = 0;
        return;
    }
    memcpy(w->p + w->n, src, len);
    w->n += len;
}

static void put1(wbuf_t *w, uint8_t b) { put(w, &b, 1u); }

static void put_key(wbuf_t *w, const char *k)
{
    size_t len = strlen(k); /* every key is < 32 bytes: fixstr */
    put1(w, (uint8_t)(0xA0u | len));
    put(w, k, len);
}

static void put_bool(wbuf_t *w, int v) { put1(w, v ? 0xC3u : 0xC2u); }

static void put_uint(wbuf_t *w, uint32_t v)
{
    uint8_t b[5];
    if (v < 128u) {
        put1(w, (uint8_t)v);
    } else if (v <= 0xFFFFu) {
        b[0] = 0xCDu;
        b[1] = (uint8_t)(v >> 8);
        b[2] = (uint8_t)v;
        put(w, b, 3u);
    } else {
        b[0] = 0xCEu;
        b[1] = (uint8_t)(v >> 24);
        b[2] = (uint8_t)(v >> 16);
        b[3] = (uint8_t)(v >> 8);
        b[4] = (uint8_t)v;
        put(w, b, 5u);
    }
}

int udpw_encode(const proto_frame_t *f, uint64_t ts_bits, uint8_t *out, size_t cap)
{
    wbuf_t w;
    uint8_t b[9];
    unsigned i, len;
    if (f == NULL || out == NULL)
        return UDPW_E_FORMAT;
    len = f->len > 8u ? 8u : f->len;
    w.p = out;
    w.n = 0u;
    w.cap = cap;
    w.ok = 1;
    put1(&w, 0x8Bu); /* fixmap, 11 entries, in python-can's order */
    put_key(&w, "timestamp");
    b[0] = 0xCBu;
    for (i = 0u; i < 8u; i++)
        b[1u + i] = (uint8_t)(ts_bits >> (56u - 8u * i));
    put(&w, b, 9u);
    put_key(&w, "arbitration_id");
    put_uint(&w, f->id);
    put_key(&w, "is_extended_id");
    put_bool(&w, (f->flags & PROTO_FRAME_EXT) != 0u);
    put_key(&w, "is_remote_frame");
    put_bool(&w, (f->flags & PROTO_FRAME_RTR) != 0u);
    put_key(&w, "is_error_frame");
    put_bool(&w, (f->flags & PROTO_FRAME_ERR) != 0u);
    put_key(&w, "channel");
    put1(&w, 0xC0u);
    put_key(&w, "dlc");
    put_uint(&w, len);
    put_key(&w, "data");
    put1(&w, 0xC4u);
    put1(&w, (uint8_t)len);
    put(&w, f->data, len);
    put_key(&w, "is_fd");
    put_bool(&w, 0);
    put_key(&w, "bitrate_switch");
    put_bool(&w, 0);
    put_key(&w, "error_state_indicator");
    put_bool(&w, 0);
    return w.ok ? (int)w.n : UDPW_E_SPACE;
}

/* ---- decoder ---- */
typedef struct {
    const uint8_t *p;
    size_t n, at;
} rbuf_t;

enum { V_NIL, V_BOOL, V_INT, V_FLOAT, V_STR, V_BIN };

typedef struct {
    int type;
    int64_t i;            /* V_BOOL, V_INT (uint64 above INT64_MAX is refused) */
    const uint8_t *bytes; /* V_STR, V_BIN */
    size_t len;
} value_t;

static int need(const rbuf_t *r, size_t k) { return r->n - r->at >= k; }

static uint64_t be(const uint8_t *p, unsigned k)
{
    uint64_t v = 0u;
    unsigned i;
    for (i = 0u; i < k; i++)
        v = (v << 8) | p[i];
    return v;
}

static int read_value(rbuf_t *r, value_t *v)
{
    uint8_t t;
    size_t k = 0u;
    if (!need(r, 1u))
        return UDPW_E_TRUNC;
    t = r->p[r->at++];
    v->bytes = NULL;
    v->len = 0u;
    v->i = 0;
    if (t <= 0x7Fu) {
        v->type = V_INT;
        v->i = t;
        return UDPW_OK;
    }
    if (t >= 0xE0u) {
        v->type = V_INT;
        v->i = (int64_t)t - 256;
        return UDPW_OK;
    }
    if (t >= 0xA0u && t <= 0xBFu) {
        v->type = V_STR;
        k = t & 0x1Fu;
        goto bytes;
    }
    switch (t) {
    case 0xC0u:
        v->type = V_NIL;
        return UDPW_OK;
    case 0xC2u:
    case 0xC3u:
        v->type = V_BOOL;
        v->i = t == 0xC3u;
        return UDPW_OK;
    case 0xCCu: case 0xCDu: case 0xCEu: case 0xCFu: {
        unsigned w = 1u << (t - 0xCCu);
        uint64_t u;
        if (!need(r, w))
            return UDPW_E_TRUNC;
        u = be(r->p + r->at, w);
        r->at += w;
        if (u > (uint64_t)INT64_MAX)
            return UDPW_E_FORMAT;
        v->type = V_INT;
        v->i = (int64_t)u;
        return UDPW_OK;
    }
    case 0xD0u: case 0xD1u: case 0xD2u: case 0xD3u: {
        unsigned w = 1u << (t - 0xD0u);
        uint64_t u, sign;
        if (!need(r, w))
            return UDPW_E_TRUNC;
        u = be(r->p + r->at, w);
        r->at += w;
        sign = (uint64_t)1u << (8u * w - 1u);
        v->type = V_INT;
        /* sign-extend without implementation-defined conversions or overflow: a negative value
         * is -(~u & (sign - 1)) - 1, whose magnitude before the final -1 is at most INT64_MAX
         * (negating the full magnitude 2^63 of int64 -2^63 would overflow) */
        v->i = (u & sign) ? -(int64_t)(~u & (sign - 1u)) - 1 : (int64_t)u;
        return UDPW_OK;
    }
    case 0xCAu: case 0xCBu: {
        unsigned w = t == 0xCAu ? 4u : 8u;
        if (!need(r, w))
            return UDPW_E_TRUNC;
        r->at += w; /* the timestamp: not needed (the receiver stamps frames itself) */
        v->type = V_FLOAT;
        return UDPW_OK;
    }
    case 0xD9u: case 0xC4u:
        if (!need(r, 1u))
            return UDPW_E_TRUNC;
        k = r->p[r->at++];
        v->type = t == 0xD9u ? V_STR : V_BIN;
        goto bytes;
    case 0xDAu: case 0xC5u:
        if (!need(r, 2u))
            return UDPW_E_TRUNC;
        k = (size_t)be(r->p + r->at, 2u);
        r->at += 2u;
        v->type = t == 0xDAu ? V_STR : V_BIN;
        goto bytes;
    default:
        return UDPW_E_FORMAT; /* arrays, maps, ext, 32-bit lengths: never in a frame map */
    }
bytes:
    if (!need(r, k))
        return UDPW_E_TRUNC;
    v->bytes = r->p + r->at;
    v->len = k;
    r->at += k;
    return UDPW_OK;
}

static int key_is(const value_t *k, const char *s)
{
    size_t n = strlen(s);
    return k->len == n && memcmp(k->bytes, s, n) == 0;
}

int udpw_decode(const uint8_t *in, size_t len, proto_frame_t *f)
{
    rbuf_t r;
    value_t k, v;
    unsigned entries, i;
    int rc, have_id = 0, have_data = 0;
    int64_t dlc = -1;
    proto_frame_t out;
    size_t data_len = 0u;

    if (in == NULL || f == NULL || len > UDPW_MAX_DATAGRAM)
        return UDPW_E_FORMAT;
    r.p = in;
    r.n = len;
    r.at = 0u;
    if (!need(&r, 1u))
        return UDPW_E_TRUNC;
    if ((in[0] & 0xF0u) == 0x80u) {
        entries = in[0] & 0x0Fu;
        r.at = 1u;
    } else if (in[0] == 0xDEu) {
        if (!need(&r, 3u))
            return UDPW_E_TRUNC;
        entries = (unsigned)be(in + 1, 2u);
        r.at = 3u;
        if (entries > 16u)
            return UDPW_E_FORMAT;
    } else {
        return UDPW_E_FORMAT;
    }
    memset(&out, 0, sizeof out);
    for (i = 0u; i < entries; i++) {
        rc = read_value(&r, &k);
        if (rc != UDPW_OK)
            return rc;
        if (k.type != V_STR)
            return UDPW_E_FORMAT;
        rc = read_value(&r, &v);
        if (rc != UDPW_OK)
            return rc;
        if (key_is(&k, "arbitration_id")) {
            if (v.type != V_INT || v.i < 0 || v.i > 0x1FFFFFFF)
                return UDPW_E_FIELD;
            out.id = (uint32_t)v.i;
            have_id = 1;
        } else if (key_is(&k, "data")) {
            if (v.type != V_BIN && v.type != V_STR)
                return UDPW_E_FIELD;
            data_len = v.len;
            if (data_len > 64u)
                return UDPW_E_FIELD;
            memcpy(out.data, v.bytes, data_len > 8u ? 8u : data_len);
            have_data = 1;
        } else if (key_is(&k, "dlc")) {
            if (v.type != V_INT)
                return UDPW_E_FIELD;
            dlc = v.i;
        } else if (key_is(&k, "is_extended_id") || key_is(&k, "is_remote_frame") ||
                   key_is(&k, "is_error_frame") || key_is(&k, "is_fd")) {
            uint8_t flag = key_is(&k, "is_extended_id") ? PROTO_FRAME_EXT
                           : key_is(&k, "is_remote_frame") ? PROTO_FRAME_RTR
                           : key_is(&k, "is_error_frame") ? PROTO_FRAME_ERR : PROTO_FRAME_FD;
            if (v.type != V_BOOL)
                return UDPW_E_FIELD;
            if (v.i)
                out.flags = (uint8_t)(out.flags | flag);
        }
        /* timestamp, channel, bitrate_switch, error_state_indicator and unknown keys: skipped */
    }
    if (r.at != r.n)
        return UDPW_E_FORMAT; /* trailing bytes */
    if (!have_id || !have_data)
        return UDPW_E_FIELD;
    if (data_len > 8u)
        out.flags = (uint8_t)(out.flags | PROTO_FRAME_FD);
    if (dlc >= 0 && !(out.flags & (PROTO_FRAME_FD | PROTO_FRAME_RTR)) && (size_t)dlc != data_len)
        return UDPW_E_FIELD;
    out.len = (uint8_t)(data_len > 8u ? 8u : data_len); /* never beyond data[8]; FD is flagged */
    *f = out;
    return UDPW_OK;
}
