/*
 * What the golden runner needs from the platform, prefix golden_io_. Implemented by
 * golden_io_semihost.c (Cortex-M under QEMU) and golden_io_host.c (the host build), so that the
 * runner itself (golden_runner.c) is the same code on every target.
 */
#ifndef GOLDEN_IO_H
#define GOLDEN_IO_H

#include <stddef.h>
#include <stdint.h>

/* Opens the trace sink; returns 0 or -1. */
int golden_io_open(void);
/* Appends n bytes to the trace; returns 0 or -1. */
int golden_io_write(const void *buf, size_t n);
/* Closes the trace; returns 0 or -1. */
int golden_io_close(void);
/* One line of text for the log (console). */
void golden_io_log(const char *line);
/* Platform figures appended to the summary (e.g. the stack high-water mark); may log nothing. */
void golden_io_report(void);
/* Nonzero when the run was asked to perturb its input (one teacher sample + 1 LSB at tick
 * GOLDEN_PERTURB_TICK), to show that a changed result is detected: "perturb" on the semihosting
 * command line (QEMU `-semihosting-config arg=perturb`) or `--perturb` on the host. */
int golden_io_perturb(void);
/* Measurement markers around the code being counted (no-ops on the host). */
void golden_io_mark_begin(void);
void golden_io_mark_end(void);

#endif /* GOLDEN_IO_H */
