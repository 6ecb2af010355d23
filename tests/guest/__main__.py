"""Run a command in a QEMU guest with a real SocketCAN vcan0.

  python -m tests.guest run [--timeout S] [--venv] [--env K=V] [--rw DIR] -- CMD ARGS...
      prints the command's stdout/stderr as it runs and exits with its exit status;
      124 when the timeout expired (QEMU killed), 125 when the guest itself failed.
  python -m tests.guest build        prepare (or reuse) the kernel image and initramfs; print paths
  python -m tests.guest have-vcan    exit 0 if this kernel has a usable vcan0 without a guest
"""
from __future__ import annotations

import argparse
import sys

from tests.guest.runner import (BUILD_DIR, STATUS_GUEST_ERROR, STATUS_TIMEOUT, GuestError,
                                GuestTimeout, run_in_guest, venv_env)


def _write(stream: str, chunk: bytes) -> None:
    out = sys.stdout.buffer if stream == "stdout" else sys.stderr.buffer
    out.write(chunk)
    out.flush()


def _cmd_run(args: argparse.Namespace) -> int:
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if not cmd:
        print("guest: no command given (usage: python -m tests.guest run [options] -- CMD ARGS...)",
              file=sys.stderr)
        return 2
    env: dict[str, str] = venv_env() if args.venv else {}
    for item in args.env:
        key, sep, value = item.partition("=")
        if not sep or not key:
            print(f"guest: --env {item!r}: expected NAME=VALUE", file=sys.stderr)
            return 2
        env[key] = value
    try:
        res = run_in_guest(cmd, args.timeout, cwd=args.cwd, env=env, rw_dirs=args.rw,
                           memory_mb=args.memory, cpus=args.cpus, text=False, on_output=_write)
    except GuestTimeout as e:
        print(e, file=sys.stderr)
        return STATUS_TIMEOUT
    except (GuestError, ValueError) as e:
        print(e, file=sys.stderr)
        return STATUS_GUEST_ERROR
    except KeyboardInterrupt:
        print("guest: interrupted; QEMU stopped", file=sys.stderr)
        return 130
    if args.show_boot:
        print(f"guest: command started {res.boot_s:.2f} s after QEMU, run took {res.wall_s:.2f} s",
              file=sys.stderr)
    return res.returncode


def _cmd_build(_: argparse.Namespace) -> int:
    from tests.guest.initramfs import build_initramfs
    from tests.guest.kernel import find_kernel, pvh_image
    try:
        k = find_kernel()
        print(f"kernel    {k.release}")
        print(f"image     {pvh_image(k, BUILD_DIR)}")
        print(f"initramfs {build_initramfs(k, BUILD_DIR)}")
    except RuntimeError as e:
        print(f"guest: {e}", file=sys.stderr)
        return STATUS_GUEST_ERROR
    return 0


def _cmd_have_vcan(args: argparse.Namespace) -> int:
    from tests.guest.vcan import have_vcan
    ok = have_vcan(args.iface, create=not args.no_create)
    print(f"{args.iface}: {'available' if ok else 'not available'} in this kernel")
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.guest", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run", help="run CMD in a fresh guest")
    r.add_argument("--timeout", type=float, default=300.0,
                   help="seconds for boot + command (default 300)")
    r.add_argument("--cwd", default=None, help="working directory (default: the current one)")
    r.add_argument("--env", action="append", default=[], metavar="NAME=VALUE",
                   help="set a variable (the host environment is not inherited)")
    r.add_argument("--venv", action="store_true", help="put the repo's .venv/bin first on PATH")
    r.add_argument("--rw", action="append", default=[], metavar="DIR",
                   help="a host dir the guest may write (build/ always is)")
    r.add_argument("--memory", type=int, default=1024, metavar="MB", help="guest RAM (default 1024)")
    r.add_argument("--cpus", type=int, default=2, help="virtual CPUs (default 2)")
    r.add_argument("--show-boot", action="store_true", help="print boot and run times to stderr")
    r.add_argument("cmd", nargs=argparse.REMAINDER, help="-- CMD ARGS...")
    r.set_defaults(func=_cmd_run)
    b = sub.add_parser("build", help="prepare the kernel image and initramfs under build/guest/")
    b.set_defaults(func=_cmd_build)
    h = sub.add_parser("have-vcan", help="exit 0 if this kernel has a usable vcan0")
    h.add_argument("--iface", default="vcan0")
    h.add_argument("--no-create", action="store_true", help="do not try to create it as root")
    h.set_defaults(func=_cmd_have_vcan)
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
