"""Runs one Python fuzz target under atheris (libFuzzer for Python):

    python -m tests.fuzz.pyrun TARGET [libFuzzer options and corpus folders]

TARGET is a folder of tests/fuzz with a fuzz.py defining one_input(data: bytes); the project's
modules it imports (sim.*, teachers.*) are instrumented for coverage. Any exception other than
the ones the target expects is a crash (libFuzzer writes the input to -artifact_prefix).
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import atheris

HERE = Path(__file__).resolve().parent


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] in ("-h", "--help"):
        print(__doc__)
        sys.exit(0 if len(sys.argv) >= 2 else 2)
    name = sys.argv[1]
    path = HERE / name / "fuzz.py"
    if not path.is_file():
        sys.exit(f"pyrun: no Python fuzz target {name!r} ({path} missing)")
    with atheris.instrument_imports(include=["sim", "teachers"]):
        spec = importlib.util.spec_from_file_location(f"fuzz_{name}", path)
        assert spec and spec.loader
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    atheris.Setup([sys.argv[0], *sys.argv[2:]], mod.one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
