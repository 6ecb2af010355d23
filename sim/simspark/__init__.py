"""Bridge to the official RoboCup 3D server (rcssserver3d): its NAO as a cpgwalk device.

Modules: sexp (framing + bounded S-expression parser), perception (decoder, SI units), joints (names,
axes, limits), servo (position targets -> velocity effectors), client (TCP agent connection),
device (the NaoDevice facade the bus nodes drive), pose (pose estimate from the perceptions).
See README.md in this folder.
"""
