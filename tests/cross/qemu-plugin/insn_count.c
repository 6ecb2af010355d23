/*
 * insn_count: a QEMU TCG plugin that counts guest instructions exactly, between markers.
 *
 *   qemu-system-arm ... -plugin libinsncount.so,begin=0xADDR,end=0xADDR,out=FILE[,profile=PFILE]
 *
 * Every executed guest instruction adds one to a counter (an inline add generated into the
 * translated code, so the count is exact even when a block is left early by an exception or a
 * semihosting call). Executing the instruction at `begin` snapshots the counter; executing the
 * one at `end` closes the interval. FILE gets one line per interval, "<n>", in execution order,
 * followed by "total <n>" (all instructions of the run). begin/end are the entry addresses of
 * the firmware's cm_mark_begin()/cm_mark_end() (the Thumb bit, if given, is ignored).
 * Both snapshots are taken at the same point of an instruction's execution, so an interval is
 * exactly the number of instructions from the first instruction of cm_mark_begin up to, not
 * including, the first instruction of cm_mark_end.
 * With profile=PFILE, every instruction executed inside an interval is also counted per address
 * (a callback per instruction: slower, for finding where the instructions go); PFILE gets
 * "0x<addr> <count>" lines, which tests/cross/profile.py maps to functions.
 *
 * API: see qemu_plugin_api.h (written from QEMU's documentation; Debian ships no header).
 */
#include <errno.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "qemu_plugin_api.h"

QEMU_PLUGIN_EXPORT int qemu_plugin_version = CPGWALK_QEMU_PLUGIN_API_VERSION;

/* Single vCPU (Cortex-M boards): no locking needed for the counters. */
static uint64_t insn_total;
static uint64_t interval_start;
static int interval_open;
static uint64_t begin_addr = UINT64_MAX;
static uint64_t end_addr = UINT64_MAX;
static FILE *out;
static uint64_t n_intervals;
static uint64_t n_unpaired; /* an end without a begin, or a begin while one is open */

/* Per-address profile: open addressing on the instruction address. */
#define PROF_SLOTS (1u << 18)
typedef struct {
    uint64_t addr; /* 0 = empty (no instruction of interest lives at address 0 but the vector table) */
    uint64_t count;
} prof_slot_t;
static prof_slot_t *prof;
static FILE *prof_out;
static uint64_t prof_dropped;

static prof_slot_t *prof_slot(uint64_t addr)
{
    uint64_t i = (addr * 0x9E3779B97F4A7C15ull) >> 46;
    for (unsigned probe = 0; probe < PROF_SLOTS; probe++) {
        prof_slot_t *e = &prof[(i + probe) & (PROF_SLOTS - 1u)];
        if (e->addr == addr || e->addr == 0) {
            e->addr = addr;
            return e;
        }
    }
    return NULL;
}

static void on_insn_profile(unsigned int vcpu, void *udata)
{
    (void)vcpu;
    if (interval_open) {
        ((prof_slot_t *)udata)->count++;
    }
}

static void on_begin(unsigned int vcpu, void *udata)
{
    (void)vcpu;
    (void)udata;
    if (interval_open) {
        n_unpaired++;
    }
    interval_open = 1;
    interval_start = insn_total;
}

static void on_end(unsigned int vcpu, void *udata)
{
    (void)vcpu;
    (void)udata;
    if (!interval_open) {
        n_unpaired++;
        return;
    }
    interval_open = 0;
    n_intervals++;
    fprintf(out, "%" PRIu64 "\n", insn_total - interval_start);
}

static void on_tb_trans(qemu_plugin_id_t id, struct qemu_plugin_tb *tb)
{
    (void)id;
    size_t n = qemu_plugin_tb_n_insns(tb);
    for (size_t i = 0; i < n; i++) {
        struct qemu_plugin_insn *insn = qemu_plugin_tb_get_insn(tb, i);
        uint64_t pc = qemu_plugin_insn_vaddr(insn);
        /* Callback first, then the count: both markers see the counter before their own
         * instruction is counted. */
        if (pc == begin_addr) {
            qemu_plugin_register_vcpu_insn_exec_cb(insn, on_begin, QEMU_PLUGIN_CB_NO_REGS, NULL);
        } else if (pc == end_addr) {
            qemu_plugin_register_vcpu_insn_exec_cb(insn, on_end, QEMU_PLUGIN_CB_NO_REGS, NULL);
        }
        qemu_plugin_register_vcpu_insn_exec_inline(insn, QEMU_PLUGIN_INLINE_ADD_U64, &insn_total, 1);
        if (prof != NULL && pc != 0) {
            prof_slot_t *e = prof_slot(pc);
            if (e != NULL) {
                qemu_plugin_register_vcpu_insn_exec_cb(insn, on_insn_profile, QEMU_PLUGIN_CB_NO_REGS, e);
            } else {
                prof_dropped++;
            }
        }
    }
}

static void on_exit(qemu_plugin_id_t id, void *udata)
{
    (void)id;
    (void)udata;
    fprintf(out, "total %" PRIu64 "\n", insn_total);
    if (interval_open || n_unpaired != 0) {
        fprintf(out, "unpaired %" PRIu64 "\n", n_unpaired + (uint64_t)interval_open);
    }
    fclose(out);
    out = NULL;
    if (prof_out != NULL) {
        for (unsigned i = 0; i < PROF_SLOTS; i++) {
            if (prof[i].addr != 0 && prof[i].count != 0) {
                fprintf(prof_out, "0x%" PRIx64 " %" PRIu64 "\n", prof[i].addr, prof[i].count);
            }
        }
        if (prof_dropped != 0) {
            fprintf(prof_out, "dropped %" PRIu64 "\n", prof_dropped);
        }
        fclose(prof_out);
        prof_out = NULL;
    }
}

static int parse_addr(const char *text, uint64_t *addr)
{
    char *endp;
    errno = 0;
    unsigned long long v = strtoull(text, &endp, 0);
    if (errno != 0 || endp == text || *endp != '\0') {
        return -1;
    }
    *addr = (uint64_t)v & ~(uint64_t)1; /* drop the Thumb bit of a function symbol */
    return 0;
}

QEMU_PLUGIN_EXPORT int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info,
                                           int argc, char **argv)
{
    const char *path = NULL;
    const char *prof_path = NULL;
    (void)info;
    for (int i = 0; i < argc; i++) {
        const char *a = argv[i];
        int bad = 0;
        if (strncmp(a, "begin=", 6) == 0) {
            bad = parse_addr(a + 6, &begin_addr);
        } else if (strncmp(a, "end=", 4) == 0) {
            bad = parse_addr(a + 4, &end_addr);
        } else if (strncmp(a, "out=", 4) == 0) {
            path = a + 4;
        } else if (strncmp(a, "profile=", 8) == 0) {
            prof_path = a + 8;
        } else {
            bad = 1;
        }
        if (bad) {
            fprintf(stderr, "insn_count: bad plugin argument '%s' (want begin=ADDR,end=ADDR,out=FILE[,profile=FILE])\n", a);
            return -1;
        }
    }
    if (path == NULL) {
        fprintf(stderr, "insn_count: missing out=FILE\n");
        return -1;
    }
    if (begin_addr != UINT64_MAX && begin_addr == end_addr) {
        fprintf(stderr, "insn_count: begin and end are the same address\n");
        return -1;
    }
    out = fopen(path, "w");
    if (out == NULL) {
        fprintf(stderr, "insn_count: cannot write %s: %s\n", path, strerror(errno));
        return -1;
    }
    if (prof_path != NULL) {
        prof = calloc(PROF_SLOTS, sizeof *prof);
        prof_out = prof == NULL ? NULL : fopen(prof_path, "w");
        if (prof_out == NULL) {
            fprintf(stderr, "insn_count: cannot write %s\n", prof_path);
            return -1;
        }
    }
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_tb_trans);
    qemu_plugin_register_atexit_cb(id, on_exit, NULL);
    return 0;
}
