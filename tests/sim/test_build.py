"""The cffi build: double-precision ODE confirmed, strict C, concurrent builders."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from sim import _build
from sim.base.cbuild import strict_flags

REPO = Path(__file__).resolve().parents[2]


def test_ode_is_double_precision() -> None:
    ffi, lib = _build.load()
    assert lib.dCheckConfiguration(b"ODE_double_precision") == 1
    assert "ODE_double_precision" in _build.ode_configuration()
    assert ffi.sizeof("dReal") == 8


def test_c_layer_compiles_with_strict_flags(tmp_path: Path) -> None:
    out = subprocess.run(["gcc", *strict_flags(), "-c", str(_build.CSRC / "simcore.c"), "-o", str(tmp_path / "simcore.o")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


def test_concurrent_builds_into_an_empty_folder_both_succeed(tmp_path: Path) -> None:
    code = ("import sys; from pathlib import Path; import sim._build as b; "
            f"b.BUILD_DIR = Path({str(tmp_path)!r}); p = b.build(); "
            "import importlib.util as u; s = u.spec_from_file_location(b.module_name(), p); "
            "m = u.module_from_spec(s); s.loader.exec_module(m); print(p, m.lib.dCheckConfiguration(b'ODE_double_precision'))")
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    try:
        results = [p.communicate(timeout=300) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, (out, err) in zip(procs, results):
        assert p.returncode == 0, err
        assert out.split()[1] == "1"
    assert results[0][0].split()[0] == results[1][0].split()[0]
    # exactly one finished module and no temporary folders left behind
    left = sorted(x.name for x in tmp_path.iterdir())
    assert len(left) == 1 and left[0].startswith(_build.module_name()), left
