"""python -m sim.simspark.server with stand-in installs: finding the server, the generated run-time
configuration, the private network, the failure modes (one-line errors, no stray process).

The stand-in `bin/rcssserver3d` is a small Python program that behaves as told by FAKE_RCSS_MODE:
"die" (exits 3 at once, as a server missing a plugin does), "silent" (never opens its ports),
"listen" (listens on the ports it is given, like the real server on every interface, and ignores
SIGTERM, like the real server). It writes its PID to FAKE_RCSS_PIDFILE, so the tests can check that
no process is left. The real server is tested in test_server_real.py (marker `server`).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from sim.simspark.server import (ENV_PREFIX, ServerError, ServerNotFound, find_install, in_private_network,
                                 write_config, RcssServer)

from tests.simspark.recordings import REPO_ROOT

SPARK_RB = textwrap.dedent("""\
    # a stand-in spark.rb with the variables the launcher sets, as the 0.7.3 file has them
    $agentStep = 0.02
    $agentSyncMode = false
    $threadedAgentControl = true
    $monitorStep = 0.04
    $serverMultiThreadedMode = true
    def sparkSetupServer
      simulationServer.setMultiThreads($serverMultiThreadedMode)
    end
    """)
SERVER_RB = "$recordLogfile = false\n$enableRealTimeMode = true\nif ($enableRealTimeMode)\n  sparkSetupTimer()\nend\n"

FAKE = textwrap.dedent("""\
    #!{python}
    import os, signal, socket, sys, time
    mode = os.environ.get("FAKE_RCSS_MODE", "listen")
    pidfile = os.environ.get("FAKE_RCSS_PIDFILE")
    if pidfile:
        open(pidfile, "w").write(str(os.getpid()))
    print("rcssserver3d (formerly simspark), a monolithic simulator 0.7.3", flush=True)
    if mode == "die":
        print("(Spark) ERROR: cannot load plugin soccer", flush=True)
        sys.exit(3)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)    # as the real server
    socks = []
    if mode == "listen":
        a = sys.argv
        for opt in ("--agent-port", "--server-port"):
            s = socket.socket()
            s.bind(("0.0.0.0", int(a[a.index(opt) + 1])))
            s.listen(4)
            socks.append(s)
    time.sleep(600)
    """)


def make_prefix(root: Path, *, layout: bool = True) -> Path:
    p = root / "prefix"
    (p / "bin").mkdir(parents=True)
    if layout:
        for d in ("lib/simspark", "lib/rcssserver3d", "share/simspark", "share/rcssserver3d"):
            (p / d).mkdir(parents=True)
        (p / "share/simspark/spark.rb").write_text(SPARK_RB)
        (p / "share/simspark/zeitgeist.rb").write_text("# another init script\n")
        (p / "share/rcssserver3d/rcssserver3d.rb").write_text(SERVER_RB)
        exe = p / "bin/rcssserver3d"
        exe.write_text(FAKE.format(python=sys.executable))
        exe.chmod(0o755)
    return p


def needs_namespaces() -> None:
    r = subprocess.run(["unshare", "--user", "--map-root-user", "--net", "true"], capture_output=True, timeout=30)
    if r.returncode != 0:
        pytest.skip(f"no unprivileged network namespaces here: {r.stderr.decode(errors='replace').strip()}")


def launch(prefix: Path, args: list[str], tmp: Path, mode: str = "listen", timeout: float = 90,
           ) -> tuple[subprocess.CompletedProcess[str], int | None]:
    env = dict(os.environ)
    env.update({ENV_PREFIX: str(prefix), "FAKE_RCSS_MODE": mode, "FAKE_RCSS_PIDFILE": str(tmp / "server.pid")})
    r = subprocess.run([sys.executable, "-m", "sim.simspark.server", *args], cwd=REPO_ROOT, env=env,
                       capture_output=True, text=True, timeout=timeout)
    pidf = tmp / "server.pid"
    return r, (int(pidf.read_text()) if pidf.exists() else None)


def gone(pid: int) -> bool:
    """The process no longer exists (or is a zombie nobody will reap: not ours)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] == "Z"


def error_lines(stderr: str) -> list[str]:
    """The launcher's stderr lines; the scratch folder a failed start keeps (named in its message) is removed."""
    import re
    import shutil
    for m in re.finditer(r"\(log (/\S+)/server\.log\)", stderr):
        shutil.rmtree(m.group(1), ignore_errors=True)
    return [ln for ln in stderr.splitlines() if ln.strip()]


# ------------------------------------------------------------------------------ finding it
def test_no_server_anywhere_is_one_line(tmp_path: Path) -> None:
    env = {"PATH": str(tmp_path)}          # no rcssserver3d on it, no variable
    with pytest.raises(ServerNotFound) as e:
        find_install(env)
    assert ENV_PREFIX in str(e.value) and "\n" not in str(e.value)
    r = subprocess.run([sys.executable, "-m", "sim.simspark.server", "--check"], cwd=REPO_ROOT, timeout=60,
                       env={"PATH": str(tmp_path), "HOME": str(tmp_path)}, capture_output=True, text=True)
    assert r.returncode == 2
    lines = error_lines(r.stderr)
    assert len(lines) == 1 and lines[0].startswith("sim.simspark.server: error: no rcssserver3d")


def test_a_prefix_without_the_layout_names_what_is_missing(tmp_path: Path) -> None:
    p = make_prefix(tmp_path, layout=False)
    with pytest.raises(ServerNotFound) as e:
        find_install({ENV_PREFIX: str(p)})
    msg = str(e.value)
    assert "bin/rcssserver3d" in msg and "lib/simspark" in msg and "share/simspark/spark.rb" in msg


def test_found_on_path_derives_the_prefix(tmp_path: Path) -> None:
    p = make_prefix(tmp_path)
    inst = find_install({"PATH": f"{tmp_path}/nothing:{p / 'bin'}"})
    assert inst.prefix == p.resolve() and "PATH" in inst.how
    assert find_install({ENV_PREFIX: str(p), "PATH": ""}).prefix == p.resolve()


# ------------------------------------------------------------------------------ configuration
def test_the_config_changes_exactly_the_run_time_variables(tmp_path: Path) -> None:
    p = make_prefix(tmp_path)
    inst = find_install({ENV_PREFIX: str(p)})
    cfg = write_config(inst, tmp_path / "run", sync=True, paced=False, monitor_step=0.02)
    spark = (cfg.init_dir / "spark.rb").read_text().splitlines()
    orig = SPARK_RB.splitlines()
    changed = {a: b for a, b in zip(orig, spark) if a != b}
    assert len(spark) == len(orig)
    assert changed == {"$agentSyncMode = false": "$agentSyncMode = true",
                       "$threadedAgentControl = true": "$threadedAgentControl = false",
                       "$monitorStep = 0.04": "$monitorStep = 0.02",
                       "$serverMultiThreadedMode = true": "$serverMultiThreadedMode = false"}
    assert (cfg.init_dir / "zeitgeist.rb").read_text() == "# another init script\n"   # the others copied
    assert cfg.script.read_text() == SERVER_RB.replace("$enableRealTimeMode = true", "$enableRealTimeMode = false")
    assert (p / "share/simspark/spark.rb").read_text() == SPARK_RB      # the install is untouched
    paced = write_config(inst, tmp_path / "run2", sync=False, paced=True)
    assert "$agentSyncMode = false" in (paced.init_dir / "spark.rb").read_text()
    assert "$enableRealTimeMode = true" in paced.script.read_text()


def test_a_script_without_the_variable_is_a_one_line_error(tmp_path: Path) -> None:
    p = make_prefix(tmp_path)
    (p / "share/simspark/spark.rb").write_text(SPARK_RB.replace("$threadedAgentControl = true\n", ""))
    with pytest.raises(ServerError) as e:
        write_config(find_install({ENV_PREFIX: str(p)}), tmp_path / "run")
    assert "spark.rb: expected one line '$threadedAgentControl = ...', found 0" in str(e.value)
    with pytest.raises(ValueError):
        write_config(find_install({ENV_PREFIX: str(p)}), tmp_path / "run", monitor_step=0.001)


@pytest.mark.skipif(in_private_network(), reason="this test process already is in a private network namespace")
def test_refuses_to_start_in_the_shared_network(tmp_path: Path) -> None:
    srv = RcssServer(find_install({ENV_PREFIX: str(make_prefix(tmp_path))}), tmp_path / "run")
    with pytest.raises(ServerError, match="private network namespace"):
        srv.start()
    assert srv.pid is None


# ------------------------------------------------------------------------------ launching
CLIENT = ("import socket, pathlib, sys; "
          "names = sorted(l.split(':')[0].strip() for l in pathlib.Path('/proc/self/net/dev').read_text().splitlines()[2:]); "
          "[socket.create_connection(('127.0.0.1', p), timeout=5).close() for p in (3100, 3200)]; "
          "print('devices', *names); sys.exit(7)")


def test_runs_the_command_in_a_private_network_and_kills_the_server(tmp_path: Path) -> None:
    needs_namespaces()
    p = make_prefix(tmp_path)
    r, pid = launch(p, ["--", sys.executable, "-c", CLIENT], tmp_path)
    assert r.returncode == 7, r.stderr          # the command's own status
    assert "devices lo" in r.stdout.split("\n")[0]     # it saw only loopback, and reached both ports there
    assert pid is not None and gone(pid)
    assert f"rcssserver3d pid {pid} killed" in r.stderr
    assert "private network" in r.stderr


def test_a_server_that_dies_at_start_is_one_line_and_the_command_never_runs(tmp_path: Path) -> None:
    needs_namespaces()
    p = make_prefix(tmp_path)
    marker = tmp_path / "ran"
    r, pid = launch(p, ["--", "touch", str(marker)], tmp_path, mode="die")
    assert r.returncode == 2
    lines = error_lines(r.stderr)
    assert len(lines) == 1, lines
    assert "exited with status 3 while starting" in lines[0] and "cannot load plugin soccer" in lines[0]
    assert not marker.exists()
    assert pid is not None and gone(pid)


def test_a_server_that_never_listens_is_killed_at_the_deadline(tmp_path: Path) -> None:
    needs_namespaces()
    p = make_prefix(tmp_path)
    marker = tmp_path / "ran"
    r, pid = launch(p, ["--startup-timeout", "1", "--", "touch", str(marker)], tmp_path, mode="silent")
    assert r.returncode == 2
    lines = error_lines(r.stderr)
    assert len(lines) == 1 and "did not listen on ports 3100 and 3200 within 1 s" in lines[0], lines
    assert not marker.exists()
    assert pid is not None and gone(pid)


def test_timeout_kills_the_command_and_the_server(tmp_path: Path) -> None:
    needs_namespaces()
    p = make_prefix(tmp_path)
    child_pid = tmp_path / "child.pid"
    cmd = [sys.executable, "-c", f"import os, time; open({str(child_pid)!r}, 'w').write(str(os.getpid())); time.sleep(300)"]
    r, pid = launch(p, ["--timeout", "2", "--", *cmd], tmp_path)
    assert r.returncode == 124
    assert "did not end within --timeout 2 s" in r.stderr
    assert pid is not None and gone(pid)
    assert gone(int(child_pid.read_text()))


def test_sigterm_to_the_launcher_ends_everything(tmp_path: Path) -> None:
    needs_namespaces()
    p = make_prefix(tmp_path)
    child_pid = tmp_path / "child.pid"
    env = dict(os.environ)
    env.update({ENV_PREFIX: str(p), "FAKE_RCSS_MODE": "listen", "FAKE_RCSS_PIDFILE": str(tmp_path / "server.pid")})
    cmd = [sys.executable, "-c", f"import os, time; open({str(child_pid)!r}, 'w').write(str(os.getpid())); time.sleep(300)"]
    proc = subprocess.Popen([sys.executable, "-m", "sim.simspark.server", "--", *cmd], cwd=REPO_ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not child_pid.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert child_pid.exists(), "the command never started"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 128 + signal.SIGTERM
    assert gone(int((tmp_path / "server.pid").read_text())) and gone(int(child_pid.read_text()))


def test_help() -> None:
    r = subprocess.run([sys.executable, "-m", "sim.simspark.server", "--help"], cwd=REPO_ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and ENV_PREFIX in r.stdout and "unshare" in r.stdout
