# The strict C flags, defined once for the firmware's C: firmware/Makefile and
# port/cortex-m/cortex-m.mk include this file, and the tests' C builds read the STRICT line
# (sim/base/cbuild.py strict_flags(), used by every cffi and test build).
STRICT := -std=c99 -Wall -Wextra -Wpedantic -Wconversion -Werror
