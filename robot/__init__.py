"""The robot layer both the simulator and the method stand on: skill and variant names, the arm's
kinematics and IK, poses, the camera's observation, the arm commander and the shared grasp planning.

It imports neither ``scenes`` nor ``sadiff_core`` nor ``app``."""
