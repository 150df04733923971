"""Randomised cluttered tabletop scenes, settled by MuJoCo physics and rendered with labels.

Pipeline (one module per stage): ``layout`` (populate) -> ``compose`` (MjSpec) -> ``settle``
(simulate) -> ``render`` -> ``annotate`` / ``grasps`` -> ``write``; ``scene`` chains them and
``cli`` is the ``scenegen`` command.
"""
