# cpgwalk firmware build.
#   make -C firmware                     TARGET=host: build/firmware/host/libcpgcore.a
#   make -C firmware TARGET=cortex-m4f   (or cortex-m0): cross builds, rules in port/cortex-m/cortex-m.mk
#   make -C firmware clean
# Every consumer takes the core's sources from core/sources.mk (CORE_SRCS), and every C file is
# compiled with the strict flags of strict.mk (STRICT, their one definition).
#
# Plug-in points:
#   - TARGET other than host: port/cortex-m/cortex-m.mk is included and its `cm-all` is built.
#   - TARGET=host: port/host/host.mk, if present, is included; it may add targets to HOST_ALL
#     and use FW, OUT, STRICT, HOST_CFLAGS, CORE_LIB and the pattern rule for $(OUT)/obj/%.o
#     (any .c under firmware/, compiled with the strict flags).
TARGET ?= host

FW   := $(abspath $(patsubst %/,%,$(dir $(lastword $(MAKEFILE_LIST)))))
ROOT := $(abspath $(FW)/..)
OUT  := $(ROOT)/build/firmware/$(TARGET)

include $(FW)/core/sources.mk

include $(FW)/strict.mk

.PHONY: all clean
all:

ifeq ($(TARGET),host)

HOST_CFLAGS ?= -O2 -g
AR ?= ar
CORE_OBJS := $(patsubst %.c,$(OUT)/obj/core/%.o,$(CORE_SRCS))
CORE_LIB  := $(OUT)/libcpgcore.a
HOST_ALL  := $(CORE_LIB)

$(OUT)/obj/%.o: $(FW)/%.c $(addprefix $(FW)/core/,$(CORE_HDRS))
	@mkdir -p $(dir $@)
	$(CC) $(STRICT) $(HOST_CFLAGS) -I$(FW)/core -MMD -MP -c $< -o $@

$(CORE_LIB): $(CORE_OBJS)
	@mkdir -p $(dir $@)
	rm -f $@.tmp
	$(AR) rcs $@.tmp $^
	mv $@.tmp $@

-include $(FW)/port/host/host.mk
-include $(CORE_OBJS:.o=.d)

all: $(HOST_ALL)

else

CORTEX_MK := $(FW)/port/cortex-m/cortex-m.mk
ifeq ($(wildcard $(CORTEX_MK)),)
$(error TARGET=$(TARGET): cross builds need $(CORTEX_MK), which is missing)
endif
include $(CORTEX_MK)

all: cm-all

endif

clean:
	rm -rf $(ROOT)/build/firmware
