"""The sensor track: depth cameras and pose estimators that turn a posed body into what a robot
sees (``docs/SENSORS.md``): :mod:`profiles` (the named observation profiles and their
constants), :mod:`rig` (camera placement), :mod:`depth` (ray casting and depth noise),
:mod:`keypoints` (estimated keypoints), :mod:`observe` (a sample under every profile)."""
