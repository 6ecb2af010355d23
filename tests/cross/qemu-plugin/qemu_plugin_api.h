/*
 * The part of QEMU's TCG plugin API that insn_count.c uses, declared here because Debian
 * bookworm's qemu 7.2 packages ship plugin-enabled emulators (the qemu_plugin_* symbols are
 * exported by /usr/bin/qemu-system-arm) but no <qemu-plugin.h> in any package.
 *
 * Written from the public API documentation, "QEMU TCG Plugins", QEMU 7.2
 * (https://qemu.weilnetz.de/doc/7.2/devel/tcg-plugins.html, section "API"; same text at
 * https://www.qemu.org/docs/master/devel/tcg-plugins.html): the types, enumerations and
 * signatures below are the documented ones, in the documented order (the enumerators'
 * values are their documented positions). Only what this plugin calls is declared.
 * API version 1 is the one QEMU 7.2 reports as current (`qemu_info_t.version.cur`);
 * QEMU refuses to load a plugin whose declared version is outside its range, so a
 * mismatch is a clear load error, never silent misbehaviour.
 */
#ifndef CPGWALK_QEMU_PLUGIN_API_H
#define CPGWALK_QEMU_PLUGIN_API_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define QEMU_PLUGIN_EXPORT __attribute__((visibility("default")))
#define CPGWALK_QEMU_PLUGIN_API_VERSION 1

typedef uint64_t qemu_plugin_id_t;

/* Passed to qemu_plugin_install (we only read target_name and the version range). */
typedef struct qemu_info_t {
    const char *target_name;
    struct {
        int min;
        int cur;
    } version;
    bool system_emulation;
    union {
        struct {
            int smp_vcpus;
            int max_vcpus;
        } system;
    };
} qemu_info_t;

struct qemu_plugin_tb;   /* opaque: a translation block, valid during the translation callback */
struct qemu_plugin_insn; /* opaque: one guest instruction of such a block */

enum qemu_plugin_cb_flags {
    QEMU_PLUGIN_CB_NO_REGS, /* the callback does not access the CPU's registers */
    QEMU_PLUGIN_CB_R_REGS,
    QEMU_PLUGIN_CB_RW_REGS,
};

enum qemu_plugin_op {
    QEMU_PLUGIN_INLINE_ADD_U64, /* *ptr += imm, generated inline into the translated code */
};

typedef void (*qemu_plugin_udata_cb_t)(qemu_plugin_id_t id, void *userdata);
typedef void (*qemu_plugin_vcpu_udata_cb_t)(unsigned int vcpu_index, void *userdata);
typedef void (*qemu_plugin_vcpu_tb_trans_cb_t)(qemu_plugin_id_t id, struct qemu_plugin_tb *tb);

/* Entry point the plugin must export; non-zero return = refuse to load. */
QEMU_PLUGIN_EXPORT int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info,
                                           int argc, char **argv);

void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id, qemu_plugin_vcpu_tb_trans_cb_t cb);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *tb);
struct qemu_plugin_insn *qemu_plugin_tb_get_insn(const struct qemu_plugin_tb *tb, size_t idx);
uint64_t qemu_plugin_insn_vaddr(const struct qemu_plugin_insn *insn);
void qemu_plugin_register_vcpu_insn_exec_cb(struct qemu_plugin_insn *insn,
                                            qemu_plugin_vcpu_udata_cb_t cb,
                                            enum qemu_plugin_cb_flags flags, void *userdata);
void qemu_plugin_register_vcpu_insn_exec_inline(struct qemu_plugin_insn *insn,
                                                enum qemu_plugin_op op, void *ptr, uint64_t imm);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, qemu_plugin_udata_cb_t cb, void *userdata);
void qemu_plugin_outs(const char *string);

#endif /* CPGWALK_QEMU_PLUGIN_API_H */
