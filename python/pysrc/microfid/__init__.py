"""microfid: micro fiducial marker detection, calibration, pose and displacement sensing.

Python bindings of the pure-Rust microfid library (no OpenCV). Frames are 2-D numpy arrays
of ``uint8`` or ``uint16`` (C-contiguous or strided). See ``docs/python.md``.

    >>> import numpy as np, microfid
    >>> det = microfid.Detector(polarity="auto")
    >>> det.detect(np.zeros((120, 160), np.uint8))
    []
"""

from ._native import (
    GRAY16_SCALING,
    Calibration,
    CalibrationView,
    Detector,
    DisplacementIter,
    DisplacementSample,
    DisplacementSensor,
    Marker,
    MicrofidError,
    Monitor,
    MonitoredMarker,
    MonitorIter,
    MonitorRecord,
    Pose,
    PoseSolution,
    RelativePose,
    TrackEvent,
    __version__,
    calibrate_chessboard,
    calibrate_points,
    estimate_pose,
    find_chessboard,
    load_image,
    to_gray8,
)

__all__ = [
    "GRAY16_SCALING",
    "Calibration",
    "CalibrationView",
    "Detector",
    "DisplacementIter",
    "DisplacementSample",
    "DisplacementSensor",
    "Marker",
    "MicrofidError",
    "Monitor",
    "MonitoredMarker",
    "MonitorIter",
    "MonitorRecord",
    "Pose",
    "PoseSolution",
    "RelativePose",
    "TrackEvent",
    "__version__",
    "calibrate_chessboard",
    "calibrate_points",
    "estimate_pose",
    "find_chessboard",
    "load_image",
    "to_gray8",
]
