"""Runs one command in a QEMU guest (Debian stock kernel, host / shared read-only, vcan0 up).

Host side of the contract described at the top of tests/guest/init.sh: a per-run job dir is shared
into the guest writable; the guest writes the command's stdout, stderr and exit status into it.
Every wait is bounded; on timeout or failure QEMU is killed by its PID (only it) and the error says
what happened, with the last console lines.
"""
from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from tests.guest.hosttsc import host_tsc_khz
from tests.guest.initramfs import build_initramfs
from tests.guest.kernel import find_kernel, pvh_image

REPO_ROOT = Path(__file__).resolve().parents[2]
BUILD_DIR = REPO_ROOT / "build" / "guest"
QEMU = "qemu-system-x86_64"

# Paths the guest mounts a fresh tmpfs over (see init.sh): host files below them are not visible.
GUEST_TMPFS = ("/tmp", "/run", "/dev/shm")

BASE_ENV = {
    "PATH": "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
    "HOME": "/tmp",            # the root is read-only; /tmp is the guest's writable tmpfs
    "TMPDIR": "/tmp",
    "LANG": "C.UTF-8",
    "TERM": "dumb",
    "USER": "root",
    "LOGNAME": "root",
    "PYTHONDONTWRITEBYTECODE": "1",   # __pycache__ writes would fail on the read-only root anyway
    "CPGWALK_IN_GUEST": "1",
}

# Exit status of the CLI when the guest, not the command, failed (125 like `docker run`) or timed out
# (124 like timeout(1)).
STATUS_GUEST_ERROR = 125
STATUS_TIMEOUT = 124

OutputSink = Callable[[str, bytes], None]


class GuestError(RuntimeError):
    """The guest could not run the command (boot failure, QEMU error, missing kernel, ...)."""

    def __init__(self, message: str, console_tail: str = "", qemu_pid: int | None = None) -> None:
        super().__init__(message)
        self.console_tail = console_tail
        self.qemu_pid = qemu_pid   # the QEMU process that was started (already ended), if any


class GuestTimeout(GuestError):
    """The whole run (boot + command) exceeded its timeout; QEMU was killed."""

    def __init__(self, message: str, console_tail: str, stdout: str | bytes, stderr: str | bytes,
                 command_started: bool, qemu_pid: int | None = None) -> None:
        super().__init__(message, console_tail, qemu_pid)
        self.stdout = stdout
        self.stderr = stderr
        self.command_started = command_started


class GuestResult(subprocess.CompletedProcess):
    """subprocess.CompletedProcess plus what the guest run adds."""

    def __init__(self, args: list[str], returncode: int, stdout: str | bytes, stderr: str | bytes,
                 console: str, boot_s: float, wall_s: float) -> None:
        super().__init__(args, returncode, stdout, stderr)
        self.console = console   # the guest's serial console (kernel messages, init.sh lines)
        self.boot_s = boot_s     # host wall time from QEMU start until the command started
        self.wall_s = wall_s     # host wall time of the whole run
        self.in_guest = True


# Console lines that every microvm boot prints and that say nothing about a failure.
_NOISE = ("PCI: Fatal: No config space access function found",)


def _tail(path: Path, lines: int = 12) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    kept = [x for x in text.strip().splitlines() if not any(n in x for n in _NOISE)]
    return "\n".join(kept[-lines:])


def _one_line(text: str) -> str:
    return " | ".join(x.strip() for x in text.splitlines() if x.strip()) or "(no console output)"


def _short(text: str, limit: int = 160) -> str:
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _under(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip("/") + "/")


def _qemu_command(kernel_image: Path, initrd: Path, job: Path, shares: list[tuple[str, str]],
                  memory_mb: int, cpus: int, tsc_khz: int | None) -> list[str]:
    """microvm: no PCI, no firmware tables to walk beyond a small ACPI set, virtio over MMIO."""
    append = " ".join((
        "console=ttyS0", "panic=-1",
        # CPGWALK_GUEST_VERBOSE=1 keeps the kernel's boot messages on the console (for debugging)
        *(("loglevel=7", "cpgwalk.trace") if os.environ.get("CPGWALK_GUEST_VERBOSE") else ("quiet",)),
        # fewer probes for hardware the microvm does not have (it has no PCI bus at all)
        "pci=off", "i8042.noaux", "i8042.nomux", "i8042.nopnp", "i8042.dumbkbd", "8250.nr_uarts=1",
        # software emulation: Spectre/Meltdown work-arounds only cost time here
        "mitigations=off", "no_timer_check",
        "cryptomgr.notests",     # the crypto self-tests are the slowest initcall (~0.25 s) under TCG
        "random.trust_cpu=on",   # TCG's -cpu max has RDRAND: no early wait for entropy
        # TCG gives every vCPU the host's TSC: it is synchronised, and its rate is measured on the
        # host (hosttsc.py) because calibrating it against the emulated PIT fails under load
        "tsc=reliable",
    ) + ((f"tsc_early_khz={tsc_khz}",) if tsc_khz else ())
      # CPGWALK_GUEST_APPEND: extra kernel parameters, e.g. initcall_debug when profiling the boot
      + tuple(os.environ.get("CPGWALK_GUEST_APPEND", "").split()))
    cmd = [
        # pit/pic on: with TCG, microvm's 'auto' leaves the PIT out, and the kernel needs a timer
        QEMU, "-M", "microvm,x-option-roms=off,isa-serial=on,rtc=on,acpi=on,pit=on,pic=on",
        "-accel", "tcg", "-cpu", "max", "-m", str(memory_mb), "-smp", str(cpus),
        "-nodefaults", "-no-user-config", "-display", "none", "-monitor", "none",
        "-nic", "none",           # no network device at all: the guest only talks via 9p and serial
        "-serial", f"file:{job / 'console.log'}",
        "-no-reboot",             # a guest reboot (panic=-1) ends QEMU instead of looping
        "-kernel", str(kernel_image), "-initrd", str(initrd), "-append", append,
    ]
    fsdevs = [("hostroot", "/", True), ("job", str(job), False)]
    fsdevs += [(tag, path, tag.startswith("ro")) for tag, path in shares]
    for i, (tag, path, ro) in enumerate(fsdevs):
        opts = f"local,id=fs{i},path={path},security_model=none,multidevs=remap"
        if ro:
            opts += ",readonly=on"
        cmd += ["-fsdev", opts, "-device", f"virtio-9p-device,fsdev=fs{i},mount_tag={tag}"]
    return cmd


def _shares(dirs: Sequence[str], prefix: str, what: str, create: bool) -> list[tuple[str, str]]:
    """(tag, real path) for each dir not covered by another; tags prefix0, prefix1, ... by path."""
    kept: list[str] = []
    for d in dirs:
        real = os.path.realpath(d)
        if real == "/" or any(_under(real, s) for s in kept):
            continue
        if create:
            os.makedirs(real, exist_ok=True)
        _check_qemu_path(real, what)
        # a dir already covered by a later, wider share is replaced by that share
        kept = [s for s in kept if not _under(s, real)]
        kept.append(real)
    return [(f"{prefix}{i}", s) for i, s in enumerate(sorted(kept))]


def _check_qemu_path(path: str, what: str) -> None:
    # QEMU's -fsdev option syntax treats ',' specially; refuse rather than mis-parse.
    if "," in path:
        raise GuestError(f"guest: {what} {path!r} contains ',' which QEMU's -fsdev cannot take")


JOB_PREFIX = "cpgwalk-guest-"


def _remove_stale_jobs() -> None:
    """Removes job dirs left by runs whose Python process was killed outright (owner PID gone)."""
    for d in Path(tempfile.gettempdir()).glob(JOB_PREFIX + "*"):
        try:
            owner = int((d / "owner.pid").read_text())
        except (OSError, ValueError):
            continue  # not ours, or being created right now
        try:
            os.kill(owner, 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except PermissionError:
            pass  # alive, another user's


def _decode(data: bytes, text: bool) -> str | bytes:
    return data.decode(errors="replace") if text else data


def run_in_guest(cmd: Sequence[str] | str, timeout: float = 120.0, *,
                 cwd: str | os.PathLike | None = None,
                 env: Mapping[str, str] | None = None,
                 rw_dirs: Sequence[str | os.PathLike] = (),
                 text: bool = True, check: bool = False,
                 memory_mb: int = 1024, cpus: int = 2,
                 on_output: OutputSink | None = None) -> GuestResult:
    """Runs `cmd` in a fresh guest and returns its exit status and output, like subprocess.run.

    cmd:     argv list, or a string run by the host's /bin/sh -c.
    timeout: seconds for boot + command together; on expiry QEMU is killed and GuestTimeout raised.
    cwd:     working directory in the guest (default: the caller's); same path as on the host.
    env:     variables added to (and overriding) BASE_ENV; the host environment is not inherited,
             so pass e.g. {"PATH": f"{repo}/.venv/bin:" + BASE_ENV["PATH"]} to get the venv.
    rw_dirs: host dirs the guest may write, at the same paths; <repo>/build is always writable,
             and a cwd under /tmp is shared writable automatically (the guest has its own /tmp);
             a checkout under /tmp is shared in read-only.
    on_output(stream, chunk): called with new stdout/stderr bytes while the command runs.
    Raises GuestError when the guest itself fails; a failing command is just a non-zero returncode.
    """
    t0 = time.monotonic()
    if timeout <= 0:
        raise ValueError(f"run_in_guest: timeout must be > 0 s, got {timeout}")
    argv = ["/bin/sh", "-c", cmd] if isinstance(cmd, str) else [str(a) for a in cmd]
    if not argv:
        raise ValueError("run_in_guest: empty command")
    if shutil.which(QEMU) is None:
        raise GuestError(f"guest: {QEMU} not found: apt-get install qemu-system-x86")
    try:
        kernel = find_kernel()
        initrd = build_initramfs(kernel, BUILD_DIR)
        image = pvh_image(kernel, BUILD_DIR)
    except RuntimeError as e:
        raise GuestError(f"guest: {e}") from e

    work_dir = os.path.realpath(cwd if cwd is not None else os.getcwd())
    if not os.path.isdir(work_dir):
        raise GuestError(f"guest: cwd {work_dir} is not a directory on the host")
    wanted = [str(REPO_ROOT / "build")] + [os.fspath(d) for d in rw_dirs]
    # the guest mounts fresh tmpfs on GUEST_TMPFS: a cwd there must be shared in (writable, as the
    # guest's own /tmp would be), and a checkout there too, but read-only like the rest of the host
    # (a cwd inside the checkout is then as writable as it is anywhere else: only build/)
    repo = os.path.realpath(REPO_ROOT)
    if any(_under(work_dir, t) for t in GUEST_TMPFS) and not _under(work_dir, repo):
        wanted.append(work_dir)
    rw = _shares(wanted, "rw", "writable dir", create=True)
    # the checkout's .venv may be a link to a venv elsewhere (under /tmp too)
    ro_wanted = [d for d in (repo, os.path.realpath(REPO_ROOT / ".venv"))
                 if os.path.isdir(d) and any(_under(d, t) for t in GUEST_TMPFS)
                 and not any(_under(d, s) for _, s in rw)]
    ro = _shares(ro_wanted, "ro", "read-only dir", create=False)
    # mount parents before children (a writable build/ inside a read-only checkout)
    shares = sorted(rw + ro, key=lambda ts: ts[1])

    full_env = dict(BASE_ENV)
    full_env.update(env or {})
    _remove_stale_jobs()
    job = Path(tempfile.mkdtemp(prefix=JOB_PREFIX))
    (job / "owner.pid").write_text(f"{os.getpid()}\n")
    proc: subprocess.Popen | None = None
    try:
        _check_qemu_path(str(job), "job dir")
        # config.sh is sourced by init.sh (which defines `share`); cmd.sh runs in the host root
        config = [f"{'share_ro' if tag.startswith('ro') else 'share'} {tag} {shlex.quote(path)}"
                  for tag, path in shares]
        (job / "config.sh").write_text("".join(line + "\n" for line in config) or ":\n")
        assigns = " ".join(shlex.quote(f"{k}={v}") for k, v in full_env.items())
        (job / "cmd.sh").write_text(
            f"cd {shlex.quote(work_dir)} || exit 125\n"
            f"exec /usr/bin/env -i {assigns} {shlex.join(argv)}\n")
        for name in ("stdout", "stderr"):
            (job / name).touch()
        qemu_cmd = _qemu_command(image, initrd, job, shares, memory_mb, cpus,
                                 host_tsc_khz())
        setpriv = shutil.which("setpriv")
        if setpriv:
            # if this Python process dies without its finally (SIGKILL), the kernel kills QEMU too;
            # setpriv sets PR_SET_PDEATHSIG and execs QEMU, so the PID stays QEMU's own
            qemu_cmd = [setpriv, "--pdeathsig", "KILL", "--", *qemu_cmd]
        with open(job / "qemu.log", "wb") as qlog:
            proc = subprocess.Popen(qemu_cmd, stdin=subprocess.DEVNULL, stdout=qlog,
                                    stderr=subprocess.STDOUT)
        return _wait(proc, job, argv, timeout, t0, text, check, on_output)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        if not os.environ.get("CPGWALK_GUEST_KEEP"):
            shutil.rmtree(job, ignore_errors=True)


def _wait(proc: subprocess.Popen, job: Path, argv: list[str], timeout: float, t0: float,
          text: bool, check: bool, on_output: OutputSink | None) -> GuestResult:
    deadline = t0 + timeout
    offsets = {"stdout": 0, "stderr": 0}
    boot_s: float | None = None
    status_seen_at: float | None = None

    def pump() -> None:
        if on_output is None:
            return
        for name in offsets:
            try:
                with open(job / name, "rb") as f:
                    f.seek(offsets[name])
                    chunk = f.read()
            except OSError:
                continue
            if chunk:
                offsets[name] += len(chunk)
                on_output(name, chunk)

    def console_tail() -> str:
        return _tail(job / "console.log")

    while True:
        now = time.monotonic()
        rc = proc.poll()
        if boot_s is None and (job / "started").exists():
            boot_s = now - t0
        pump()
        if (job / "status").exists():
            if status_seen_at is None:
                status_seen_at = now
            # the guest powers off right after writing the status; give it a moment, then stop it
            if rc is not None or now - status_seen_at > 3.0:
                break
        elif rc is not None:
            fatal = _tail(job / "fatal", 3)
            qlog = _tail(job / "qemu.log", 4)
            if fatal:
                why = f"init failed: {fatal}"
            elif qlog:
                why = f"QEMU exited with status {rc}: {_one_line(qlog)}"
            else:
                why = f"QEMU exited with status {rc} before the command finished"
            raise GuestError(f"guest: {why}; last console lines: {_one_line(console_tail())}",
                             console_tail(), proc.pid)
        if now > deadline:
            started = (job / "started").exists()
            proc.kill()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass  # SIGKILL is pending; the caller's finally retries, nothing else to do
            pump()
            phase = "the command was still running" if started else "the guest had not finished booting"
            out = _decode((job / "stdout").read_bytes(), text)
            err = _decode((job / "stderr").read_bytes(), text)
            raise GuestTimeout(
                f"guest: timeout after {timeout:g} s ({phase}; QEMU killed): {_short(shlex.join(argv))}; "
                f"last console lines: {_one_line(console_tail())}",
                console_tail(), out, err, started, proc.pid)
        time.sleep(0.02)

    pump()
    raw = (job / "status").read_text().strip()
    try:
        returncode = int(raw)
    except ValueError:
        raise GuestError(f"guest: unreadable exit status {raw!r}", console_tail(), proc.pid) from None
    result = GuestResult(argv, returncode,
                         _decode((job / "stdout").read_bytes(), text),
                         _decode((job / "stderr").read_bytes(), text),
                         (job / "console.log").read_text(errors="replace"),
                         boot_s if boot_s is not None else float("nan"), time.monotonic() - t0)
    if check:
        result.check_returncode()
    return result


def venv_env(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """An `env` for run_in_guest with the repo's .venv/bin first on PATH (and VIRTUAL_ENV set)."""
    venv = REPO_ROOT / ".venv"
    env = {"PATH": f"{venv / 'bin'}:{BASE_ENV['PATH']}", "VIRTUAL_ENV": str(venv)}
    env.update(extra or {})
    return env
