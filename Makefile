# cpgwalk top level. `make demo` and `make test` set up everything they need (see README.md).
TARGET ?= host
PY     := .venv/bin/python
BOOT   := bash .ci/bootstrap.sh

.PHONY: all setup firmware test test-server bench demo clean hil fuzz
all: firmware

setup:
	@$(BOOT)

firmware: setup
	$(MAKE) -C firmware TARGET=$(TARGET)

test: setup
	$(MAKE) -C firmware TARGET=host
	$(PY) -m pytest tests

# the tests against an installed rcssserver3d (CPGWALK_RCSSSERVER3D=prefix, or on PATH): each launches its
# own server in a private network namespace (python -m sim.simspark.server); they skip when it is not found
test-server: setup
	$(MAKE) -C firmware TARGET=host
	$(PY) -m pytest tests/simspark -m server -v

# long random fuzz campaigns, FUZZ_SECONDS per target (all, or FUZZ_TARGETS="a b"); finds are
# written to build/fuzz/finds/<target>/, never into tests/fuzz (tests/fuzz/README.md)
FUZZ_SECONDS ?= 300
FUZZ_TARGETS ?=
fuzz: setup
	$(PY) -m tests.fuzz campaign --seconds $(FUZZ_SECONDS) $(FUZZ_TARGETS)

bench: setup
	$(MAKE) -C firmware TARGET=host
	$(PY) -m tests.bench

demo: setup
	$(MAKE) -C firmware TARGET=host
	$(PY) -m teachers.make_synthetic --out build/teachers/synthetic_walk6.csv
	$(PY) -m teachers.learn build/teachers/synthetic_walk6.csv --out out/demo/offline
	$(PY) -m hil demo --out out/demo --starts 5

# the firmware process and the simulated robot on one CAN bus (vcan0 if the kernel has CAN, else the
# host-local UDP bus), in lockstep: the example gait played through the controller (hil/README.md)
hil: setup
	$(MAKE) -C firmware TARGET=host
	$(PY) -m hil run --scenario play --teacher sim/examples/example_walk6.csv --seconds 10 --out out/hil/play

clean:
	-$(MAKE) -C firmware clean
	rm -rf build out .pytest_cache .hypothesis
