# The CANopen master (NMT, SDO client, CiA 402 bring-up, heartbeat consumer; prefix co_): the
# single list of sources every consumer builds. Needs the codec (../proto) and port.h (../port).
# Paths are relative to this directory.
CO_SRCS := co_master.c
CO_HDRS := co_master.h
