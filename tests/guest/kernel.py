"""Finds the Debian stock kernel the guest boots (/boot/vmlinuz-*-amd64) and its modules."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

BOOT_DIR = Path("/boot")
MODULES_ROOT = Path("/lib/modules")


class KernelNotFound(RuntimeError):
    """No bootable kernel with modules is installed."""


@dataclass(frozen=True)
class Kernel:
    release: str        # e.g. 6.1.0-58-amd64
    image: Path         # /boot/vmlinuz-<release>
    modules_dir: Path   # /lib/modules/<release>


def _version_key(release: str) -> tuple:
    """Sort key for '6.1.0-58-amd64': numbers compare as numbers."""
    return tuple(int(x) if x.isdigit() else x for x in re.split(r"[.\-+~]", release))


def find_kernel(boot_dir: Path = BOOT_DIR, modules_root: Path = MODULES_ROOT) -> Kernel:
    """The newest /boot/vmlinuz-*-amd64 that is readable and has its /lib/modules/<release>."""
    found = []
    for img in boot_dir.glob("vmlinuz-*-amd64"):
        release = img.name[len("vmlinuz-"):]
        mods = modules_root / release
        if img.is_file() and (mods / "modules.dep").is_file():
            found.append(Kernel(release, img, mods))
    if not found:
        raise KernelNotFound(
            f"no {boot_dir}/vmlinuz-*-amd64 with modules under {modules_root}/: "
            "apt-get install linux-image-amd64")
    k = max(found, key=lambda k: _version_key(k.release))
    try:
        with open(k.image, "rb") as f:
            f.read(1)
    except OSError as e:
        raise KernelNotFound(f"{k.image}: not readable ({e.strerror}); the guest needs to read it") from e
    return k


# --- the uncompressed kernel (PVH entry) ---------------------------------------------------------
# A bzImage starts with a real-mode setup, then a decompressor that inflates the kernel; under
# software emulation the decompressor alone takes 1-2 s. QEMU can instead load the ELF vmlinux
# straight through its PVH entry point (CONFIG_PVH), so we inflate the payload once on the host.
XEN_ELFNOTE_PHYS32_ENTRY = 18


def _payload(bz: bytes) -> bytes | None:
    """The compressed kernel inside a bzImage (boot protocol >= 2.08: payload_offset/length)."""
    if len(bz) < 0x250 or bz[0x202:0x206] != b"HdrS" or int.from_bytes(bz[0x206:0x208], "little") < 0x208:
        return None
    setup_sects = bz[0x1F1] or 4
    off = (setup_sects + 1) * 512 + int.from_bytes(bz[0x248:0x24C], "little")
    length = int.from_bytes(bz[0x24C:0x250], "little")
    return bz[off:off + length]


def _inflate(blob: bytes) -> bytes | None:
    import bz2
    import gzip
    import lzma
    try:
        if blob[:6] == b"\xfd7zXZ\x00":
            return lzma.LZMADecompressor(format=lzma.FORMAT_XZ).decompress(blob)
        if blob[:2] == b"\x1f\x8b":
            return gzip.GzipFile(fileobj=__import__("io").BytesIO(blob)).read()
        if blob[:3] == b"BZh":
            return bz2.decompress(blob)
        if blob[:3] == b"\x5d\x00\x00":
            return lzma.LZMADecompressor(format=lzma.FORMAT_ALONE).decompress(blob)
    except (OSError, EOFError, lzma.LZMAError, ValueError):
        return None
    return None  # zstd, lz4, lzo: not in the standard library; boot the bzImage instead


def _has_pvh_note(elf: bytes) -> bool:
    """True when a 64-bit little-endian ELF has a Xen PHYS32_ENTRY note (the PVH entry point)."""
    if elf[:4] != b"\x7fELF" or elf[4] != 2 or elf[5] != 1:
        return False
    def u(o: int, n: int) -> int:
        return int.from_bytes(elf[o:o + n], "little")
    phoff, phentsize, phnum = u(0x20, 8), u(0x36, 2), u(0x38, 2)
    for i in range(phnum):
        ph = phoff + i * phentsize
        if u(ph, 4) != 4:  # PT_NOTE
            continue
        pos, end = u(ph + 8, 8), u(ph + 8, 8) + u(ph + 32, 8)
        while pos + 12 <= end:
            namesz, descsz, ntype = u(pos, 4), u(pos + 4, 4), u(pos + 8, 4)
            name = elf[pos + 12:pos + 12 + namesz].rstrip(b"\0")
            if name == b"Xen" and ntype == XEN_ELFNOTE_PHYS32_ENTRY:
                return True
            pos += 12 + ((namesz + 3) & ~3) + ((descsz + 3) & ~3)
    return False


def pvh_image(kernel: Kernel, out_dir: Path) -> Path:
    """Path of an ELF vmlinux with a PVH entry extracted from `kernel.image` (cached in out_dir),
    or kernel.image itself when that is not possible (then QEMU boots the bzImage, just slower)."""
    import hashlib
    import os
    import tempfile
    st = kernel.image.stat()
    key = hashlib.sha256(f"{kernel.image}\0{st.st_size}\0{st.st_mtime_ns}".encode()).hexdigest()[:16]
    target = out_dir / f"vmlinux-{kernel.release}-{key}"
    fallback_marker = out_dir / f"vmlinux-{kernel.release}-{key}.unusable"
    if target.is_file():
        return target
    if fallback_marker.exists():
        return kernel.image
    out_dir.mkdir(parents=True, exist_ok=True)
    payload = _payload(kernel.image.read_bytes())
    elf = _inflate(payload) if payload else None
    if elf is None or not _has_pvh_note(elf):
        fallback_marker.touch()
        return kernel.image
    fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=".vmlinux-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o644)  # mkstemp's 0600 would hide it from other users
            f.write(elf)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    for old in out_dir.glob(f"vmlinux-{kernel.release}-*"):
        if old != target and not old.name.endswith(".unusable"):
            old.unlink(missing_ok=True)
    return target
