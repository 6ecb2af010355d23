# The Linux host program build/firmware/host/cpgwalk-fw (firmware/Makefile builds it with the core,
# the codec and the application). Paths are relative to this directory.
HOST_SRCS := host_main.c host_bus.c host_nv.c udp_wire.c
HOST_HDRS := host_bus.h host_nv.h udp_wire.h
