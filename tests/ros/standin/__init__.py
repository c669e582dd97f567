"""An independent stand-in for the HSR and the Fetch behind their ROS 1 interfaces, written from the interface
definitions and the real controllers' documented behaviour (not from ``drivers/ros/bridge``), with a recorder
of every goal it receives and a checker of those goals against the URDF (:mod:`.check`).

- :mod:`.model`: the URDF's limits and Pinocchio forward kinematics (no ROS);
- :mod:`.node`: the ROS node (run in a subprocess: ``python tests/ros/standin/node.py --config cfg.json``);
- :mod:`.check`: the recorder's records -> violations (no ROS).
"""
