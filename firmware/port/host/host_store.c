/* host_store.c - parameter files as the port's non-volatile store, checked on read (see host_store.h). */
#define _GNU_SOURCE
#include "host_store.h"

#include <limits.h>
#include <stdio.h>
#include <string.h>

#include "host_nv.h"
#include "proto.h"

/* atomic store: a temporary file, fsync, rename over the old one (host_nv.c) */
int host_store_write(void *user, unsigned slot, const uint8_t *data, uint32_t len)
{
    host_t *h = (host_t *)user;
    char dst[PATH_MAX], err[PATH_MAX + 200];
    if (h->nv_dir == NULL)
        return PORT_E_NOSTORE;
    if (slot > 3u || host_nv_path(h->nv_dir, slot, "", dst, sizeof dst) != HOST_NV_OK)
        return PORT_E_IO;
    if (host_nv_write_file(dst, data, len, err, sizeof err) != HOST_NV_OK) {
        host_say("error", "store: %s", err);
        return PORT_E_IO;
    }
    host_say("info", "stored learned parameters in %s (%u bytes)", dst, (unsigned)len);
    return PORT_OK;
}

/* one line `WHO: FILE: reason` on refusal (cpg_strerror() says the reason in words) */
int host_store_load(const host_t *h, unsigned slot, uint8_t *data, uint32_t len, const char *who)
{
    char src[PATH_MAX], err[PATH_MAX + 200];
    int rc;
    if (host_nv_path(h->nv_dir, slot, "", src, sizeof src) != HOST_NV_OK) {
        host_say("error", "%s: the path of slot %u under %s is too long", who, slot, h->nv_dir);
        return PORT_E_IO;
    }
    rc = host_nv_read_file(src, data, len, err, sizeof err);
    if (rc != HOST_NV_OK) {
        host_say("error", "%s: %s", who, err);
        return rc == HOST_NV_E_SIZE ? PORT_E_SIZE : PORT_E_IO;
    }
    if (h->ctrl != NULL && len == (uint32_t)sizeof(cpg_params_t)) {
        static cpg_params_t p; /* aligned copy; static: 1.6 kB off the stack */
        int index;
        memcpy(&p, data, sizeof p);
        rc = cpg_check_params(&h->ctrl->cpg, &p, &index);
        if (rc != CPG_OK) {
            const char *name = NULL;
            char where[64] = "";
            if (index >= 0 && (rc == CPG_E_BLOB_PATTERN || rc == CPG_E_BLOB_RANGE))
                name = proto_joint_name(h->ctrl->cfg.joint[index]);
            if (name != NULL)
                snprintf(where, sizeof where, " (joint %s)", name);
            else if (index >= 0)
                snprintf(where, sizeof where, " (%s %d)",
                         rc == CPG_E_BLOB_UNUSED ? "entry" : "oscillator", index);
            host_say("error", "%s: %s: refused: %s%s", who, src, cpg_strerror(rc), where);
            return rc;
        }
    }
    return PORT_OK;
}

int host_store_read(void *user, unsigned slot, uint8_t *data, uint32_t len)
{
    host_t *h = (host_t *)user;
    if (h->nv_dir == NULL)
        return PORT_E_NOSTORE;
    if (slot > 3u)
        return PORT_E_IO;
    return host_store_load(h, slot, data, len, "load");
}
