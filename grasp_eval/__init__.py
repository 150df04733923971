"""Grasp benchmark on a simulated Kinova Gen3 with a Robotiq 2F-85 (issue 4): calibration, IK with
Pinocchio, execution, success scoring and nightly reports. Not built yet.
"""
