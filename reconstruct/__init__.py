"""Photos -> pycolmap SfM -> dense surface -> watertight mesh -> CoACD hulls -> MJCF asset.

``capture`` renders a photo set of a reference mesh on the ChArUco board (``graspkit.charuco``) with the
true camera poses; ``sfm`` (pycolmap, the board's scale and frame), ``dense`` (stereo depth, fusion),
``hull`` (silhouettes carved by the stereo free space), ``sides`` (a second, upside-down photo set),
``clean`` and ``texture`` make the surface; ``pipeline`` chains them and writes the asset with
``assets.mjcf.write_asset``; ``evaluate`` scores an asset against a reference mesh.
"""
