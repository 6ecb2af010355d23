"""cpgwalk's base layer: the facts and helpers that sim, teachers and hil share.

Imports only go down: hil -> teachers -> sim -> sim.base (tests/test_layers.py checks it), so this
package imports nothing of the project's above it and no third-party package but numpy at import time.

    sim.base.robot         the robot's facts: the joint table, node ids, limits, speeds, the tick
    sim.base.paths         where the repository and its fixed files are
    sim.base.teacher_file  the teacher CSV format: its one reader (sim replays, teachers learn) and writer
    sim.base.period        the period of a sampled gait (the reader checks a declared one against it)
    sim.base.atomic        atomic file output (a crash never leaves a half-written result)
    sim.base.cbuild        building firmware C into cffi modules (strict flags, preprocessed headers)
    sim.base.core          the fixed-point CPG core (firmware/core) as a Python module (cffi)
    sim.base.gen_c         the C side of the robot's facts (firmware/proto/proto_robot.h), generated
"""
