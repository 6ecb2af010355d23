"""Run commands in a QEMU guest with a real SocketCAN vcan0 (see tests/guest/README.md).

    from tests.guest import run_in_guest, run_on_vcan, have_vcan, venv_env
    r = run_in_guest([".venv/bin/python", "-m", "hil", "run"], timeout=120, env=venv_env())
"""
from tests.guest.runner import (BASE_ENV, REPO_ROOT, GuestError, GuestResult, GuestTimeout,
                                run_in_guest, venv_env)
from tests.guest.vcan import have_vcan, kernel_has_can, run_on_vcan

__all__ = ["BASE_ENV", "REPO_ROOT", "GuestError", "GuestResult", "GuestTimeout", "have_vcan",
           "kernel_has_can", "run_in_guest", "run_on_vcan", "venv_env"]
