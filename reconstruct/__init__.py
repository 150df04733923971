"""Photos -> pycolmap SfM -> dense surface -> watertight mesh -> CoACD hulls -> MJCF asset (issue 7).
Not built yet; it will write assets with ``assets.mjcf.write_asset``.
"""
