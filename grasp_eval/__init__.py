"""Grasp benchmark on a simulated Kinova Gen3 with a Robotiq 2F-85: hand-eye calibration, IK with
Pinocchio, execution, success scoring, planners (the oracle and DG-BCM) and the nightly reports.
"""
