"""Perception for DG-BCM: improved SOLOv2 (instances) and improved GR-ConvNet (grasp maps), with the
original networks for the ablation, training, evaluation and the DG-BCM matching rule.

``inference`` loads either network (checked first) and runs it on a frame; ``train_detector`` and
``train_grasp`` train and evaluate; ``dgbcm`` matches grasps to the named class. Datasets are read as
files (COCO, Cornell, Jacquard layouts), never through scenegen's code.
"""
