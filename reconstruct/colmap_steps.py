"""COLMAP's SfM steps for one photo set, run in a child process by :func:`reconstruct.sfm.run_sfm` (see
:func:`graspkit.procs.call_in_child`): plain arguments in, the models' indices and sizes out, everything
else in ``work`` (the database, ``sparse/<index>``)."""

from __future__ import annotations

from pathlib import Path


def sfm(
    images: str, work: str, names: list[str], camera_params: str, num_threads: int, minloglevel: int
) -> list[list[int]]:
    """Import, SIFT extraction, exhaustive matching and incremental mapping of ``names`` in ``images`` into
    ``work``; returns [index, registered photos] of each model written under ``work/sparse``."""
    import pycolmap

    pycolmap.logging.minloglevel = minloglevel
    work_ = Path(work)
    database = work_ / "database.db"
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"
    if camera_params:
        reader.camera_params = camera_params
    # The images enter the database first, in name order, so their ids are fixed before the features are
    # extracted on several threads: extracting straight into an empty database, images got their ids in the
    # order the threads finished, and the model differed from run to run (the scale of two runs by 0.05%).
    pycolmap.Database.open(database).close()  # import_images needs the file
    pycolmap.import_images(database, images, camera_mode=pycolmap.CameraMode.SINGLE, image_names=names, options=reader)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = num_threads
    pycolmap.extract_features(
        database,
        images,
        image_names=names,
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )
    # Seeded and, for the mapping, single-threaded: the same photos give the same model (with two mapping
    # threads two runs on one capture gave different poses, and one of them no closed surface).
    pycolmap.set_random_seed(0)
    matching = pycolmap.FeatureMatchingOptions()
    # One matching thread: in one of four runs on two threads, one pair of the same features got 0 matches
    # instead of 16 (exact matching: 24), so the model could differ. The threads share COLMAP's
    # descriptor-index cache and the OpenBLAS inside FAISS. 1, 2 and 4 threads give the same matches
    # otherwise; one thread costs ~15% of the matching (48 vs 43 s on 48 photos).
    matching.num_threads = 1
    # RANSAC of the two-view verification: COLMAP seeds it from the clock unless told (random_seed -1),
    # and that alone moved the metric scale of two runs on the same photos by 1.1%.
    verification = pycolmap.TwoViewGeometryOptions()
    verification.ransac.random_seed = 0
    pycolmap.match_exhaustive(
        database, matching_options=matching, verification_options=verification, device=pycolmap.Device.cpu
    )
    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.random_seed = 0
    mapping.num_threads = 1
    models = pycolmap.incremental_mapping(database, images, work_ / "sparse", options=mapping)
    return [[int(k), int(r.num_reg_images())] for k, r in sorted(models.items())]
