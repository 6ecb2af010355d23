"""The simulator's side of the cpgwalk CAN bus (issue 4).

The simulated robot's devices as CANopen nodes, talking to the controller firmware over a real
bus through python-can:

- `protocol`     the one protocol description (firmware/proto/cpgwalk.dbc) read with cantools:
                 identifiers, node table, joint limits, encode/decode by message name;
- `nodes`        22 CiA 402 servo drives (cyclic synchronous position), the IMU and the two
                 foot sensors: NMT state machine, RPDO latching on SYNC, TPDOs with the SYNC
                 counter echoed, heartbeats, EMCY on faults. Pure frame-in/frame-out logic;
- `lockstep`     the SYNC producer that ties physics to the bus: state out, SYNC, wait for the
                 controller's answer for that counter, step 0.02 s; counters for lost, duplicate
                 and late frames; a silent peer is a one-line `PeerLost` within a bounded time;
- `buslog`       the whole bus as a candump (-L) log stamped with *simulated* time on a virtual
                 1 Mbit/s wire, so lockstep runs give identical logs;
- `udp_loopback` python-can's udp_multicast wire format on the loopback interface only (TTL 0);
- `transport`    opens the bus by name: socketcan (vcan0, can0), udp, virtual.

The layering: sim/bus knows nothing of the CPG or the teachers; hil/ drives it.
"""
