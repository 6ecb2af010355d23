"""cpgwalk's hardware-in-the-loop command: the firmware process and the simulated robot on one CAN bus.

    python -m hil run --scenario stand --seconds 5 --out out/hil/stand
    python -m hil run --help

`hil.busselect` picks the bus (vcan0 where the kernel has CAN, else the host-local UDP bus),
`hil.firmware` runs cpgwalk-fw as a child process (always ended by its PID), `hil.scenario` says
what is streamed and commanded each tick, `hil.run` ties them to sim.bus's lockstep driver and
writes the bus log, the summary and the pictures.
"""
