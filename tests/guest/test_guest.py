"""Tests of the QEMU guest runner: exit status, streams, timeouts, shared files, vcan0 frames.

Each test that boots a guest costs a few seconds of software emulation; the checks that need no
guest (module order, archive contents) come first.
"""
from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import subprocess
import time

import psutil
import pytest

from tests.guest import (REPO_ROOT, GuestError, GuestTimeout, have_vcan, kernel_has_can,
                         run_in_guest, run_on_vcan, venv_env)
from tests.guest.initramfs import WANTED_MODULES, build_initramfs, resolve_modules
from tests.guest.kernel import KernelNotFound, find_kernel, pvh_image

try:
    KERNEL = find_kernel()
except KernelNotFound as e:  # pragma: no cover - only on machines without linux-image-amd64
    pytest.skip(str(e), allow_module_level=True)
if shutil.which("qemu-system-x86_64") is None:  # pragma: no cover
    pytest.skip("qemu-system-x86_64 missing: apt-get install qemu-system-x86", allow_module_level=True)

BUILD = REPO_ROOT / "build" / "guest"
ARPHRD_CAN = 280  # linux/if_arp.h


def _assert_gone(pid: int | None) -> None:
    assert pid is not None
    # reaped by the runner, so the PID is free (or reused by an unrelated, non-QEMU process)
    if psutil.pid_exists(pid):
        try:
            assert "qemu" not in psutil.Process(pid).name()
        except psutil.NoSuchProcess:
            pass


# --- without a guest ------------------------------------------------------------------------------

def test_modules_come_after_their_dependencies_as_modules_dep_says() -> None:
    order = resolve_modules(KERNEL)
    deps = {}
    for line in (KERNEL.modules_dir / "modules.dep").read_text().splitlines():
        mod, _, rest = line.partition(":")
        deps[mod] = rest.split()
    for i, mod in enumerate(order):
        for d in deps[mod]:
            assert d in order[:i], f"{mod} is loaded before its dependency {d}"
    names = {m.rsplit("/", 1)[-1].removesuffix(".ko").replace("-", "_") for m in order}
    for wanted in WANTED_MODULES:
        assert wanted.replace("-", "_") in names
    assert len(order) == len(set(order))


@pytest.mark.skipif(shutil.which("cpio") is None, reason="cpio tool not installed")
def test_initramfs_is_a_cpio_archive_that_cpio_lists_and_extracts(tmp_path) -> None:
    archive = build_initramfs(KERNEL, BUILD)
    assert build_initramfs(KERNEL, BUILD) == archive  # same inputs: reused, not rebuilt
    # extract all but the device node (mknod needs root); list that one instead
    r = subprocess.run(["cpio", "-idf", "--quiet", "--no-absolute-filenames", "dev/console"],
                       cwd=tmp_path, stdin=archive.open("rb"), capture_output=True, timeout=60)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(["cpio", "-itv", "--quiet", "dev/console"], stdin=archive.open("rb"),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    fields = r.stdout.replace(",", " ").split()
    assert fields[0].startswith("c") and fields[4:6] == ["5", "1"]  # char device 5:1, the console
    assert (tmp_path / "init").read_bytes() == (REPO_ROOT / "tests/guest/init.sh").read_bytes()
    assert os.access(tmp_path / "init", os.X_OK)
    for mod in resolve_modules(KERNEL):
        assert (tmp_path / "lib/modules" / mod).read_bytes() == (KERNEL.modules_dir / mod).read_bytes()
    listed = (tmp_path / "etc/guest-modules").read_text().split()
    assert listed == resolve_modules(KERNEL)


def test_kernel_choice_is_the_newest_with_modules_and_its_absence_is_a_clear_error(tmp_path) -> None:
    boot, mods = tmp_path / "boot", tmp_path / "modules"
    boot.mkdir()
    mods.mkdir()
    with pytest.raises(KernelNotFound, match="apt-get install linux-image-amd64"):
        find_kernel(boot, mods)
    for release, with_modules in (("6.1.0-9-amd64", True), ("6.1.0-10-amd64", True),
                                  ("6.1.0-11-amd64", False)):  # -11 lacks modules: not bootable
        (boot / f"vmlinuz-{release}").write_bytes(b"x")
        if with_modules:
            (mods / release).mkdir()
            (mods / release / "modules.dep").write_text("")
    k = find_kernel(boot, mods)
    assert k.release == "6.1.0-10-amd64"  # 10 > 9 as numbers, not as strings
    assert k.image == boot / "vmlinuz-6.1.0-10-amd64"


def test_pvh_image_is_the_elf_inside_the_bzimage() -> None:
    image = pvh_image(KERNEL, BUILD)
    if image == KERNEL.image:
        pytest.skip("kernel payload not extractable here; the bzImage is booted instead")
    head = image.read_bytes()[:4]
    assert head == b"\x7fELF"
    # the kernel's own version string is in the ELF too
    assert f"Linux version {KERNEL.release}".encode() in image.read_bytes()


def test_have_vcan_is_false_on_a_kernel_without_can() -> None:
    if kernel_has_can():
        pytest.skip("this kernel has CAN; covered by the guest test below")
    assert have_vcan() is False


# --- with a guest ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def true_run():
    return run_in_guest(["true"], timeout=120)


def test_true_exits_zero(true_run) -> None:
    assert true_run.returncode == 0
    assert true_run.stdout == "" and true_run.stderr == ""
    assert 0 < true_run.boot_s <= true_run.wall_s


def test_false_exits_one() -> None:
    assert run_in_guest(["false"], timeout=120).returncode == 1


def test_exit_status_and_streams_are_kept_apart() -> None:
    r = run_in_guest("echo to-out; echo to-err >&2; printf 'x\\0y'; exit 7", timeout=120, text=False)
    assert r.returncode == 7
    assert r.stdout == b"to-out\nx\0y"
    assert r.stderr == b"to-err\n"
    with pytest.raises(subprocess.CalledProcessError):
        r.check_returncode()


def test_missing_program_is_127_as_in_a_shell() -> None:
    r = run_in_guest(["no-such-program-cpgwalk"], timeout=120)
    assert r.returncode == 127
    assert "no-such-program-cpgwalk" in r.stderr


def test_timeout_during_boot_kills_qemu() -> None:
    with pytest.raises(GuestTimeout) as ei:
        run_in_guest(["true"], timeout=0.5)
    assert ei.value.command_started is False
    assert "timeout after 0.5 s" in str(ei.value)
    _assert_gone(ei.value.qemu_pid)


def test_timeout_of_a_running_command_kills_qemu_and_keeps_its_output(true_run) -> None:
    limit = 2 * true_run.wall_s + 8  # long enough to boot on this machine, short of the sleep
    seen: list[bytes] = []
    with pytest.raises(GuestTimeout) as ei:
        run_in_guest("echo started; exec sleep 600", timeout=limit,
                     on_output=lambda stream, chunk: seen.append(chunk))
    assert ei.value.command_started is True
    assert ei.value.stdout == "started\n"
    assert b"".join(seen) == b"started\n"  # streamed while it ran
    _assert_gone(ei.value.qemu_pid)


def test_a_guest_that_cannot_boot_is_an_error_not_a_hang() -> None:
    t0 = time.monotonic()
    with pytest.raises(GuestError) as ei:
        run_in_guest(["true"], timeout=60, memory_mb=40)  # far too little for the kernel
    assert not isinstance(ei.value, GuestTimeout)
    assert time.monotonic() - t0 < 60
    _assert_gone(ei.value.qemu_pid)


def test_a_failing_step_in_init_is_reported_with_its_name(monkeypatch) -> None:
    import tests.guest.runner as runner
    real = runner._qemu_command

    def without_writable_shares(image, initrd, job, shares, *rest):  # the guest will miss rw0
        return real(image, initrd, job, [s for s in shares if s[0].startswith("ro")], *rest)

    monkeypatch.setattr(runner, "_qemu_command", without_writable_shares)
    with pytest.raises(GuestError) as ei:
        run_in_guest(["true"], timeout=120)
    assert "init failed: mount writable share rw0 at " + str(REPO_ROOT / "build") in str(ei.value)
    _assert_gone(ei.value.qemu_pid)


def test_host_files_are_visible_and_only_shared_dirs_writable(tmp_path) -> None:
    work, out = tmp_path / "work", tmp_path / "out"
    work.mkdir()
    token = f"{random.getrandbits(64):016x}"
    (work / "from-host.txt").write_text(token)
    repo_file = REPO_ROOT / "tests" / "guest" / "init.sh"
    want_sha = hashlib.sha256(repo_file.read_bytes()).hexdigest()
    script = (
        "cat from-host.txt; echo; "
        f"sha256sum {repo_file} | cut -d' ' -f1; "
        "echo written-in-guest > from-guest.txt; "
        f"echo also-written > {out}/result.txt; "
        f"if touch {REPO_ROOT}/tests/guest/.cpgwalk-ro-probe 2>/dev/null; then echo RW; else echo RO; fi; "
        "pwd")
    # a cwd under /tmp is shared writable by itself; `out` is passed explicitly
    r = run_in_guest(script, timeout=120, cwd=work, rw_dirs=[out])
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [token, want_sha, "RO", str(work)]
    assert (work / "from-guest.txt").read_text() == "written-in-guest\n"
    assert (out / "result.txt").read_text() == "also-written\n"
    assert not (REPO_ROOT / "tests" / "guest" / ".cpgwalk-ro-probe").exists()


def test_guest_runs_the_stock_kernel_with_vcan0_up_and_a_sane_clock() -> None:
    before = time.time()
    r = run_in_guest("uname -r; cat /sys/class/net/vcan0/type /sys/class/net/vcan0/flags; "
                     "cat /sys/devices/system/clocksource/clocksource0/current_clocksource; "
                     "date +%s.%N", timeout=120)
    after = time.time()
    assert r.returncode == 0, r.stderr
    release, iftype, flags, clocksource, guest_now = r.stdout.split()
    # the guest's wall clock (RTC at boot, then the TSC) reads a time inside the run's window;
    # file times written through the shares must make sense to make and friends
    assert before - 1.0 <= float(guest_now) <= after + 1.0
    # TSC-based ('tsc-early' until the kernel's delayed switch to 'tsc'), not jiffies: time stamps
    # and clock_nanosleep at full resolution
    assert clocksource in ("tsc", "tsc-early")
    assert release == KERNEL.release
    assert int(iftype) == ARPHRD_CAN
    assert int(flags, 16) & 0x1  # IFF_UP


def test_venv_python_with_cffi_runs_in_the_guest() -> None:
    code = ("import json, sys, cffi; from tests.guest import have_vcan, kernel_has_can; "
            "ffi = cffi.FFI(); ffi.cdef('long labs(long);'); libc = ffi.dlopen(None); "
            "print(json.dumps([sys.prefix, libc.labs(-123456789), kernel_has_can(), have_vcan()]))")
    r = run_in_guest(["python", "-c", code], timeout=180, cwd=REPO_ROOT, env=venv_env())
    assert r.returncode == 0, r.stderr
    prefix, absval, has_can, vcan = json.loads(r.stdout)
    assert prefix == str(REPO_ROOT / ".venv")
    assert absval == 123456789
    assert has_can is True and vcan is True


def test_frames_round_trip_on_vcan0_through_python_can_and_raw_sockets() -> None:
    rng = random.Random(20261214)
    frames = [[0x123, False, "0102"], [0x1FFFFFFF, True, ""], [0x000, False, "00" * 8]]
    for _ in range(20):
        ext = rng.random() < 0.5
        can_id = rng.randrange(1 << 29) if ext else rng.randrange(1 << 11)
        frames.append([can_id, ext, rng.randbytes(rng.randrange(9)).hex()])
    r = run_on_vcan(["python", "-m", "tests.guest.vcan_selftest", "--frames", json.dumps(frames)],
                    timeout=180, cwd=REPO_ROOT, env=venv_env())
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["python_can_to_raw"] == frames
    assert got["raw_to_python_can"] == frames


# --- run_on_vcan's native branch (taken on kernels with CAN; forced here) ---------------------------

@pytest.fixture
def native(monkeypatch):
    import tests.guest.vcan as vcan
    monkeypatch.setattr(vcan, "have_vcan", lambda *a, **k: True)
    return vcan.run_on_vcan


def test_native_branch_has_the_same_environment_rules(native, monkeypatch) -> None:
    monkeypatch.setenv("CPGWALK_TEST_LEAK", "from-host")
    r = native('echo "${CPGWALK_TEST_LEAK:-unset} ${CPGWALK_IN_GUEST:-native} $HOME $X"; exit 5',
               timeout=30, env={"X": "given"})
    assert r.in_guest is False
    assert r.returncode == 5
    assert r.stdout.split() == ["unset", "native", "/tmp", "given"]


def test_native_branch_timeout_kills_what_the_command_started(native) -> None:
    with pytest.raises(GuestTimeout) as ei:
        native("sleep 300 & echo $!; wait", timeout=2.0)
    (child,) = [int(x) for x in ei.value.stdout.split()]
    time.sleep(0.2)  # let the kernel deliver the SIGKILL
    try:
        assert psutil.Process(child).status() == psutil.STATUS_ZOMBIE  # dead, not yet reaped
    except psutil.NoSuchProcess:
        pass  # dead and reaped
