# The portable controller core: the single list of sources every consumer builds
# (firmware/Makefile for host and cross targets, sim/base/core.py for the cffi module).
# Paths are relative to this directory; consumers prefix them with the directory they include us from.
CORE_SRCS := fix.c cpg_osc.c cpg_pattern.c cpg.c hdg.c
CORE_HDRS := fix.h cpg_osc.h cpg_pattern.h cpg.h hdg.h
