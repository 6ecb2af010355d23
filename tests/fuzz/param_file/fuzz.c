/*
 * param_file - the host port's parameter file reader (firmware/port/host/host_nv.c) and the
 * import of what it read into the two-layer preset (cpg_presets.h 0), as cpgwalk-fw --load does.
 * Input: the file's bytes (written to a private temporary directory).
 * Checks: a refusal by the reader is one line naming the file; an accepted file is imported or
 * refused with a reason (the controller untouched); an accepted blob behaves (check_accepted).
 */
#define _GNU_SOURCE
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "cpg.h"
#include "cpg_presets.h"
#include "fuzz_check.h"
#include "host_nv.h"

static char dir[64], path[128];

static void cleanup(void)
{
    unlink(path);
    rmdir(dir);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static cpg_t base, c;
    static cpg_params_t p;
    static int ready;
    char err[512];
    FILE *f;
    int rc;
    if (!ready) {
        strcpy(dir, "/tmp/cpgwalk-fuzz-XXXXXX");
        FUZZ_CHECK(mkdtemp(dir) != NULL);
        FUZZ_CHECK(host_nv_path(dir, 0u, "", path, sizeof path) == HOST_NV_OK);
        atexit(cleanup);
        cpg_preset(0u, &base);
        ready = 1;
    }
    f = fopen(path, "wb");
    FUZZ_CHECK(f != NULL);
    FUZZ_CHECK(fwrite(data, 1u, size, f) == size);
    FUZZ_CHECK(fclose(f) == 0);
    err[0] = '\0';
    rc = host_nv_read_file(path, (uint8_t *)&p, (uint32_t)sizeof p, err, sizeof err);
    if (rc != HOST_NV_OK) {
        FUZZ_CHECK(rc == HOST_NV_E_SIZE && size != sizeof p);
        FUZZ_CHECK(strncmp(err, path, strlen(path)) == 0 && strchr(err, '\n') == NULL);
        return 0;
    }
    FUZZ_CHECK(size == sizeof p);
    memcpy(&c, &base, sizeof c);
    rc = cpg_import(&c, &p);
    if (rc != CPG_OK) {
        FUZZ_CHECK(is_blob_refusal(rc) && memcmp(&c, &base, sizeof c) == 0);
        return 0;
    }
    check_accepted(&c, &p);
    return 0;
}
