/*
 * Measurement markers, prefix cm_mark_. Two empty functions whose entry addresses the QEMU
 * instruction-counting plugin (qemu-plugin/insn_count.c) watches: it counts the instructions
 * executed from entering cm_mark_begin() to entering cm_mark_end(), once per pair, and writes
 * one count per pair. The fixed cost of a back-to-back pair is measured by calling the pair
 * with nothing in between (the benchmark subtracts it). On the host they do nothing.
 */
#ifndef CM_MARKER_H
#define CM_MARKER_H

void cm_mark_begin(void);
void cm_mark_end(void);

#endif /* CM_MARKER_H */
