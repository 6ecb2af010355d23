/* host_nv.c - parameter files of the host port (see host_nv.h). */
#define _GNU_SOURCE
#include "host_nv.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

int host_nv_path(const char *dir, unsigned slot, const char *suffix, char *buf, size_t n)
{
    int k = snprintf(buf, n, "%s/cpg_params_%u.bin%s", dir, slot, suffix);
    return k > 0 && (size_t)k < n ? HOST_NV_OK : HOST_NV_E_PATH;
}

static int fail(int rc, char *err, size_t errlen, const char *path, const char *what)
{
    if (err != NULL && errlen > 0u)
        snprintf(err, errlen, "%s: %s", path, what);
    return rc;
}

static const char *kind_of(mode_t m)
{
    if (S_ISDIR(m))
        return "a directory";
    if (S_ISFIFO(m))
        return "a FIFO";
    if (S_ISSOCK(m))
        return "a socket";
    if (S_ISCHR(m))
        return "a character device";
    if (S_ISBLK(m))
        return "a block device";
    return "not a regular file";
}

int host_nv_read_file(const char *path, uint8_t *data, uint32_t len, char *err, size_t errlen)
{
    char what[160];
    struct stat st;
    size_t off = 0u;
    int fd;
    /* O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer, before any of
     * the program's timeouts exist; the checks below refuse it at once instead */
    fd = open(path, O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
    if (fd < 0) {
        snprintf(what, sizeof what, "cannot open: %s", strerror(errno));
        return fail(HOST_NV_E_OPEN, err, errlen, path, what);
    }
    if (fstat(fd, &st) < 0) {
        snprintf(what, sizeof what, "cannot stat: %s", strerror(errno));
        close(fd);
        return fail(HOST_NV_E_OPEN, err, errlen, path, what);
    }
    if (!S_ISREG(st.st_mode)) {
        snprintf(what, sizeof what, "is %s, not a regular file of learned parameters", kind_of(st.st_mode));
        close(fd);
        return fail(HOST_NV_E_NOT_REGULAR, err, errlen, path, what);
    }
    if (st.st_size != (off_t)len) {
        snprintf(what, sizeof what, "has %lld bytes, expected %u (not a parameter file of this controller)",
                 (long long)st.st_size, (unsigned)len);
        close(fd);
        return fail(HOST_NV_E_SIZE, err, errlen, path, what);
    }
    while (off < len) {
        ssize_t r = read(fd, data + off, len - off);
        if (r < 0 && errno == EINTR)
            continue;
        if (r <= 0) {
            snprintf(what, sizeof what, "read failed after %zu of %u bytes: %s", off, (unsigned)len,
                     r < 0 ? strerror(errno) : "the file shrank");
            close(fd);
            return fail(HOST_NV_E_READ, err, errlen, path, what);
        }
        off += (size_t)r;
    }
    close(fd);
    return HOST_NV_OK;
}

int host_nv_write_file(const char *path, const uint8_t *data, uint32_t len, char *err, size_t errlen)
{
    char tmp[4096], what[160];
    size_t off = 0u;
    int fd, k = snprintf(tmp, sizeof tmp, "%s.tmp", path);
    if (k <= 0 || (size_t)k >= sizeof tmp)
        return fail(HOST_NV_E_PATH, err, errlen, path, "path too long");
    fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_NOCTTY | O_CLOEXEC, 0644);
    if (fd < 0) {
        snprintf(what, sizeof what, "cannot create: %s", strerror(errno));
        return fail(HOST_NV_E_WRITE, err, errlen, tmp, what);
    }
    while (off < len) {
        ssize_t w = write(fd, data + off, len - off);
        if (w < 0 && errno == EINTR)
            continue;
        if (w <= 0) {
            snprintf(what, sizeof what, "cannot write: %s", w < 0 ? strerror(errno) : "no progress");
            close(fd);
            unlink(tmp);
            return fail(HOST_NV_E_WRITE, err, errlen, tmp, what);
        }
        off += (size_t)w;
    }
    if (fsync(fd) < 0 || close(fd) < 0 || rename(tmp, path) < 0) {
        snprintf(what, sizeof what, "cannot commit: %s", strerror(errno));
        unlink(tmp);
        return fail(HOST_NV_E_WRITE, err, errlen, path, what);
    }
    return HOST_NV_OK;
}

const char *host_nv_strerror(int rc)
{
    switch (rc) {
    case HOST_NV_OK: return "ok";
    case HOST_NV_E_PATH: return "the parameter file's path is too long";
    case HOST_NV_E_OPEN: return "cannot open the parameter file";
    case HOST_NV_E_NOT_REGULAR: return "the parameter file is not a regular file";
    case HOST_NV_E_SIZE: return "the parameter file has the wrong size";
    case HOST_NV_E_READ: return "the parameter file could not be read whole";
    case HOST_NV_E_WRITE: return "cannot write the parameter file";
    default: return "unknown error code";
    }
}
