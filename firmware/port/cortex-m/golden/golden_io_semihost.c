/* golden_io on Cortex-M under QEMU: the trace goes to a host file through semihosting (relative
 * to QEMU's working directory), the log to the semihosting console. */
#include "golden_io.h"

#include "cm_marker.h"
#include "cm_runtime.h"
#include "golden_runner.h"
#include "golden_trace.h"
#include "semihost.h"

#define GOLDEN_TRACE_FILE "golden_trace.bin"

static int trace_handle = -1;

int golden_io_open(void)
{
    trace_handle = cm_sh_open(GOLDEN_TRACE_FILE, CM_SH_OPEN_WB);
    return trace_handle < 0 ? -1 : 0;
}

int golden_io_write(const void *buf, size_t n)
{
    return n == 0u ? 0 : cm_sh_write(trace_handle, buf, n);
}

int golden_io_close(void)
{
    int rc = cm_sh_close(trace_handle);
    trace_handle = -1;
    return rc == 0 ? 0 : -1;
}

void golden_io_log(const char *line)
{
    cm_sh_write0(line);
}

void golden_io_report(void)
{
    /* The painted stack's high-water mark: what the whole run really used. */
    golden_log_kv("stack_high_water_bytes", (int32_t)cm_stack_high_water());
    golden_log_kv("stack_reserved_bytes", (int32_t)((uintptr_t)__stack_top - (uintptr_t)__stack_limit));
}

int golden_io_perturb(void)
{
    /* QEMU passes `-semihosting-config arg=...` words separated by spaces */
    static char cmd[80];
    if (cm_sh_get_cmdline(cmd, sizeof cmd) != 0) {
        return 0;
    }
    const char *want = "perturb";
    for (const char *p = cmd; *p != '\0'; p++) {
        if (p == cmd || p[-1] == ' ') {
            unsigned i = 0;
            while (want[i] != '\0' && p[i] == want[i]) {
                i++;
            }
            if (want[i] == '\0' && (p[i] == '\0' || p[i] == ' ')) {
                return 1;
            }
        }
    }
    return 0;
}

void golden_io_mark_begin(void)
{
    cm_mark_begin();
}

void golden_io_mark_end(void)
{
    cm_mark_end();
}

int main(void)
{
    return golden_run();
}
