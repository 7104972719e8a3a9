"""Type stubs of the microfid Python package (the `microfid._native` extension)."""

from os import PathLike
from typing import Any, Iterable, Iterator, Literal, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str
#: The library's 16-bit → 8-bit rule used for uint16 frames (`Gray16Scaling`'s Debug name).
GRAY16_SCALING: str

Frame = Union[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]
F64Array = npt.NDArray[np.float64]
MatrixLike = Union[Sequence[Sequence[float]], npt.NDArray[Any]]

class MicrofidError(ValueError):
    """An error reported by the microfid Rust library, with its message."""

class Marker:
    """One decoded marker (the CLI contract's fields)."""

    @property
    def id(self) -> int: ...
    @property
    def corners(self) -> F64Array:
        """(4, 2) float64: origin first, counter-clockwise seen face-on."""
    @property
    def center(self) -> F64Array:
        """(2,) float64: the image of the cell point (3, 3)."""
    @property
    def rotation(self) -> int: ...
    @property
    def confidence(self) -> float: ...
    @property
    def polarity(self) -> Literal["bright", "dark"]: ...
    @property
    def homography(self) -> F64Array:
        """(3, 3) float64: cell units (0..6) → pixels."""
    @property
    def touching(self) -> Optional[dict[str, Any]]:
        """The side a structure of the border's colour touches (`side`, `covered`,
        `placed_by_inner_edge`), or None for a marker standing free."""
    @property
    def hidden(self) -> Optional[dict[str, Any]]:
        """The side an occluder hides (`side`, its corners extrapolated; `cells`, the
        cells the code recovered), or None when every cell was read."""
    @property
    def side_px(self) -> float: ...
    def cell_to_image(self, u: float, v: float) -> Optional[Tuple[float, float]]: ...
    def to_dict(self) -> dict[str, Any]: ...

class Detector:
    """Marker detector; keyword arguments are the fields of the Rust `DetectorConfig`."""

    def __init__(
        self,
        *,
        polarity: Literal["auto", "bright", "dark"] = ...,
        smoothing: str = ...,
        threshold_block_size: int = ...,
        threshold_offset: float = ...,
        polygon_epsilon_rate: float = ...,
        min_side_px: float = ...,
        max_perimeter_rate: float = ...,
        min_border_distance_px: float = ...,
        max_area_mismatch: float = ...,
        max_center_offset: float = ...,
        touching_candidates: bool = ...,
        refine_corners: bool = ...,
        min_cell_contrast: float = ...,
        border_tolerance: int = ...,
        min_ground_contrast: float = ...,
        min_confidence: float = ...,
        parallel: bool = ...,
    ) -> None: ...
    def detect(self, frame: Frame) -> list[Marker]: ...
    @property
    def config(self) -> dict[str, Any]: ...

class CalibrationView:
    @property
    def index(self) -> int: ...
    @property
    def used(self) -> bool: ...
    @property
    def rms(self) -> Optional[float]: ...
    @property
    def reason(self) -> Optional[str]: ...

class Calibration:
    @property
    def K(self) -> F64Array: ...
    @property
    def camera_matrix(self) -> F64Array: ...
    @property
    def dist(self) -> F64Array:
        """(5,) float64: k1, k2, p1, p2, k3 (OpenCV's distCoeffs)."""
    @property
    def dist_coeffs(self) -> F64Array: ...
    @property
    def rms(self) -> float: ...
    @property
    def image_size(self) -> Tuple[int, int]: ...
    @property
    def views(self) -> list[CalibrationView]: ...
    @property
    def std_devs(self) -> dict[str, float]: ...
    def to_json(self) -> str: ...

class PoseSolution:
    @property
    def rvec(self) -> F64Array: ...
    @property
    def tvec(self) -> F64Array: ...
    @property
    def rotation_matrix(self) -> F64Array: ...
    @property
    def reprojection_error_px(self) -> float: ...

class Pose:
    @property
    def best(self) -> PoseSolution: ...
    @property
    def alternative(self) -> Optional[PoseSolution]: ...
    @property
    def rvec(self) -> F64Array: ...
    @property
    def tvec(self) -> F64Array: ...
    @property
    def reprojection_error_px(self) -> float: ...
    @property
    def error_ratio(self) -> Optional[float]: ...

class TrackEvent:
    @property
    def frame(self) -> int: ...
    @property
    def id(self) -> int: ...
    @property
    def event(self) -> Literal["acquired", "dropped", "reacquired"]: ...
    @property
    def missed_frames(self) -> Optional[int]: ...

class DisplacementSample:
    @property
    def index(self) -> int: ...
    @property
    def frame(self) -> Optional[str]: ...
    @property
    def displacement(self) -> Optional[float]: ...
    @property
    def unit(self) -> str: ...
    @property
    def scale_um_per_px(self) -> Optional[float]: ...
    @property
    def position(self) -> Optional[Tuple[float, float]]: ...
    @property
    def markers_seen(self) -> list[int]: ...
    @property
    def missing(self) -> list[int]: ...
    @property
    def fit_residual_px(self) -> Optional[float]: ...
    @property
    def reference_distance_px(self) -> Optional[float]: ...
    @property
    def events(self) -> list[TrackEvent]: ...
    @property
    def error(self) -> Optional[str]: ...
    @property
    def markers(self) -> list[Marker]: ...

class DisplacementIter(Iterator[DisplacementSample]):
    def __iter__(self) -> DisplacementIter: ...
    def __next__(self) -> DisplacementSample: ...

class DisplacementSensor:
    def __init__(
        self,
        reference: Tuple[int, int],
        reference_distance: float,
        moving: int,
        *,
        unit: str = "um",
        axis: str = "bc",
        model: Literal["similarity", "affine"] = "similarity",
        marker_size: Optional[float] = None,
        windowed: bool = True,
        detector: Optional[Detector] = None,
    ) -> None: ...
    def update(self, frame: Frame, name: Optional[str] = None) -> DisplacementSample: ...
    def run(self, frames: Iterable[Frame]) -> DisplacementIter: ...
    @property
    def frames_seen(self) -> int: ...

class RelativePose:
    @property
    def rvec(self) -> Tuple[float, float, float]: ...
    @property
    def tvec(self) -> Tuple[float, float, float]: ...
    @property
    def reprojection_error_px(self) -> float: ...
    @property
    def ambiguous(self) -> bool: ...

class MonitoredMarker:
    @property
    def id(self) -> int: ...
    @property
    def position_cells(self) -> Tuple[float, float]: ...
    @property
    def position(self) -> Optional[Tuple[float, float]]: ...
    @property
    def rotation_deg(self) -> float: ...
    @property
    def image_center(self) -> Tuple[float, float]: ...
    @property
    def pose(self) -> Optional[RelativePose]: ...

class MonitorRecord:
    @property
    def index(self) -> int: ...
    @property
    def frame(self) -> str: ...
    @property
    def time(self) -> Optional[float]: ...
    @property
    def reference(self) -> int: ...
    @property
    def reference_seen(self) -> bool: ...
    @property
    def unit(self) -> str: ...
    @property
    def markers(self) -> list[MonitoredMarker]: ...
    @property
    def markers_seen(self) -> list[int]: ...
    @property
    def events(self) -> list[TrackEvent]: ...

class MonitorIter(Iterator[MonitorRecord]):
    def __iter__(self) -> MonitorIter: ...
    def __next__(self) -> MonitorRecord: ...

class Monitor:
    def __init__(
        self,
        reference: int,
        *,
        marker_size: Optional[float] = None,
        unit: str = "um",
        in_plane: Literal["affine", "homography"] = "affine",
        K: Optional[MatrixLike] = None,
        dist: Optional[Sequence[float]] = None,
        windowed: bool = True,
        detector: Optional[Detector] = None,
    ) -> None: ...
    def update(
        self, frame: Frame, time: Optional[float] = None, name: Optional[str] = None
    ) -> MonitorRecord: ...
    def run(self, frames: Iterable[Frame]) -> MonitorIter: ...
    @property
    def frames_seen(self) -> int: ...

def load_image(path: Union[str, PathLike[str]]) -> Frame: ...
def to_gray8(frame: Frame) -> npt.NDArray[np.uint8]: ...
def find_chessboard(frame: Frame, cols: int, rows: int) -> Optional[F64Array]: ...
def calibrate_chessboard(
    frames: Iterable[Frame],
    cols: int,
    rows: int,
    square: float,
    *,
    fix_aspect_ratio: bool = False,
    fix_principal_point: bool = False,
    zero_tangent_dist: bool = False,
    fix_k1: bool = False,
    fix_k2: bool = False,
    fix_k3: bool = False,
) -> Calibration: ...
def calibrate_points(
    object_points: Sequence[MatrixLike],
    image_points: Sequence[MatrixLike],
    image_size: Tuple[int, int],
    *,
    fix_aspect_ratio: bool = False,
    fix_principal_point: bool = False,
    zero_tangent_dist: bool = False,
    fix_k1: bool = False,
    fix_k2: bool = False,
    fix_k3: bool = False,
) -> Calibration: ...
def estimate_pose(
    marker: Union[Marker, MatrixLike],
    K: MatrixLike,
    dist: Sequence[float],
    marker_size: float,
) -> Pose: ...
