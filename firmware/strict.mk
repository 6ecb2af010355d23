# The strict C flags, defined once for the firmware's C: firmware/Makefile and
# port/cortex-m/cortex-m.mk include this file, and the tests' C builds read the STRICT line
# (tests/bus/build_util.py strict_flags(); the cffi builders of teachers/ and tests/ are to follow).
STRICT := -std=c99 -Wall -Wextra -Wpedantic -Wconversion -Werror
