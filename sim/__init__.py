"""cpgwalk's simulated NAO: the SimSpark (RoboCup 3D server) robot on ODE, see sim/README.md.

    from sim.world import World          # the robot and its devices
    from sim.options import WorldOptions # physics/servo options, server defaults
    from sim.rollout import rollout      # open-loop playback -> distance, drift, heading, fell
"""
