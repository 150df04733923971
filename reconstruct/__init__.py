"""Photos -> pycolmap SfM -> dense surface -> watertight mesh -> CoACD hulls -> MJCF asset (issue 7).

Built so far: ``board`` (the ChArUco board: its frame, detection, pose from one photo) and ``capture``
(a realistic photo set of a reference mesh on the board, with the true camera poses, for end-to-end
tests). The SfM, dense, cleaning and asset stages are not built yet; they will write assets with
``assets.mjcf.write_asset``.
"""
