"""python -m sim.simspark.server: an installed rcssserver3d, launched for one command in a private
network namespace, killed by PID afterwards.

    python -m sim.simspark.server --check                  # where the server is, or why not (one line)
    python -m sim.simspark.server -- python -m hil run --sim simspark --scenario play
    python -m sim.simspark.server --write-config DIR       # only write the run-time configuration

This project does not build or ship the server; it needs an installed SimSpark 0.3.2 +
rcssserver3d 0.7.3 (tested with that pair; install it following the server's own instructions).
Where it is: the environment variable CPGWALK_RCSSSERVER3D names the install prefix P, else the
`rcssserver3d` found on PATH gives P as its bin/..; P must hold bin/rcssserver3d, lib/simspark,
lib/rcssserver3d, share/simspark/spark.rb and share/rcssserver3d/rcssserver3d.rb.

What a run needs (written into a scratch folder, the install is not touched; `write_config`):
- init scripts: copies of P/share/simspark/*.rb with `$agentSyncMode = true` (the server waits for
  every agent's (syn): runs are repeatable and as fast as the machine), `$threadedAgentControl =
  false` and `$serverMultiThreadedMode = false` (a monitor connection crashes the multi-threaded
  server), `$monitorStep` (s between monitor frames), given by --init-script-prefix;
- pacing off: a copy of P/share/rcssserver3d/rcssserver3d.rb with `$enableRealTimeMode = false`,
  given by --script-path (with --paced the server keeps its real-time pacing).
- LD_LIBRARY_PATH=P/lib/simspark:P/lib/rcssserver3d, SDL_VIDEODRIVER=dummy, HOME = the scratch
  folder (the server copies scripts into ~/.simspark).

Network: the server binds every interface on its agent port (3100) and monitor port (3200) and has
no option to restrict that, so it only ever runs in a private network namespace: the launcher
re-executes itself under `unshare -rn` (an unprivileged user + network namespace with only the
loopback device, which it brings up), then starts the server and the command in it; the command
reaches the server at 127.0.0.1, nothing else can. Each launch is its own namespace, so parallel
launches cannot cross-talk and use the default ports.

Stopping: the server ignores SIGTERM; it is killed with SIGKILL by its PID when the command ends,
fails, times out or the launcher is signalled, and the kernel kills it if the launcher itself dies
(PR_SET_PDEATHSIG). Errors are one line: `sim.simspark.server: error: ...`, exit status 2 (the
command's own status otherwise, 124 after --timeout).
"""
from __future__ import annotations

import argparse
import ctypes
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

__all__ = ["ENV_PREFIX", "TESTED_VERSION", "ServerError", "ServerNotFound", "ServerStartFailed", "Install",
           "find_install", "write_config", "Config", "RcssServer", "in_private_network", "private_network_cmd",
           "bring_up_loopback", "reexec_in_private_network"]

ENV_PREFIX = "CPGWALK_RCSSSERVER3D"
TESTED_VERSION = "0.7.3"
AGENT_PORT = 3100
MONITOR_PORT = 3200
PROG = "sim.simspark.server"
_INSIDE = "CPGWALK_SERVER_NETNS"     # set by the launcher in the namespace it created


class ServerError(RuntimeError):
    """str() is one line."""


class ServerNotFound(ServerError):
    pass


class ServerStartFailed(ServerError):
    pass


# ---------------------------------------------------------------------------------------------- install
@dataclass(frozen=True)
class Install:
    prefix: Path
    how: str                       # how it was found (for messages)

    @property
    def binary(self) -> Path:
        return self.prefix / "bin" / "rcssserver3d"

    @property
    def lib_dirs(self) -> tuple[Path, Path]:
        return self.prefix / "lib" / "simspark", self.prefix / "lib" / "rcssserver3d"

    @property
    def spark_share(self) -> Path:
        return self.prefix / "share" / "simspark"

    @property
    def server_script(self) -> Path:
        return self.prefix / "share" / "rcssserver3d" / "rcssserver3d.rb"

    def describe(self) -> str:
        return f"rcssserver3d at {self.prefix} ({self.how})"


def _check_layout(prefix: Path, how: str) -> Install:
    inst = Install(prefix, how)
    need = [inst.binary, *inst.lib_dirs, inst.spark_share / "spark.rb", inst.server_script]
    missing = [str(p.relative_to(prefix)) for p in need if not p.exists()]
    if missing:
        raise ServerNotFound(f"{prefix} ({how}) is not an rcssserver3d install prefix: missing {', '.join(missing)}")
    if not os.access(inst.binary, os.X_OK):
        raise ServerNotFound(f"{inst.binary} ({how}) is not executable")
    return inst


def find_install(env: dict[str, str] | None = None) -> Install:
    """The installed server: $CPGWALK_RCSSSERVER3D (a prefix), else rcssserver3d on PATH."""
    env = dict(os.environ) if env is None else env
    p = env.get(ENV_PREFIX, "").strip()
    if p:
        return _check_layout(Path(p).expanduser().resolve(), f"${ENV_PREFIX}")
    exe = shutil.which("rcssserver3d", path=env.get("PATH", os.defpath))
    if exe is None:
        raise ServerNotFound(f"no rcssserver3d: set {ENV_PREFIX} to its install prefix or put it on PATH "
                             f"(tested with rcssserver3d {TESTED_VERSION}, see sim/simspark/README.md)")
    return _check_layout(Path(exe).resolve().parent.parent, f"rcssserver3d on PATH: {exe}")


# ---------------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class Config:
    folder: Path          # scratch folder: init/ (init scripts), rcssserver3d.rb, home/, server.log
    init_dir: Path
    script: Path
    home: Path
    log: Path


def _set_var(text: str, name: str, value: str, where: Path) -> str:
    """Replace the one top-level assignment `$name = ...` (the install's own default) by `value`."""
    pat = re.compile(rf"^\${re.escape(name)}\s*=\s*[^\n#;]*;?", re.M)
    hits = pat.findall(text)
    if len(hits) != 1:
        raise ServerError(f"{where}: expected one line '${name} = ...', found {len(hits)} "
                          f"(not the rcssserver3d {TESTED_VERSION} layout?)")
    return pat.sub(f"${name} = {value}", text, count=1)


def write_config(inst: Install, folder: Path, *, sync: bool = True, paced: bool = False,
                 monitor_step: float = 0.04) -> Config:
    """Write the run-time configuration into `folder` (see the module doc); the install is read only."""
    if not (0.02 <= monitor_step <= 10.0):
        raise ValueError(f"monitor_step must be in [0.02, 10] s, got {monitor_step!r}")
    folder = Path(folder)
    init = folder / "init"
    home = folder / "home"
    init.mkdir(parents=True, exist_ok=True)
    home.mkdir(exist_ok=True)
    for rb in sorted(inst.spark_share.glob("*.rb")):
        shutil.copyfile(rb, init / rb.name)
    spark = init / "spark.rb"
    text = spark.read_text()
    text = _set_var(text, "agentSyncMode", "true" if sync else "false", spark)
    text = _set_var(text, "threadedAgentControl", "false", spark)
    text = _set_var(text, "serverMultiThreadedMode", "false", spark)
    text = _set_var(text, "monitorStep", f"{monitor_step:g}", spark)
    spark.write_text(text)
    script = folder / "rcssserver3d.rb"
    stext = _set_var(inst.server_script.read_text(), "enableRealTimeMode", "true" if paced else "false",
                     inst.server_script)
    script.write_text(stext)
    return Config(folder, init, script, home, folder / "server.log")


# ---------------------------------------------------------------------------------------------- network
def in_private_network() -> bool:
    """True when this process's network namespace has no device but loopback (/proc/self/net/dev)."""
    try:
        lines = Path("/proc/self/net/dev").read_text().splitlines()[2:]
    except OSError:
        return False
    names = {ln.split(":", 1)[0].strip() for ln in lines if ":" in ln}
    return names <= {"lo"}


def bring_up_loopback() -> None:
    """`ip link set lo up` without iproute2 (SIOCGIFFLAGS / SIOCSIFFLAGS on lo)."""
    import fcntl
    import socket
    import struct
    siocgifflags, siocsifflags, iff_up = 0x8913, 0x8914, 0x1
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        req = struct.pack("16sH22x", b"lo", 0)
        flags = struct.unpack("16sH22x", fcntl.ioctl(s, siocgifflags, req))[1]
        if not flags & iff_up:
            fcntl.ioctl(s, siocsifflags, struct.pack("16sH22x", b"lo", flags | iff_up))


def private_network_cmd(argv: Sequence[str]) -> list[str]:
    """argv run in a fresh unprivileged user + network namespace (util-linux unshare)."""
    exe = shutil.which("unshare")
    if exe is None:
        raise ServerError("the 'unshare' program (util-linux) is needed to give the server a private network")
    return [exe, "--user", "--map-root-user", "--net", "--", *argv]


def reexec_in_private_network(module: str, argv: Sequence[str]) -> None:
    """Make sure this process runs in a network namespace of its own: if it does not, re-execute
    `python -m module argv` under unshare (same PID: unshare execs); inside, bring up loopback.
    Returns only inside the private namespace; raises ServerError (one line) when that fails."""
    marker = os.environ.get(_INSIDE)
    if marker == str(os.getpid()):
        os.environ.pop(_INSIDE, None)
        try:
            bring_up_loopback()
        except OSError as e:
            raise ServerError("cannot bring up the loopback device in the private network namespace: "
                              f"{e.strerror or e}") from None
        if not in_private_network():
            raise ServerError("unshare did not give a private network namespace")
        return
    if in_private_network():
        bring_up_loopback()
        return
    cmd = private_network_cmd([sys.executable, "-m", module, *argv])
    env = dict(os.environ)
    env[_INSIDE] = str(os.getpid())
    sys.stdout.flush()
    sys.stderr.flush()
    os.execvpe(cmd[0], cmd, env)


def _listening(port: int) -> bool:
    """Something listens on TCP `port` in this namespace (/proc/net/tcp*, no connection made: a
    probe connection to the agent port would create an agent)."""
    for table in ("/proc/self/net/tcp", "/proc/self/net/tcp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            f = row.split()
            if len(f) > 3 and f[3] == "0A" and int(f[1].rsplit(":", 1)[1], 16) == port:
                return True
    return False


def _die_with_parent() -> None:
    """preexec: the kernel sends SIGKILL to the child when the launcher dies (even by SIGKILL)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)      # PR_SET_PDEATHSIG
    except Exception:   # noqa: BLE001 - best effort; the launcher still kills by PID
        pass


# ---------------------------------------------------------------------------------------------- server
class RcssServer:
    """The server process in the CURRENT network namespace (which must be private unless
    `allow_shared_network`). `start()` returns once both ports listen; `stop()` kills it by PID."""

    def __init__(self, inst: Install, folder: Path | None = None, *, agent_port: int = AGENT_PORT,
                 monitor_port: int = MONITOR_PORT, sync: bool = True, paced: bool = False,
                 monitor_step: float = 0.04, startup_timeout: float = 20.0,
                 allow_shared_network: bool = False) -> None:
        for label, port in (("agent_port", agent_port), ("monitor_port", monitor_port)):
            if not 0 < port < 65536:
                raise ValueError(f"{label} must be 1..65535, got {port!r}")
        if agent_port == monitor_port:
            raise ValueError("agent and monitor ports must differ")
        if not 0 < startup_timeout <= 600:
            raise ValueError(f"startup_timeout must be in (0, 600] s, got {startup_timeout!r}")
        self.inst = inst
        self._own_folder = folder is None
        self.folder = Path(tempfile.mkdtemp(prefix="rcssserver3d.")) if folder is None else Path(folder)
        self.agent_port, self.monitor_port = agent_port, monitor_port
        self.sync, self.paced, self.monitor_step = sync, paced, monitor_step
        self.startup_timeout = startup_timeout
        self.allow_shared_network = allow_shared_network
        self.proc: subprocess.Popen[bytes] | None = None
        self.config: Config | None = None
        self.version: str | None = None
        self.killed = False          # stop() sent it SIGKILL (it was still running)

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def start(self) -> "RcssServer":
        if self.proc is not None:
            return self
        if not self.allow_shared_network and not in_private_network():
            raise ServerError("refusing to start rcssserver3d outside a private network namespace (it binds every "
                              f"interface); run through python -m {PROG} -- COMMAND")
        for port in (self.agent_port, self.monitor_port):
            if _listening(port):
                raise ServerStartFailed(f"port {port} is already in use in this network namespace")
        cfg = write_config(self.inst, self.folder, sync=self.sync, paced=self.paced, monitor_step=self.monitor_step)
        self.config = cfg
        env = dict(os.environ)
        env.update(LD_LIBRARY_PATH=os.pathsep.join(str(p) for p in self.inst.lib_dirs),
                   SDL_VIDEODRIVER="dummy", HOME=str(cfg.home))
        cmd = [str(self.inst.binary), "--init-script-prefix", str(cfg.init_dir), "--script-path", str(cfg.script),
               "--agent-port", str(self.agent_port), "--server-port", str(self.monitor_port)]
        with open(cfg.log, "wb") as log:
            self.proc = subprocess.Popen(cmd, cwd=cfg.folder, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                         stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)
        try:
            self._wait_ports()
        except BaseException:
            self.stop()
            raise
        self.version = self._version()
        return self

    def _wait_ports(self) -> None:
        assert self.proc is not None
        deadline = time.monotonic() + self.startup_timeout
        while True:
            rc = self.proc.poll()
            if rc is not None:
                raise ServerStartFailed(f"rcssserver3d exited with status {rc} while starting; "
                                        f"last log line: {self.last_log_line()!r} (log {self.config.log})")
            if _listening(self.agent_port) and _listening(self.monitor_port):
                return
            if time.monotonic() >= deadline:
                raise ServerStartFailed(f"rcssserver3d did not listen on ports {self.agent_port} and "
                                        f"{self.monitor_port} within {self.startup_timeout:g} s "
                                        f"(log {self.config.log})")
            time.sleep(0.02)

    def last_log_line(self) -> str:
        try:
            lines = [ln for ln in self.config.log.read_text(errors="replace").splitlines() if ln.strip()]
        except (OSError, AttributeError):
            return ""
        return lines[-1][:200] if lines else ""

    def _version(self) -> str | None:
        try:
            m = re.search(r"monolithic simulator (\S+)", self.config.log.read_text(errors="replace"))
        except OSError:
            return None
        return m.group(1) if m else None

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> int | None:
        """SIGKILL by PID (it ignores SIGTERM) and reap; returns its exit status (None: never started)."""
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            try:
                os.kill(p.pid, signal.SIGKILL)
                self.killed = True
            except ProcessLookupError:
                pass
        try:
            return p.wait(timeout=10)
        except subprocess.TimeoutExpired:   # a process in uninterruptible sleep: say so, do not hang
            print(f"{PROG}: warning: rcssserver3d pid {p.pid} not reaped 10 s after SIGKILL", file=sys.stderr)
            return None

    def close(self) -> None:
        """stop(), then remove the scratch folder when it is ours."""
        self.stop()
        if self._own_folder:
            shutil.rmtree(self.folder, ignore_errors=True)

    def __enter__(self) -> "RcssServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=f"python -m {PROG}", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", nargs=argparse.REMAINDER,
                    help="the command to run with the server (after --); it reaches it at 127.0.0.1")
    ap.add_argument("--check", action="store_true", help="say where the server is (or why not) and exit")
    ap.add_argument("--write-config", type=Path, metavar="DIR", help="write the run-time configuration into DIR and exit")
    ap.add_argument("--agent-port", type=int, default=AGENT_PORT, help=f"agent port (default {AGENT_PORT})")
    ap.add_argument("--monitor-port", type=int, default=MONITOR_PORT, help=f"monitor port (default {MONITOR_PORT})")
    ap.add_argument("--monitor-step", type=float, default=0.04,
                    help="simulated s between monitor frames (default 0.04, the server's; 0.02: every cycle)")
    ap.add_argument("--realtime", action="store_true",
                    help="the server's real-time mode instead of sync mode (it steps every 20 ms whatever the agent does)")
    ap.add_argument("--paced", action="store_true", help="keep the server's real-time pacing (default: off, as fast as it can)")
    ap.add_argument("--startup-timeout", type=float, default=20.0, help="s for the server to listen (default 20)")
    ap.add_argument("--timeout", type=float, default=None, help="kill the command (and the server) after this many s")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder (server.log, scripts) and say where")
    return ap


def _err(msg: str) -> int:
    print(f"{PROG}: error: {msg}", file=sys.stderr, flush=True)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    cmd = list(args.command)
    if cmd and cmd[0] == "--":
        cmd = cmd[1:]
    try:
        inst = find_install()
    except ServerNotFound as e:
        return _err(str(e))
    if args.check:
        print(f"{PROG}: {inst.describe()}")
        return 0
    if args.write_config is not None:
        try:
            cfg = write_config(inst, args.write_config, sync=not args.realtime, paced=args.paced,
                               monitor_step=args.monitor_step)
        except (ServerError, ValueError, OSError) as e:
            return _err(str(e))
        print(f"{PROG}: wrote {cfg.init_dir}/spark.rb (and the other init scripts) and {cfg.script}; run "
              f"{inst.binary} --init-script-prefix {cfg.init_dir} --script-path {cfg.script} with "
              f"LD_LIBRARY_PATH={os.pathsep.join(map(str, inst.lib_dirs))} SDL_VIDEODRIVER=dummy HOME={cfg.home}")
        return 0
    if not cmd:
        return _err("no command given (python -m sim.simspark.server -- COMMAND ...), or --check")
    if args.timeout is not None and not 0 < args.timeout <= 7 * 86400:
        return _err(f"--timeout must be in (0, 604800] s, got {args.timeout}")
    try:
        # a namespace of our own: re-execute under unshare unless already in one (a fresh one per launch)
        if os.environ.get(_INSIDE) != str(os.getpid()):
            os.environ.pop(_INSIDE, None)
            cmd_ = private_network_cmd([sys.executable, "-m", PROG, *(argv if argv is not None else sys.argv[1:])])
            env = dict(os.environ)
            env[_INSIDE] = str(os.getpid())
            sys.stdout.flush()
            os.execvpe(cmd_[0], cmd_, env)
        reexec_in_private_network(PROG, [])
    except ServerError as e:
        return _err(str(e))
    return _run_inside(inst, args, cmd)


def _run_inside(inst: Install, args: argparse.Namespace, cmd: list[str]) -> int:
    srv = RcssServer(inst, agent_port=args.agent_port, monitor_port=args.monitor_port, sync=not args.realtime,
                     paced=args.paced, monitor_step=args.monitor_step, startup_timeout=args.startup_timeout)
    child: subprocess.Popen[bytes] | None = None
    stop = {"sig": 0}

    def on_signal(signum: int, _frame: object) -> None:
        stop["sig"] = signum
        raise KeyboardInterrupt

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
    rc = 2
    failed_start = False
    try:
        try:
            srv.start()
        except (ServerError, ValueError, OSError) as e:
            failed_start = True     # keep the folder: the message names the log in it
            return _err(str(e))
        ver = srv.version or "unknown version"
        note = "" if srv.version == TESTED_VERSION else f" (tested with {TESTED_VERSION})"
        print(f"{PROG}: rcssserver3d {ver}{note} pid {srv.pid}, {'sync' if srv.sync else 'real-time'} mode, "
              f"{'paced' if srv.paced else 'unpaced'}, agents 127.0.0.1:{srv.agent_port}, monitor "
              f"127.0.0.1:{srv.monitor_port}, private network; log {srv.config.log}", file=sys.stderr, flush=True)
        env = dict(os.environ)
        env.update(CPGWALK_SERVER_PID=str(srv.pid), CPGWALK_SERVER_AGENT_PORT=str(srv.agent_port),
                   CPGWALK_SERVER_MONITOR_PORT=str(srv.monitor_port))
        try:
            child = subprocess.Popen(cmd, env=env, preexec_fn=_die_with_parent)
        except OSError as e:
            return _err(f"cannot run {cmd[0]!r}: {e.strerror or e}")
        try:
            rc = child.wait(timeout=args.timeout)
        except subprocess.TimeoutExpired:
            print(f"{PROG}: error: the command did not end within --timeout {args.timeout:g} s; killed",
                  file=sys.stderr, flush=True)
            rc = 124
        if srv.proc is not None and srv.proc.poll() is not None and rc == 0:
            print(f"{PROG}: warning: rcssserver3d exited by itself (status {srv.proc.returncode}) before the "
                  f"command ended; last log line: {srv.last_log_line()!r}", file=sys.stderr)
    except KeyboardInterrupt:
        rc = 128 + (stop["sig"] or signal.SIGINT)
    finally:
        if child is not None and child.poll() is None:
            try:
                child.terminate()
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait(timeout=5)
            except ProcessLookupError:
                pass
        srv.stop()
        for s, h in old.items():
            signal.signal(s, h)
        if args.keep:
            print(f"{PROG}: kept {srv.folder}", file=sys.stderr)
        elif srv._own_folder and not failed_start:
            shutil.rmtree(srv.folder, ignore_errors=True)
        if srv.killed and not failed_start:
            print(f"{PROG}: rcssserver3d pid {srv.pid} killed", file=sys.stderr, flush=True)
    return rc


if __name__ == "__main__":
    sys.exit(main())
