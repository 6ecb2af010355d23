# Cortex-M cross builds of the controller (issue 6). Included by firmware/Makefile for
# TARGET=cortex-m4f|cortex-m0; also usable on its own:
#     make -C firmware -f port/cortex-m/cortex-m.mk TARGET=cortex-m0
# Builds from the same CORE_SRCS (firmware/core/sources.mk) as the host, into
# build/firmware/<TARGET>/. Every variable and target here is prefixed cm- / CM_ so that it
# cannot collide with the including Makefile.
#
# Images (all with the vector table at 0, .data copied, .bss zeroed, no heap):
#   controller.elf         the board firmware: core + proto + app + board/ (real-time main loop);
#                          builds and links, its size and stack are the `make bench` figures
#   controller_qemu.elf    the same with a stand-in CAN peripheral: a QEMU smoke run of the loop
#   golden_<N>j.elf        the fixed-point CPG on the recorded teacher sequence of N joints; trace
#                          through semihosting, checks itself against the host run (exit status)
#   app_6j.elf             the whole application on recorded CAN frames, checks itself likewise
#   double_<N>j.elf        benchmark only: the same CPG tick in double precision (bench/)
#   hdg_bench.elf          benchmark only: hdg_tick() (the heading reflex) between markers (bench/)
#   selftest.elf           start-up/semihosting/fault/marker/multiply self-test, no controller
# Host side (target independent, under build/firmware/):
#   golden-host/           the golden runners, the double runners and the frame recorder built for
#                          the host from the same sources
#   golden-vectors/        recorded inputs as C arrays, the host runs' traces and expected results
#   qemu-plugin/libinsncount.so   the QEMU TCG instruction-counting plugin

CM_DIR  := $(abspath $(patsubst %/,%,$(dir $(lastword $(MAKEFILE_LIST)))))
CM_FW   := $(abspath $(CM_DIR)/../..)
CM_ROOT := $(abspath $(CM_FW)/..)
CM_CORE := $(CM_FW)/core
CM_PROTO := $(CM_FW)/proto
CM_APP  := $(CM_FW)/app
CM_CO   := $(CM_FW)/canopen
include $(CM_CORE)/sources.mk
include $(CM_PROTO)/sources.mk
include $(CM_APP)/sources.mk
include $(CM_CO)/sources.mk

ifeq ($(TARGET),cortex-m4f)
  # -mfpu=fpv4-sp-d16: the M4F FPU is single precision only, so double is soft-float here too.
  CM_ARCH   := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
  CM_DEFS   := -DCM_HAS_FPU=1
  CM_LD     := $(CM_DIR)/ld/mps2-an386.ld
  CM_CORE_HZ := 25000000
else ifeq ($(TARGET),cortex-m0)
  CM_ARCH   := -mcpu=cortex-m0 -mthumb -mfloat-abi=soft
  CM_DEFS   :=
  CM_LD     := $(CM_DIR)/ld/microbit.ld
  CM_CORE_HZ := 16000000
  # armv6m_lmul.S replaces libgcc's generic 64-bit multiply (half the M0's instructions per
  # tick); CM_FAST_LMUL=0 links libgcc's instead (for comparison).
  CM_FAST_LMUL ?= 1
else
  $(error cortex-m.mk: TARGET must be cortex-m4f or cortex-m0, not '$(TARGET)')
endif

CM_PREFIX   ?= arm-none-eabi-
CM_CC       := $(CM_PREFIX)gcc
CM_NM       := $(CM_PREFIX)nm
CM_SIZE     := $(CM_PREFIX)size
CM_HOSTCC   ?= cc

CM_OUT      := $(CM_ROOT)/build/firmware/$(TARGET)
CM_HOSTOUT  := $(CM_ROOT)/build/firmware/golden-host
CM_VECOUT   := $(CM_ROOT)/build/firmware/golden-vectors
CM_PLUGOUT  := $(CM_ROOT)/build/firmware/qemu-plugin

# Per-function stack limit: -Wstack-usage makes any function with a bigger (or unbounded,
# e.g. VLA/alloca) frame a build error: a quarter of the M0's 2 KiB stack for one frame. The
# whole-program bound from the call graph (tests/cross/stack.py) is checked against the linker
# script's stack size by tests/cross/test_images.py.
CM_STACK_LIMIT ?= 1024
# Joint counts of the golden/benchmark images.
CM_JOINTS      ?= 6 22
# Word painted over the stack at reset (cm_runtime.h has the same value).
CM_STACK_PAINT := 0xC5A5F00D

CM_WARN   := -std=c99 -Wall -Wextra -Wpedantic -Wconversion -Werror
CM_CFLAGS := $(CM_ARCH) $(CM_WARN) -O2 -g -ffunction-sections -fdata-sections -fno-common \
             -fno-unwind-tables -fno-asynchronous-unwind-tables \
             -fstack-usage -Wstack-usage=$(CM_STACK_LIMIT) $(CM_DEFS) -DCM_NUM_IRQ=32
CM_ASFLAGS := $(CM_ARCH) $(CM_DEFS) -DCM_NUM_IRQ=32 -DCM_STACK_PAINT=$(CM_STACK_PAINT) -g
# -nostartfiles: our startup.S instead of crt0; libc only for mem* (a malloc would fail to link:
# the linker script provides no heap and nothing provides _sbrk).
CM_LDFLAGS := $(CM_ARCH) -nostartfiles -Wl,--gc-sections -Wl,-L,$(CM_DIR)/ld -T $(CM_LD) \
              -Wl,--no-warn-rwx-segments
CM_LDLIBS  := -Wl,--start-group -lc -lgcc -Wl,--end-group

CM_INC     := -I$(CM_DIR) -I$(CM_CORE)
CM_RT_SRCS := $(CM_DIR)/semihost.c $(CM_DIR)/cm_runtime_semihost.c $(CM_DIR)/cm_runtime.c $(CM_DIR)/cm_marker.c
CM_RT_OBJS := $(patsubst $(CM_DIR)/%.c,$(CM_OUT)/obj/port/%.o,$(CM_RT_SRCS)) $(CM_OUT)/obj/port/startup.o
# Run-time helpers every image links (the startup code, and on the M0 the 64-bit multiply).
CM_BASE_OBJS := $(CM_OUT)/obj/port/startup.o
ifeq ($(CM_FAST_LMUL),1)
  CM_RT_OBJS   += $(CM_OUT)/obj/port/armv6m_lmul.o
  CM_BASE_OBJS += $(CM_OUT)/obj/port/armv6m_lmul.o
endif
CM_CORE_OBJS := $(patsubst %.c,$(CM_OUT)/obj/core/%.o,$(CORE_SRCS))

CM_GOLDEN_IO_OBJS := $(CM_OUT)/obj/golden/golden_trace.o $(CM_OUT)/obj/golden/golden_io_semihost.o
CM_GOLDEN_OBJS := $(CM_OUT)/obj/golden/golden_runner.o $(CM_GOLDEN_IO_OBJS)
CM_DOUBLE_OBJS := $(CM_OUT)/obj/bench/double_runner.o $(CM_OUT)/obj/bench/cpg_double.o $(CM_GOLDEN_IO_OBJS)
# The controller firmware: core + protocol + application + the board port (board/).
CM_PROTO_OBJS := $(patsubst %.c,$(CM_OUT)/obj/proto/%.o,$(PROTO_SRCS))
CM_APP_OBJS   := $(patsubst %.c,$(CM_OUT)/obj/app/%.o,$(APP_SRCS))
CM_CO_OBJS    := $(patsubst %.c,$(CM_OUT)/obj/canopen/%.o,$(CO_SRCS))
CM_BOARD_OBJS := $(patsubst $(CM_DIR)/board/%.c,$(CM_OUT)/obj/board/%.o,$(wildcard $(CM_DIR)/board/*.c))
CM_APP_INC    := -I$(CM_PROTO) -I$(CM_APP) -I$(CM_CO) -I$(CM_FW)/port -I$(CM_DIR)/board
CM_ELFS := $(CM_OUT)/controller.elf $(CM_OUT)/controller_qemu.elf $(CM_OUT)/app_6j.elf $(CM_OUT)/selftest.elf \
           $(CM_OUT)/hdg_bench.elf $(foreach n,$(CM_JOINTS),$(CM_OUT)/golden_$(n)j.elf $(CM_OUT)/double_$(n)j.elf)
CM_HOST_GOLDEN := $(foreach n,$(CM_JOINTS),$(CM_HOSTOUT)/golden_$(n)j $(CM_HOSTOUT)/double_$(n)j) \
                  $(CM_HOSTOUT)/app_record $(CM_HOSTOUT)/app_6j

# Python of the project (.venv, made by .ci/bootstrap.sh): the teacher generator needs numpy.
CM_PY ?= $(CM_ROOT)/.venv/bin/python
# Recorded input sequences: teacher ticks (learning) and free-running ticks per joint count.
# 6 joints: 120 s of teacher (the core's acceptance run switches the teacher off within 120 s),
# then 30 s free; 22 joints: 50 s + 10 s (the micro:bit's 256 KiB flash holds 2 bytes a sample).
CM_LEARN_6  ?= 6000
CM_FREE_6   ?= 1500
CM_LEARN_22 ?= 2500
CM_FREE_22  ?= 500

.PHONY: cm-all cm-selftest cm-plugin cm-host-golden cm-clean
cm-selftest: $(CM_OUT)/selftest.elf cm-plugin
cm-all: $(CM_ELFS) cm-plugin cm-host-golden
	@$(CM_SIZE) $(CM_ELFS)

# ---- objects -------------------------------------------------------------------------------
# The controller core is integer only; -mgeneral-regs-only also keeps GCC from using the M4F's
# VFP registers to move 64-bit data (it does at -O2 with the hard-float ABI), so the controller
# never needs the FPU context (no lazy FP stacking when it runs in an interrupt or an RTOS task).
$(CM_OUT)/obj/core/%.o: $(CM_CORE)/%.c $(addprefix $(CM_CORE)/,$(CORE_HDRS))
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) -mgeneral-regs-only $(CM_INC) -c $< -o $@

# The protocol codec and the application are integer-only too (same flags as the core).
$(CM_OUT)/obj/proto/%.o: $(CM_PROTO)/%.c $(addprefix $(CM_PROTO)/,$(PROTO_HDRS))
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) -mgeneral-regs-only $(CM_INC) $(CM_APP_INC) -c $< -o $@

$(CM_OUT)/obj/app/%.o: $(CM_APP)/%.c $(addprefix $(CM_APP)/,$(APP_HDRS)) $(addprefix $(CM_PROTO)/,$(PROTO_HDRS)) \
                       $(addprefix $(CM_CORE)/,$(CORE_HDRS)) $(CM_FW)/port/port.h
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) -mgeneral-regs-only $(CM_INC) $(CM_APP_INC) -c $< -o $@

$(CM_OUT)/obj/canopen/%.o: $(CM_CO)/%.c $(addprefix $(CM_CO)/,$(CO_HDRS)) $(addprefix $(CM_PROTO)/,$(PROTO_HDRS)) \
                           $(CM_FW)/port/port.h
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) -mgeneral-regs-only $(CM_INC) $(CM_APP_INC) -c $< -o $@

$(CM_OUT)/obj/board/%.o: $(CM_DIR)/board/%.c $(wildcard $(CM_DIR)/board/*.h $(CM_DIR)/*.h) $(CM_FW)/port/port.h \
                         $(addprefix $(CM_APP)/,$(APP_HDRS)) $(addprefix $(CM_CORE)/,$(CORE_HDRS))
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) -mgeneral-regs-only -DCM_CORE_HZ=$(CM_CORE_HZ)u $(CM_INC) $(CM_APP_INC) -c $< -o $@

$(CM_OUT)/controller.elf: $(CM_CORE_OBJS) $(CM_PROTO_OBJS) $(CM_APP_OBJS) $(CM_CO_OBJS) $(CM_BOARD_OBJS) $(CM_BASE_OBJS) \
                          $(CM_OUT)/obj/port/cm_runtime.o $(CM_LD) $(CM_DIR)/ld/cortex-m-sections.ld
	$(cm_link)

# The same firmware under QEMU, with a stand-in for the CAN peripheral (selftest/controller_qemu.c).
CM_BOARD_QEMU_OBJS := $(filter-out %/cm_runtime_board.o,$(CM_BOARD_OBJS))
$(CM_OUT)/obj/selftest/controller_qemu.o: $(CM_DIR)/selftest/controller_qemu.c $(wildcard $(CM_DIR)/board/*.h $(CM_DIR)/*.h)
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) $(CM_INC) $(CM_APP_INC) -I$(CM_DIR)/golden -c $< -o $@

$(CM_OUT)/controller_qemu.elf: $(CM_CORE_OBJS) $(CM_PROTO_OBJS) $(CM_APP_OBJS) $(CM_CO_OBJS) $(CM_BOARD_QEMU_OBJS) \
                               $(CM_OUT)/obj/selftest/controller_qemu.o $(CM_OUT)/obj/golden/golden_trace.o $(CM_RT_OBJS) \
                               $(CM_LD) $(CM_DIR)/ld/cortex-m-sections.ld
	$(cm_link)

$(CM_OUT)/obj/port/%.o: $(CM_DIR)/%.c $(wildcard $(CM_DIR)/*.h)
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) $(CM_INC) -c $< -o $@

$(CM_OUT)/obj/port/%.o: $(CM_DIR)/%.S
	@mkdir -p $(@D)
	$(CM_CC) $(CM_ASFLAGS) -c $< -o $@

# ---- images --------------------------------------------------------------------------------
# Link, then refuse an image that references a heap or (on the M0) a float helper.
define cm_link
	@mkdir -p $(@D)
	$(CM_CC) $(CM_LDFLAGS) -Wl,-Map,$(@:.elf=.map) $(filter %.o,$^) $(CM_EXTRA_LIBS) $(CM_LDLIBS) -o $@.tmp
	@if $(CM_NM) $@.tmp | grep -qwE 'malloc|_malloc_r|free|_free_r|calloc|realloc|_sbrk|sbrk'; then \
	  echo "cortex-m.mk: $@ links a heap function:" >&2; $(CM_NM) $@.tmp | grep -wE 'malloc|free|calloc|realloc|_?sbrk' >&2; \
	  rm -f $@.tmp; exit 1; fi
	@mv $@.tmp $@
endef

$(CM_OUT)/selftest.elf: $(CM_OUT)/obj/selftest/selftest.o $(CM_OUT)/obj/selftest/spin.o $(CM_RT_OBJS) $(CM_LD) $(CM_DIR)/ld/cortex-m-sections.ld
	$(cm_link)

$(CM_OUT)/obj/selftest/%.o: $(CM_DIR)/selftest/%.c $(wildcard $(CM_DIR)/*.h)
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) $(CM_INC) -c $< -o $@

$(CM_OUT)/obj/selftest/%.o: $(CM_DIR)/selftest/%.S
	@mkdir -p $(@D)
	$(CM_CC) $(CM_ASFLAGS) -c $< -o $@

# ---- golden runner -------------------------------------------------------------------------
$(CM_OUT)/obj/golden/%.o: $(CM_DIR)/golden/%.c $(wildcard $(CM_DIR)/golden/*.h $(CM_DIR)/*.h) $(addprefix $(CM_CORE)/,$(CORE_HDRS))
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) $(CM_INC) -I$(CM_DIR)/golden -c $< -o $@

$(CM_OUT)/obj/vectors/%.o: $(CM_VECOUT)/%.c $(CM_DIR)/golden/golden_vectors.h $(CM_DIR)/golden/golden_expected.h
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) $(CM_INC) -I$(CM_DIR)/golden -c $< -o $@

# The image carries the inputs and the host run's expected results (it checks itself).
$(CM_OUT)/golden_%j.elf: $(CM_CORE_OBJS) $(CM_GOLDEN_OBJS) $(CM_OUT)/obj/vectors/vectors_%j.o \
                         $(CM_OUT)/obj/vectors/expected_%j.o $(CM_RT_OBJS) $(CM_LD) $(CM_DIR)/ld/cortex-m-sections.ld
	$(cm_link)

$(CM_VECOUT)/expected_%j.c: $(CM_HOSTOUT)/golden_%j
	$< $(CM_VECOUT)/host_trace_$*j.bin --expected $@ > $(CM_VECOUT)/host_log_$*j.txt

# ---- benchmark only: the same CPG tick in double precision (bench/cpg_double.h) -------------
# -ffp-contract=off: no fused multiply-add anywhere, so host and targets round alike.
CM_DOUBLE_CFLAGS := -ffp-contract=off
$(CM_OUT)/obj/bench/%.o: $(CM_DIR)/bench/%.c $(wildcard $(CM_DIR)/bench/*.h $(CM_DIR)/golden/*.h) $(addprefix $(CM_CORE)/,$(CORE_HDRS))
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) $(CM_DOUBLE_CFLAGS) $(CM_INC) -I$(CM_DIR)/golden -I$(CM_DIR)/bench -c $< -o $@

$(CM_OUT)/double_%j.elf: CM_EXTRA_LIBS := -lm
$(CM_OUT)/double_%j.elf: $(CM_DOUBLE_OBJS) $(CM_OUT)/obj/vectors/vectors_%j.o $(CM_RT_OBJS) $(CM_LD) $(CM_DIR)/ld/cortex-m-sections.ld
	$(cm_link)

# benchmark only: instructions per hdg_tick() of the heading reflex (bench/hdg_runner.c)
$(CM_OUT)/hdg_bench.elf: $(CM_CORE_OBJS) $(CM_OUT)/obj/bench/hdg_runner.o $(CM_RT_OBJS) $(CM_LD) $(CM_DIR)/ld/cortex-m-sections.ld
	$(cm_link)

$(CM_HOSTOUT)/double_%j: $(CM_DIR)/bench/double_runner.c $(CM_DIR)/bench/cpg_double.c $(CM_DIR)/golden/golden_trace.c \
                         $(CM_DIR)/golden/golden_io_host.c $(wildcard $(CM_DIR)/bench/*.h $(CM_DIR)/golden/*.h) $(CM_VECOUT)/vectors_%j.c
	@mkdir -p $(@D)
	$(CM_HOSTCC) $(CM_HOST_CFLAGS) $(CM_DOUBLE_CFLAGS) -I$(CM_CORE) -I$(CM_DIR)/golden -I$(CM_DIR)/bench $(filter %.c,$^) -lm -o $@.tmp
	@mv $@.tmp $@

# ---- application-level golden run: recorded CAN frames through firmware/app (golden/app_golden.h)
# the CPG locks onto the recorded teacher at tick 1264: free_run must come after that
CM_APP_LEARN ?= 1300
CM_APP_FREE  ?= 200
CM_HOST_APP_SRCS := $(addprefix $(CM_CORE)/,$(CORE_SRCS)) $(addprefix $(CM_PROTO)/,$(PROTO_SRCS)) \
                    $(addprefix $(CM_APP)/,$(APP_SRCS))
CM_HOST_APP_HDRS := $(addprefix $(CM_CORE)/,$(CORE_HDRS)) $(addprefix $(CM_PROTO)/,$(PROTO_HDRS)) \
                    $(addprefix $(CM_APP)/,$(APP_HDRS)) $(CM_FW)/port/port.h $(wildcard $(CM_DIR)/golden/*.h $(CM_DIR)/board/*.h)
CM_HOST_APP_INC  := -I$(CM_CORE) $(CM_APP_INC) -I$(CM_DIR)/golden

$(CM_HOSTOUT)/app_record: $(CM_HOST_APP_SRCS) $(CM_DIR)/golden/app_record.c $(CM_DIR)/golden/app_golden.c \
                          $(CM_DIR)/golden/golden_trace.c $(CM_VECOUT)/vectors_6j.c $(CM_HOST_APP_HDRS)
	@mkdir -p $(@D)
	$(CM_HOSTCC) $(CM_HOST_CFLAGS) $(CM_HOST_APP_INC) $(filter %.c,$^) -o $@.tmp
	@mv $@.tmp $@

$(CM_VECOUT)/app_frames_6j.c: $(CM_HOSTOUT)/app_record
	$< $@ $(CM_VECOUT)/app_record_tx_6j.bin $(CM_APP_LEARN) $(CM_APP_FREE) > $(CM_VECOUT)/app_record_log_6j.txt

$(CM_HOSTOUT)/app_6j: $(CM_HOST_APP_SRCS) $(CM_DIR)/golden/app_runner.c $(CM_DIR)/golden/app_golden.c \
                      $(CM_DIR)/board/cm_can.c $(CM_DIR)/golden/golden_trace.c $(CM_DIR)/golden/golden_io_host.c \
                      $(CM_DIR)/golden/golden_expected_none.c $(CM_VECOUT)/app_frames_6j.c $(CM_HOST_APP_HDRS)
	@mkdir -p $(@D)
	$(CM_HOSTCC) $(CM_HOST_CFLAGS) $(CM_HOST_APP_INC) $(filter %.c,$^) -o $@.tmp
	@mv $@.tmp $@

$(CM_VECOUT)/expected_app_6j.c: $(CM_HOSTOUT)/app_6j
	$< $(CM_VECOUT)/host_trace_app_6j.bin --expected $@ > $(CM_VECOUT)/host_log_app_6j.txt

$(CM_OUT)/obj/golden/app_%.o: $(CM_DIR)/golden/app_%.c $(CM_HOST_APP_HDRS)
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) $(CM_INC) $(CM_APP_INC) -I$(CM_DIR)/golden -c $< -o $@

$(CM_OUT)/obj/vectors/app_%.o: $(CM_VECOUT)/app_%.c $(CM_HOST_APP_HDRS)
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) $(CM_INC) $(CM_APP_INC) -I$(CM_DIR)/golden -c $< -o $@

$(CM_OUT)/obj/vectors/expected_app_%.o: $(CM_VECOUT)/expected_app_%.c $(CM_DIR)/golden/golden_expected.h
	@mkdir -p $(@D)
	$(CM_CC) $(CM_CFLAGS) $(CM_INC) -I$(CM_DIR)/golden -c $< -o $@

CM_APP_GOLDEN_OBJS := $(CM_OUT)/obj/golden/app_runner.o $(CM_OUT)/obj/golden/app_golden.o $(CM_OUT)/obj/board/cm_can.o \
                      $(CM_GOLDEN_IO_OBJS) $(CM_CORE_OBJS) $(CM_PROTO_OBJS) $(CM_APP_OBJS)
$(CM_OUT)/app_6j.elf: $(CM_APP_GOLDEN_OBJS) $(CM_OUT)/obj/vectors/app_frames_6j.o $(CM_OUT)/obj/vectors/expected_app_6j.o \
                      $(CM_RT_OBJS) $(CM_LD) $(CM_DIR)/ld/cortex-m-sections.ld
	$(cm_link)

# The teacher: the project's synthetic walking teacher, one sample per 20 ms tick.
$(CM_VECOUT)/teacher_walk6.csv: $(wildcard $(CM_ROOT)/teachers/*.py)
	@mkdir -p $(@D)
	cd $(CM_ROOT) && $(CM_PY) -m teachers.make_synthetic --out $@ --dt 0.02 --duration 121

$(CM_VECOUT)/vectors_%j.c: $(CM_VECOUT)/teacher_walk6.csv $(CM_DIR)/tools/gen_vectors.py
	cd $(CM_ROOT) && PYTHONPATH=$(CM_ROOT) $(CM_PY) $(CM_DIR)/tools/gen_vectors.py --teacher $< \
	  --joints $* --learn-ticks $(CM_LEARN_$*) --free-ticks $(CM_FREE_$*) --tick-ms 20 --out $@

# The same runner on the host, from the same CORE_SRCS and the same vectors.
cm-host-golden: $(CM_HOST_GOLDEN)
CM_HOST_CFLAGS := $(CM_WARN) -O2 -g
$(CM_HOSTOUT)/golden_%j: $(addprefix $(CM_CORE)/,$(CORE_SRCS) $(CORE_HDRS)) $(CM_DIR)/golden/golden_runner.c \
                         $(CM_DIR)/golden/golden_trace.c $(CM_DIR)/golden/golden_io_host.c \
                         $(CM_DIR)/golden/golden_expected_none.c $(wildcard $(CM_DIR)/golden/*.h) $(CM_VECOUT)/vectors_%j.c
	@mkdir -p $(@D)
	$(CM_HOSTCC) $(CM_HOST_CFLAGS) -I$(CM_CORE) -I$(CM_DIR)/golden $(filter %.c,$^) -o $@.tmp
	@mv $@.tmp $@

# ---- the QEMU plugin (a host shared object; same for both targets) -----------------------
cm-plugin: $(CM_PLUGOUT)/libinsncount.so

$(CM_PLUGOUT)/libinsncount.so: $(CM_ROOT)/tests/cross/qemu-plugin/insn_count.c $(CM_ROOT)/tests/cross/qemu-plugin/qemu_plugin_api.h
	@mkdir -p $(@D)
	$(CM_HOSTCC) -std=c11 -O2 -Wall -Wextra -Werror -fPIC -shared -I$(CM_ROOT)/tests/cross/qemu-plugin $< -o $@.tmp
	@mv $@.tmp $@

cm-clean:
	rm -rf $(CM_OUT)

# The flags and limits, for the tests that check them (tests/cross/test_images.py).
.PHONY: cm-print-config
cm-print-config:
	@echo "CM_CC=$(CM_CC)"
	@echo "CM_CFLAGS=$(CM_CFLAGS) $(CM_INC)"
	@echo "CM_STACK_LIMIT=$(CM_STACK_LIMIT)"

# Keep the objects (the stack analysis and the tests read them) and the generated sources:
# make would otherwise delete them as intermediate files of the pattern rules.
.SECONDARY: $(CM_VECOUT)/teacher_walk6.csv \
            $(foreach n,$(CM_JOINTS),$(CM_VECOUT)/vectors_$(n)j.c $(CM_VECOUT)/expected_$(n)j.c \
              $(CM_OUT)/obj/vectors/vectors_$(n)j.o $(CM_OUT)/obj/vectors/expected_$(n)j.o) \
            $(CM_CORE_OBJS) $(CM_RT_OBJS) $(CM_GOLDEN_OBJS) $(CM_DOUBLE_OBJS) $(CM_OUT)/obj/bench/hdg_runner.o \
            $(CM_PROTO_OBJS) $(CM_APP_OBJS) $(CM_CO_OBJS) $(CM_BOARD_OBJS) \
            $(CM_VECOUT)/app_frames_6j.c $(CM_VECOUT)/expected_app_6j.c $(CM_OUT)/obj/golden/app_runner.o \
            $(CM_OUT)/obj/golden/app_golden.o $(CM_OUT)/obj/vectors/app_frames_6j.o $(CM_OUT)/obj/vectors/expected_app_6j.o \
            $(CM_OUT)/obj/selftest/selftest.o $(CM_OUT)/obj/selftest/spin.o $(CM_OUT)/obj/selftest/controller_qemu.o
