# The portable controller core: the single list of sources every consumer builds
# (firmware/Makefile for host and cross targets, sim/base/core.py for the cffi module).
# Paths are relative to this directory; consumers prefix them with the directory they include us from.
# CORE_HDRS is every header the sources include (for rebuilds); cpg_internal.h is shared by the
# CPG network's files and is not API.
CORE_SRCS := fix.c cpg_osc.c cpg_pattern.c cpg.c cpg_twolayer.c cpg_perjoint.c cpg_params.c hdg.c
CORE_HDRS := fix.h cpg_osc.h cpg_pattern.h cpg.h cpg_internal.h hdg.h
