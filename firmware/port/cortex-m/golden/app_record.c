/*
 * Host-only recorder of the application-level golden run (app_golden.h):
 *     app_record FRAMES.c TX_TRACE.bin LEARN_TICKS FREE_TICKS
 * runs the application in lockstep against a scripted bus built from the teacher vectors
 * (golden_vectors.h), writes every frame the application received as the C source of
 * golden_app_frames, and every frame it transmitted as a trace (the replay must reproduce it).
 * Outputs go to temporary names and are renamed at the end.
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "app_golden.h"
#include "golden_io.h"
#include "golden_trace.h"
#include "golden_vectors.h"

#define MAX_TICKS 20000u
#define MAX_FRAMES_PER_TICK 32u

static ctrl_t ctrl;
static ctrl_config_t cfg;
static port_t port;
static proto_frame_t txq[64];
static unsigned n_txq;
static int16_t servo_pos[PROTO_N_SERVOS]; /* what each (perfect) servo reports: its last target */
static FILE *trace;
static FILE *cfile;
static uint16_t per_tick[MAX_TICKS];
static unsigned long stream_len;

/* golden_io for golden_trace.c: the TX trace file */
int golden_io_open(void) { return 0; }
int golden_io_write(const void *buf, size_t n) { return fwrite(buf, 1, n, trace) == n ? 0 : -1; }
int golden_io_close(void) { return 0; }
void golden_io_log(const char *line) { fputs(line, stdout); }
void golden_io_report(void) {}
int golden_io_perturb(void) { return 0; }
void golden_io_mark_begin(void) {}
void golden_io_mark_end(void) {}

static uint64_t now_us(void *user)
{
    (void)user;
    return 0u;
}

static int can_tx(void *user, const proto_frame_t *f)
{
    (void)user;
    if (n_txq >= sizeof txq / sizeof txq[0]) {
        return PORT_E_IO;
    }
    txq[n_txq++] = *f;
    return PORT_OK;
}

static int flush_tx(void)
{
    int bad = golden_trace_u32(n_txq);
    for (unsigned i = 0; i < n_txq; i++) {
        proto_msg_t m;
        bad |= golden_app_put_frame(&txq[i]);
        if (proto_decode(&txq[i], &m) == PROTO_OK && m.kind == PROTO_MSG_SERVO_CMD) {
            servo_pos[m.node - PROTO_NODE_SERVO_FIRST] = m.u.servo_cmd.target;
        }
    }
    n_txq = 0u;
    return bad;
}

/* Encodes m, records it in the C file, hands it to the application; runs the tick on SYNC. */
static int deliver(const proto_msg_t *m, unsigned tick, int *bad)
{
    proto_frame_t f;
    uint8_t counter = 0u;
    if (proto_encode(m, &f) != PROTO_OK) {
        fprintf(stderr, "app_record: cannot encode a message of kind %u at tick %u\n", m->kind, tick);
        return -1;
    }
    fprintf(cfile, "    0x%02x, 0x%02x, %u,", (unsigned)(f.id & 0xFFu), (unsigned)(f.id >> 8), (unsigned)f.len);
    for (unsigned i = 0; i < f.len; i++) {
        fprintf(cfile, " 0x%02x,", f.data[i]);
    }
    fprintf(cfile, "\n");
    stream_len += 3u + f.len;
    per_tick[tick]++;
    const int r = ctrl_on_frame(&ctrl, &f, &counter);
    if (r == CTRL_RX_MALFORMED) {
        fprintf(stderr, "app_record: the application rejected its own frame 0x%03lx at tick %u\n", (unsigned long)f.id, tick);
        return -1;
    }
    if (r == CTRL_RX_SYNC) {
        if (ctrl_tick(&ctrl, counter) < 0) {
            fprintf(stderr, "app_record: ctrl_tick failed at tick %u\n", tick);
            return -1;
        }
        *bad |= flush_tx();
    }
    return 0;
}

static int record(unsigned learn, unsigned free_ticks)
{
    const golden_vectors_t *v = &golden_vectors;
    proto_msg_t m;
    int bad = 0;
    uint8_t prev = 0u;
    if (v->n_joints != cfg.n_joints || v->learn_ticks < learn) {
        fprintf(stderr, "app_record: the vectors have %u joints and %lu teacher ticks; need %u and %u\n",
                v->n_joints, (unsigned long)v->learn_ticks, cfg.n_joints, learn);
        return -1;
    }
    ctrl_boot(&ctrl);
    bad |= flush_tx();
    for (unsigned k = 0; k < learn + free_ticks; k++) {
        const uint8_t next = proto_sync_next(prev);
        /* LEARN first, FREE_RUN when the teacher stops (the CPG is locked by then), and two
         * commands the policy refuses while learning (store: nothing learned; hold: the gait
         * runs), so the replay covers the refusal's EMCY and CTRL_DIAG_CMD too */
        const uint8_t cmd = k == 0u ? PROTO_CMD_LEARN : k == learn ? PROTO_CMD_FREE_RUN
                            : k == learn / 3u ? PROTO_CMD_STORE : k == learn / 2u ? PROTO_CMD_HOLD : 0u;
        if (cmd != 0u) {
            memset(&m, 0, sizeof m);
            m.kind = PROTO_MSG_CTRL_CMD;
            m.node = PROTO_NODE_CTRL;
            m.u.cmd.command = cmd;
            m.u.cmd.counter = prev;
            if (deliver(&m, k, &bad) != 0) {
                return -1;
            }
        }
        if (k < learn) {
            /* teacher banks of the driven joints; the vectors' column i is CPG joint i */
            for (unsigned b = 0; b < PROTO_TEACH_BANKS; b++) {
                if (!(ctrl.teach_banks & (1u << b))) {
                    continue;
                }
                memset(&m, 0, sizeof m);
                m.kind = PROTO_MSG_CTRL_TEACH;
                m.node = PROTO_NODE_CTRL;
                m.u.teach.bank = (uint8_t)b;
                m.u.teach.counter = prev;
                for (unsigned s = 0; s < PROTO_TEACH_PER_BANK; s++) {
                    for (unsigned i = 0; i < cfg.n_joints; i++) {
                        if (cfg.joint[i] == b * PROTO_TEACH_PER_BANK + s) {
                            m.u.teach.q[s] = v->teach_pos[(size_t)k * v->n_joints + i];
                        }
                    }
                }
                if (deliver(&m, k, &bad) != 0) {
                    return -1;
                }
            }
        }
        for (unsigned j = 0; j < PROTO_N_SERVOS; j++) {
            if (!(cfg.watch_mask & (1u << j))) {
                continue;
            }
            memset(&m, 0, sizeof m);
            m.kind = PROTO_MSG_SERVO_STATE;
            m.node = (uint8_t)(PROTO_NODE_SERVO_FIRST + j);
            m.u.servo_state.position = servo_pos[j];
            m.u.servo_state.status = (uint8_t)(PROTO_SERVO_ENABLED | PROTO_SERVO_TARGET_REACHED);
            m.u.servo_state.counter = prev;
            if (deliver(&m, k, &bad) != 0) {
                return -1;
            }
        }
        memset(&m, 0, sizeof m);
        m.kind = PROTO_MSG_IMU_ACCEL;
        m.node = PROTO_NODE_IMU;
        m.u.vec3.z = 981; /* 9.81 m/s^2 upright, 1e-2 m/s^2/LSB */
        m.u.vec3.counter = prev;
        if (deliver(&m, k, &bad) != 0) {
            return -1;
        }
        for (unsigned side = 0; side < 2u; side++) {
            memset(&m, 0, sizeof m);
            m.kind = PROTO_MSG_FOOT;
            m.node = (uint8_t)(side == 0u ? PROTO_NODE_FOOT_R : PROTO_NODE_FOOT_L);
            m.u.foot.force_z = 2260; /* half the NAO's 46 N weight, 1e-2 N/LSB */
            m.u.foot.contact = 1u;
            m.u.foot.counter = prev;
            if (deliver(&m, k, &bad) != 0) {
                return -1;
            }
        }
        memset(&m, 0, sizeof m);
        m.kind = PROTO_MSG_SYNC;
        m.u.sync.counter = next;
        if (deliver(&m, k, &bad) != 0) {
            return -1;
        }
        prev = next;
    }
    return bad ? -1 : 0;
}

int main(int argc, char **argv)
{
    char ctmp[4096], ttmp[4096];
    if (argc != 5) {
        fprintf(stderr, "usage: %s FRAMES.c TX_TRACE.bin LEARN_TICKS FREE_TICKS\n", argc > 0 ? argv[0] : "app_record");
        return 64;
    }
    const unsigned learn = (unsigned)strtoul(argv[3], NULL, 10), free_ticks = (unsigned)strtoul(argv[4], NULL, 10);
    if (learn < 1u || learn + free_ticks > MAX_TICKS) {
        fprintf(stderr, "app_record: need 1 <= LEARN_TICKS and LEARN+FREE <= %u\n", MAX_TICKS);
        return 64;
    }
    golden_app_config(&cfg);
    port.now_us = now_us;
    port.can_tx = can_tx;
    if (ctrl_init(&ctrl, &cfg, &port) != CTRL_OK) {
        fprintf(stderr, "app_record: ctrl_init refused the configuration\n");
        return 2;
    }
    snprintf(ctmp, sizeof ctmp, "%s.tmp", argv[1]);
    snprintf(ttmp, sizeof ttmp, "%s.tmp", argv[2]);
    cfile = fopen(ctmp, "w");
    trace = fopen(ttmp, "wb");
    if (cfile == NULL || trace == NULL) {
        fprintf(stderr, "app_record: cannot write %s / %s\n", ctmp, ttmp);
        return 1;
    }
    golden_trace_start();
    int bad = golden_trace_u32(GOLDEN_APP_TRACE_MAGIC) | golden_trace_u32(1u) | golden_trace_u32(0u)
              | golden_trace_u32(learn + free_ticks) | golden_trace_u32(learn);
    fprintf(cfile, "/* Generated by app_record (a host run of the application) - do not edit. */\n");
    fprintf(cfile, "#include \"app_golden.h\"\n\nstatic const uint8_t stream[] = {\n");
    int rc = bad ? -1 : record(learn, free_ticks);
    fprintf(cfile, "};\n\nstatic const uint16_t per_tick[%u] = {", learn + free_ticks);
    for (unsigned k = 0; k < learn + free_ticks; k++) {
        fprintf(cfile, "%s%u", k == 0u ? "\n    " : (k % 24u ? ", " : ",\n    "), per_tick[k]);
    }
    fprintf(cfile, "\n};\n\nconst golden_app_frames_t golden_app_frames = {%uu, %uu, per_tick, stream, %luu};\n",
            learn + free_ticks, learn, stream_len);
    if (rc == 0 && golden_trace_flush() != 0) {
        rc = -1;
    }
    if (fclose(cfile) != 0 || fclose(trace) != 0) {
        rc = -1;
    }
    if (rc != 0 || rename(ctmp, argv[1]) != 0 || rename(ttmp, argv[2]) != 0) {
        remove(ctmp);
        remove(ttmp);
        fprintf(stderr, "app_record: failed, nothing written\n");
        return 1;
    }
    printf("app_record: %u ticks (%u with a teacher), %lu bytes of frames -> %s\n", learn + free_ticks, learn,
           stream_len, argv[1]);
    printf("golden: digest ");
    printf("%016llx\n", (unsigned long long)golden_trace_digest());
    return 0;
}
