# The CAN protocol codec (cpgwalk.dbc is its description): the single list of sources every
# consumer builds (firmware/Makefile, the cffi test module in tests/fwbus/codec_ffi.py, the fuzzer).
# Paths are relative to this directory.
PROTO_SRCS := proto_codec.c proto_nodes.c
PROTO_HDRS := proto.h proto_frame.h proto_robot.h
