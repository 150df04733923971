"""Perception for DG-BCM: improved SOLOv2 (instances) and improved GR-ConvNet (grasp maps), with the
original networks for the ablation, training, evaluation and the DG-BCM matching rule.

Not built yet (issues 5 and 6). It will read datasets through ``graspkit.formats`` only.
"""
