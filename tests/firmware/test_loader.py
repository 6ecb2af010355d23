"""sim.base.core: content-hash keyed rebuilds and two processes building at once."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from sim.base import core as fw

ROOT = fw.ROOT


def test_digest_follows_source_content(tmp_path):
    extra = tmp_path / "extra.c"
    extra.write_text("int a;\n")
    d1 = fw.digest({}, (extra,))
    assert fw.digest({}, (extra,)) == d1
    extra.write_text("int b;\n")
    assert fw.digest({}, (extra,)) != d1
    assert fw.digest({"CPG_MAX_JOINTS": 6}) != fw.digest({})


def test_two_processes_build_at_once(tmp_path):
    code = ("from sim.base.core import load, default_config; ffi, lib = load(); "
            "cfg = default_config(ffi, lib, 6); print('ok', int(cfg.n_joints))")
    env = dict(os.environ, CPGWALK_PY_BUILD=str(tmp_path / "py"))
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    try:
        results = [p.communicate(timeout=300) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, (out, err) in zip(procs, results):
        assert p.returncode == 0, err
        assert out.strip() == "ok 6"
    entries = list((tmp_path / "py").iterdir())
    assert len(entries) == 1 and (entries[0] / ".complete").exists()  # one build, no temp dirs left
