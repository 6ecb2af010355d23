# The controller application (CPG on the CAN bus, through port.h): the single list of sources
# every consumer builds (firmware/Makefile). Needs the core (../core) and the codec (../proto).
# Paths are relative to this directory.
APP_SRCS := ctrl_app.c
APP_HDRS := ctrl_app.h
