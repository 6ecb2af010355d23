"""Tests of the firmware on the bus: the protocol codec (firmware/proto), the host port (UDP and
SocketCAN), the controller application through cpgwalk-fw, the C rules (no heap, strict flags)."""
