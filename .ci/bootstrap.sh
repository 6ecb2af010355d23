#!/usr/bin/env bash
# Installs what cpgwalk needs on a Debian machine, idempotently:
#   1. the Debian packages that are missing (compilers, ODE, Eigen, QEMU, valgrind, ...);
#   2. a .venv from the pinned requirements.txt (rebuilt only when requirements.txt changes);
#   3. the project's ODE (sim/ode/build_ode.sh: Debian's ODE 0.16.2 source with the tree LCP solver,
#      68 s user + 8 s system CPU once, ~40 s on 2 free cores, then cached by its recipe's hash in build/ode/).
# Called by every make target that needs it; safe to run again and again.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(
  build-essential python3-dev python3-venv libffi-dev pkg-config
  libode-dev            # the simulator's physics engine (double precision, 0.16.2 on bookworm)
  curl                  # fetches ODE's source for the project's build (sim/ode/build_ode.sh)
  libeigen3-dev         # the double-precision reference model in tests/
  valgrind              # deterministic instruction counts in make bench
  clang libclang-rt-dev # libFuzzer + ASan/UBSan for tests/fuzz: the runtime (libclang-rt-14-dev on
                        # bookworm, named without the version like clang) is only recommended by
                        # clang's packages, and without it -fsanitize=fuzzer does not link
  gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm   # Cortex-M targets under QEMU
  qemu-system-x86 linux-image-amd64 busybox-static            # a guest kernel with vcan for SocketCAN tests
)

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "bootstrap: installing Debian packages: ${missing[*]}" >&2
  SUDO=""
  if [[ $(id -u) -ne 0 ]]; then
    command -v sudo >/dev/null || { echo "bootstrap: need root or sudo to install: ${missing[*]}" >&2; exit 1; }
    SUDO=sudo
  fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
stamp=.venv/.requirements.sha256
want=$(sha256sum requirements.txt | cut -d' ' -f1)
if [[ ! -x .venv/bin/python || ! -f $stamp || $(cat "$stamp") != "$want" ]]; then
  echo "bootstrap: creating .venv from requirements.txt" >&2
  # the stamp is written last, so an interrupted install is redone from scratch next time
  rm -rf .venv
  "$PY" -m venv .venv
  log=build/bootstrap-pip.log
  mkdir -p build
  if ! .venv/bin/pip install -q --disable-pip-version-check --retries 2 --timeout 20 -r requirements.txt >"$log" 2>&1; then
    tail -n 3 "$log" >&2
    echo "bootstrap: pip could not install requirements.txt (whole output: $log); it needs PyPI once:" \
         "run 'make setup' where the network is reachable, then 'make test' also runs offline" >&2
    exit 1
  fi
  echo "$want" > "$stamp"
fi

# The simulator runs on Debian's libode too (sim/_build.py says so in one line), only slower, so a
# failed ODE build (no network, say) is a warning here, not the end of the setup.
if ! bash sim/ode/build_ode.sh > /dev/null; then
  echo "bootstrap: the project's ODE build failed (above); the simulator will use Debian's libode" >&2
fi
