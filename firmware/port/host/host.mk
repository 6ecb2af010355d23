# Host program rules, included by firmware/Makefile for TARGET=host (its plug-in point):
# builds $(OUT)/cpgwalk-fw from the core (CORE_LIB), the codec (proto/sources.mk), the
# application (app/sources.mk) and the host port (port/host/sources.mk), all with the strict flags.
include $(FW)/proto/sources.mk
include $(FW)/app/sources.mk
include $(FW)/canopen/sources.mk
include $(FW)/port/host/sources.mk

HOST_CFLAGS += -I$(FW)/proto -I$(FW)/port -I$(FW)/app -I$(FW)/canopen -I$(FW)/port/host

PROTO_OBJS := $(patsubst %.c,$(OUT)/obj/proto/%.o,$(PROTO_SRCS))
APP_OBJS   := $(patsubst %.c,$(OUT)/obj/app/%.o,$(APP_SRCS))
CO_OBJS    := $(patsubst %.c,$(OUT)/obj/canopen/%.o,$(CO_SRCS))
HOSTP_OBJS := $(patsubst %.c,$(OUT)/obj/port/host/%.o,$(HOST_SRCS))
FW_BIN     := $(OUT)/cpgwalk-fw

HOST_ALL += $(FW_BIN)

$(FW_BIN): $(HOSTP_OBJS) $(APP_OBJS) $(CO_OBJS) $(PROTO_OBJS) $(CORE_LIB)
	@mkdir -p $(dir $@)
	$(CC) $(HOST_CFLAGS) -o $@.tmp $(HOSTP_OBJS) $(APP_OBJS) $(CO_OBJS) $(PROTO_OBJS) $(CORE_LIB)
	mv $@.tmp $@

-include $(PROTO_OBJS:.o=.d) $(APP_OBJS:.o=.d) $(CO_OBJS:.o=.d) $(HOSTP_OBJS:.o=.d)
