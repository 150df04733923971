"""File formats shared between stages: categories, COCO instance labels, grasp rectangles.

Perception reads datasets through this package only, never through scenegen's internals.
"""
