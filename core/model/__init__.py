"""The hand model: parameters, the frame tree, compiled forward kinematics, joint limits, the protocol layout."""
