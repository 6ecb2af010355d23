/*
 * cpg_import - the CPG's import of a stored parameter blob (firmware/core/cpg.c, cpg_import) into
 * one of the preset controllers (cpg_presets.h). Input: byte 0 = preset (bits 0-1, 3 = 0) and
 * bit 7 "recompute the checksum" (so mutations get past it to the field checks); then the blob,
 * zero-padded or cut to sizeof(cpg_params_t); then any number of 6-byte patches (a 16-bit word
 * index, modulo the blob's 32-bit words, and a 32-bit value, little-endian) written into it
 * before the checksum: byte mutations of a patch set whole fields, and several patches set
 * several fields at once (what it takes to reach, e.g., a state whose sub-step sums overflow).
 * Checks: a refusal is a CPG_E_BLOB* reason with words, and leaves the controller untouched
 * byte for byte; an accepted blob exports back bit-exactly and free-runs two seconds inside the
 * limits without a saturated result (no sanitizer report throughout).
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "cpg.h"
#include "cpg_presets.h"
#include "fuzz_check.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static cpg_t base[CPG_N_PRESETS], c, before;
    static int ready;
    static cpg_params_t p;
    unsigned k;
    int rc;
    if (!ready) {
        for (k = 0u; k < CPG_N_PRESETS; k++)
            cpg_preset(k, &base[k]);
        ready = 1;
    }
    if (size < 1u)
        return 0;
    k = (data[0] & 3u) % CPG_N_PRESETS;
    memset(&p, 0, sizeof p);
    memcpy(&p, data + 1, size - 1u < sizeof p ? size - 1u : sizeof p);
    if (size > 1u + sizeof p) {
        const uint8_t *q = data + 1 + sizeof p;
        size_t left = size - 1u - sizeof p;
        for (; left >= 6u; q += 6, left -= 6u) {
            const unsigned w = (unsigned)(q[0] | (q[1] << 8)) % (unsigned)(sizeof p / 4u);
            memcpy((uint8_t *)&p + 4u * w, q + 2, 4u); /* the host's byte order: little-endian */
        }
    }
    if (data[0] & 0x80u)
        p.check = blob_fletcher32(&p);
    memcpy(&c, &base[k], sizeof c);
    memcpy(&before, &c, sizeof c);
    rc = cpg_import(&c, &p);
    if (rc != CPG_OK) {
        FUZZ_CHECK(is_blob_refusal(rc));
        FUZZ_CHECK(strcmp(cpg_strerror(rc), "unknown error code") != 0);
        FUZZ_CHECK(memcmp(&c, &before, sizeof c) == 0);
        return 0;
    }
    check_accepted(&c, &p);
    return 0;
}
