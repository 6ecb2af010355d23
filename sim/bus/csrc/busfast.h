/*
 * busfast.h - the simulator side's per-frame I/O in C (sim/bus/fastpath.py builds and wraps it).
 *
 * What Python did once per frame, with the same bytes on the wire and in the log
 * (sim/bus/README.md, "The fast path"):
 *   - the log writer (bf_log_*): candump -L lines exactly as python-can's CanutilsLogWriter
 *     writes them, stamped on the virtual 1 Mbit/s wire of sim/bus/buslog.py, buffered;
 *   - the UDP bus (bf_udp_*, bf_tx_*): python-can's udp_multicast frame map (msgpack, the bytes
 *     msgpack-python writes for can.interfaces.udp_multicast.utils.pack_message), a tick's
 *     datagrams in one sendmmsg (still one datagram per frame), received with recvmmsg; our own
 *     looped-back datagrams are dropped by source address and port. A datagram that is not the
 *     canonical map goes back to python-can's own unpack_message, so it means what it meant.
 * The frames' meaning (decode, the drives, SDO/NMT) stays in Python.
 */
#ifndef BUSFAST_H
#define BUSFAST_H

#include <stdint.h>
#include <sys/socket.h>
#include <sys/uio.h>

#define BF_MAX_SERVO 32
#define BF_TXQ 512          /* frames queued for one send */
#define BF_RXQ 64           /* datagrams per recvmmsg */
#define BF_DGRAM 4096       /* python-can's receive buffer (max_buffer) */
/* the longest map bf_pack writes: 1 + the 11 keys and values, 164 bytes (a 29-bit id, 8 bytes) */
#define BF_MAPMAX 192

#define BF_EXT 0x01u        /* 29-bit identifier */
#define BF_RTR 0x02u        /* remote frame */
#define BF_ERR 0x04u        /* error frame */

typedef struct {
    uint32_t id;
    uint8_t flags;          /* BF_EXT | BF_RTR | BF_ERR */
    uint8_t dlc;
    uint8_t len;            /* data bytes 0..8 */
    uint8_t data[8];
} bf_frame_t;

/* ---- the log: candump -L on a virtual classic-CAN wire (sim/bus/buslog.py) ---- */
typedef struct {
    void *fp;               /* FILE *; NULL: the wire is counted, nothing written */
    char channel[64];
    double bitrate;
    double offset, wire_t, cycle_t;
    long frames, busy_bits, overrun_cycles;
    int write_error;        /* errno of the first failed write, 0 */
} bf_log_t;

int bf_log_open(bf_log_t *l, const char *path);     /* 0, or -1 with errno */
void bf_log_cycle(bf_log_t *l, double t);
void bf_log_frame(bf_log_t *l, const bf_frame_t *f, int rx);
/* a frame whose line Python formatted (CAN FD): the wire accounting of `len` data bytes */
void bf_log_line(bf_log_t *l, int len, const char *line);
int bf_log_close(bf_log_t *l);                       /* 0, or -1 with errno */
int bf_frame_bits(int n_bytes);

/* ---- the UDP bus (sockets opened by sim/bus/udp_loopback.py) ---- */
typedef struct {
    int rx_fd, tx_fd;
    uint32_t own_addr;      /* our send socket's address and port, network order */
    uint16_t own_port;
    uint32_t dst_addr;      /* the group, network order */
    uint16_t dst_port;
    unsigned long own_dropped, wire_errors;
    unsigned long tx_calls, rx_calls, polls;   /* syscalls (bench) */
    int err;                /* errno of the last failure */
    int q_n, q_at;          /* received datagrams not yet taken */
    int q_len[BF_RXQ];
    uint8_t q_buf[BF_RXQ][BF_DGRAM + 1];
    uint8_t tx_buf[BF_TXQ][BF_MAPMAX];
    struct mmsghdr tx_mm[BF_TXQ];
    struct iovec tx_iov[BF_TXQ];
    int tx_n, tx_sent;
    bf_frame_t txq[BF_TXQ];
} bf_udp_t;

/* 1: a datagram is queued or readable; 0: timeout; -1: EINTR or error (err) */
int bf_udp_wait(bf_udp_t *u, double timeout_s);
/* the next received frame without waiting: 1 a frame in *f (python-can's canonical map); 2 a
 * datagram for python-can's own decoder (*raw, *raw_len, valid until the next call); 0 none;
 * -1 receive error (err) */
int bf_udp_next(bf_udp_t *u, bf_frame_t *f, const uint8_t **raw, int *raw_len);
/* encodes f[0..n) as msgpack-python packs python-can's map (timestamp ts) and sends them;
 * *sent: how many went out. 0, or -1 (err) */
int bf_udp_send(bf_udp_t *u, const bf_frame_t *f, int n, double ts, int *sent);
/* python-can's map of one frame into out (>= BF_MAPMAX bytes); returns its length */
int bf_pack(const bf_frame_t *f, double ts, uint8_t *out);
/* the canonical map back into *f: 1, or 0 (not canonical: python-can decides) */
int bf_unpack(const uint8_t *in, int len, bf_frame_t *f);

/* ---- a tick's frames: queued, then one sendmmsg, logged as sent (T) ---- */
/* 0, or -1 (queue full, bad length) */
int bf_tx_add(bf_udp_t *u, uint32_t id, int flags, int dlc, const uint8_t *data, int len);
/* sends the queue stamped ts and logs what went out (log may be NULL); 0, or -1: u->tx_sent
 * frames went, u->txq[0] is the first that did not, u->err says why; the queue is empty after */
int bf_tx_flush(bf_udp_t *u, bf_log_t *log, double ts);

#endif /* BUSFAST_H */
