"""Builds the guest's initramfs: busybox-static, the kernel modules for 9p + CAN, and tests/guest/init.sh.

The archive is an uncompressed cpio (newc) written here in Python, so no cpio/gzip tool and no root
is needed (device nodes are just header fields). Uncompressed because under software emulation the
kernel unpacks it faster than it inflates gzip. The file name carries a hash of every input, so it is
rebuilt only when the kernel, its modules, busybox or init.sh change.
"""
from __future__ import annotations

import hashlib
import os
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path

from tests.guest.kernel import Kernel

INIT_SCRIPT = Path(__file__).with_name("init.sh")
BUSYBOX_CANDIDATES = ("/bin/busybox", "/usr/bin/busybox")

# What the guest needs, by module name; dependencies are added from modules.dep.
# virtio_mmio: -M microvm has no PCI; can-bcm: python-can's socketcan uses it for cyclic sends.
WANTED_MODULES = (
    "virtio_mmio", "9pnet_virtio", "9p",
    "can", "can-raw", "can-bcm", "vcan",
)
# Bump when the archive layout changes, so old caches are not reused.
LAYOUT_VERSION = "1"


class InitramfsError(RuntimeError):
    """The initramfs cannot be built (missing busybox, module, ...)."""


def find_busybox() -> Path:
    for cand in BUSYBOX_CANDIDATES:
        p = Path(cand)
        if p.is_file() and _is_static_elf(p):
            return p
    raise InitramfsError(
        "no statically linked busybox found (looked at " + ", ".join(BUSYBOX_CANDIDATES)
        + "): apt-get install busybox-static")


def _is_static_elf(path: Path) -> bool:
    """True for an ELF without a PT_INTERP program header (no dynamic loader needed)."""
    data = path.read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 2:  # 64-bit only
        return False
    little = data[5] == 1
    order = "little" if little else "big"
    phoff = int.from_bytes(data[0x20:0x28], order)
    phentsize = int.from_bytes(data[0x36:0x38], order)
    phnum = int.from_bytes(data[0x38:0x3A], order)
    for i in range(phnum):
        off = phoff + i * phentsize
        if int.from_bytes(data[off:off + 4], order) == 3:  # PT_INTERP
            return False
    return True


def resolve_modules(kernel: Kernel, wanted: tuple[str, ...] = WANTED_MODULES) -> list[str]:
    """Module paths (relative to /lib/modules/<ver>/) in load order: dependencies first.

    Names that modules.builtin lists are compiled in and skipped; a name found nowhere is an error.
    """
    dep_file = kernel.modules_dir / "modules.dep"
    if not dep_file.is_file():
        raise InitramfsError(f"{dep_file}: missing (is the kernel's module package installed?)")
    deps: dict[str, list[str]] = {}
    by_name: dict[str, str] = {}
    for line in dep_file.read_text().splitlines():
        if ":" not in line:
            continue
        mod, _, rest = line.partition(":")
        mod = mod.strip()
        deps[mod] = rest.split()
        by_name[_module_name(mod)] = mod
    builtin: set[str] = set()
    bfile = kernel.modules_dir / "modules.builtin"
    if bfile.is_file():
        builtin = {_module_name(x) for x in bfile.read_text().split()}

    order: list[str] = []
    seen: set[str] = set()

    def visit(mod: str, chain: tuple[str, ...]) -> None:
        if mod in seen:
            return
        if mod in chain:
            raise InitramfsError(f"{dep_file}: dependency cycle through {mod}")
        # modules.dep lists all (transitive) deps; visiting them recursively still orders them right
        for d in deps.get(mod, []):
            visit(d, chain + (mod,))
        seen.add(mod)
        order.append(mod)

    for name in wanted:
        key = _module_name(name)
        if key in by_name:
            visit(by_name[key], ())
        elif key in builtin:
            continue
        else:
            raise InitramfsError(
                f"kernel {kernel.release}: module '{name}' is neither in {dep_file} nor built in")
    return order


def _module_name(path: str) -> str:
    """'kernel/net/can/can-raw.ko' -> 'can_raw' (the kernel treats '-' and '_' alike)."""
    base = path.rsplit("/", 1)[-1]
    for suffix in (".ko.xz", ".ko.zst", ".ko.gz", ".ko"):
        if base.endswith(suffix):
            base = base[: -len(suffix)]
            break
    return base.replace("-", "_")


@dataclass(frozen=True)
class _Entry:
    name: str           # path inside the archive, no leading '/'
    mode: int           # full st_mode (type bits + permissions)
    data: bytes = b""
    rdev: tuple[int, int] = (0, 0)


class _CpioWriter:
    """Minimal 'newc' (SVR4, no CRC) writer; deterministic (mtime 0, uid/gid 0)."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []
        self._ino = 1

    def add(self, e: _Entry) -> None:
        name = e.name.encode() + b"\0"
        fields = (self._ino, e.mode, 0, 0, 2 if stat.S_ISDIR(e.mode) else 1, 0, len(e.data),
                  0, 0, e.rdev[0], e.rdev[1], len(name), 0)
        self._ino += 1
        hdr = b"070701" + b"".join(b"%08X" % f for f in fields)
        self._parts += [hdr, name, _pad(len(hdr) + len(name)), e.data, _pad(len(e.data))]

    def finish(self) -> bytes:
        self._ino = 0
        self.add(_Entry("TRAILER!!!", 0))
        blob = b"".join(self._parts)
        return blob + _pad(len(blob), 512)


def _pad(n: int, to: int = 4) -> bytes:
    return b"\0" * ((-n) % to)


def _entries(kernel: Kernel, busybox: Path, modules: list[str]) -> list[_Entry]:
    d = stat.S_IFDIR | 0o755
    out = [_Entry(x, d) for x in ("bin", "dev", "etc", "lib", "lib/modules", "proc", "sys",
                                  "job", "newroot")]
    # the console must exist before /init runs, or PID 1 has no stdin/stdout
    out.append(_Entry("dev/console", stat.S_IFCHR | 0o600, rdev=(5, 1)))
    out.append(_Entry("init", stat.S_IFREG | 0o755, INIT_SCRIPT.read_bytes()))
    out.append(_Entry("bin/busybox", stat.S_IFREG | 0o755, busybox.read_bytes()))
    dirs: set[str] = set()
    for mod in modules:
        parts = mod.split("/")[:-1]
        for i in range(1, len(parts) + 1):
            sub = "/".join(parts[:i])
            if sub not in dirs:
                dirs.add(sub)
                out.append(_Entry(f"lib/modules/{sub}", d))
        out.append(_Entry(f"lib/modules/{mod}", stat.S_IFREG | 0o644,
                          (kernel.modules_dir / mod).read_bytes()))
    out.append(_Entry("etc/guest-modules", stat.S_IFREG | 0o644,
                      "".join(m + "\n" for m in modules).encode()))
    return out


def build_initramfs(kernel: Kernel, out_dir: Path) -> Path:
    """Returns the path of an up-to-date initramfs for `kernel`, building it if its inputs changed."""
    busybox = find_busybox()
    modules = resolve_modules(kernel)
    for m in modules:
        if not m.endswith(".ko"):
            raise InitramfsError(
                f"{kernel.modules_dir / m}: compressed modules are not supported by busybox insmod here")
    entries = _entries(kernel, busybox, modules)
    h = hashlib.sha256(LAYOUT_VERSION.encode())
    for e in entries:
        h.update(f"{e.name}\0{e.mode}\0{e.rdev}\0{len(e.data)}\0".encode())
        h.update(e.data)
    digest = h.hexdigest()[:16]
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"initramfs-{kernel.release}-{digest}.cpio"
    if target.is_file():
        return target
    w = _CpioWriter()
    for e in entries:
        w.add(e)
    blob = w.finish()
    # temp + rename: a concurrent or interrupted build never leaves a partial archive under the name
    fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=".initramfs-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o644)  # mkstemp's 0600 would hide it from other users
            f.write(blob)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    for old in out_dir.glob(f"initramfs-{kernel.release}-*.cpio"):
        if old != target:
            old.unlink(missing_ok=True)
    return target
