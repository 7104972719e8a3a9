//! Ground truth: exact image positions of every marker corner and centre and every chessboard
//! inner corner, projected through the full camera model (distortion included), plus poses.

use microfid_camera::{CameraModel, Pose, frame};
use microfid_codec::Polarity;
use nalgebra::{Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::scene::{MarkerObject, Object, PolarityDef, Scene};

/// Ground truth of one marker.
///
/// Pixel coordinates follow OpenCV (centre of the top-left pixel at (0, 0), x right, y down).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerTruth {
    /// Marker ID.
    pub id: u16,
    /// Outer side length, scene units.
    pub side: f64,
    /// Border colour: `bright` (bright border on dark ground) or `dark`.
    #[serde(with = "PolarityDef")]
    pub polarity: Polarity,
    /// Images of the outer corners in the spec's order: cell points (0,0), (6,0), (6,6),
    /// (0,6), i.e. object points (0,0,0), (s,0,0), (s,s,0), (0,s,0); pixels.
    pub corners: [[f64; 2]; 4],
    /// Image of the marker centre, cell point (3, 3); pixels.
    pub center: [f64; 2],
    /// Rotation `k` (0..=3) of `marker-spec.md`: the on-screen angle of the marker's X axis
    /// at its centre, counter-clockwise, rounded to quarter turns.
    pub rotation: u8,
    /// Pose marker → camera: OpenCV rotation vector, radians.
    pub rvec: [f64; 3],
    /// Pose marker → camera: translation, scene units.
    pub tvec: [f64; 3],
    /// All four corners lie inside the image (`[-0.5, w − 0.5] × [-0.5, h − 0.5]`).
    pub in_image: bool,
    /// The printed face is turned towards the camera.
    pub facing: bool,
    /// Index of the object in [`Scene::objects`] (markers of one sheet share it).
    pub object: usize,
}

impl MarkerTruth {
    /// The pose marker → camera.
    pub fn pose(&self) -> Pose<frame::Marker, frame::Camera> {
        Pose::from_rvec_tvec(&Vector3::from(self.rvec), &Vector3::from(self.tvec))
    }

    /// The corners as points (spec order).
    pub fn corner_points(&self) -> [Point2<f64>; 4] {
        self.corners.map(|c| Point2::new(c[0], c[1]))
    }

    /// The centre as a point.
    pub fn center_point(&self) -> Point2<f64> {
        Point2::new(self.center[0], self.center[1])
    }
}

/// Ground truth of one chessboard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChessboardTruth {
    /// Inner corners along the board's X axis.
    pub cols: u32,
    /// Inner corners along the board's Y axis.
    pub rows: u32,
    /// Square side, scene units.
    pub square: f64,
    /// Images of the inner corners, row by row: index `j · cols + i` is object point
    /// `(i · square, j · square, 0)`; pixels.
    pub corners: Vec<[f64; 2]>,
    /// Pose board → camera: rotation vector, radians.
    pub rvec: [f64; 3],
    /// Pose board → camera: translation, scene units.
    pub tvec: [f64; 3],
    /// Every inner corner lies inside the image.
    pub in_image: bool,
    /// Index of the object in [`Scene::objects`].
    pub object: usize,
}

impl ChessboardTruth {
    /// The object points of the inner corners, same order as [`ChessboardTruth::corners`].
    pub fn object_points(&self) -> Vec<Point3<f64>> {
        (0..self.rows)
            .flat_map(|j| {
                (0..self.cols).map(move |i| {
                    Point3::new(f64::from(i) * self.square, f64::from(j) * self.square, 0.0)
                })
            })
            .collect()
    }
}

/// Everything known about a rendered frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    /// Image file name, when written by the CLI.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<String>,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Unit of sides and translations.
    pub unit: String,
    /// The camera model used (intrinsics and distortion).
    pub camera: CameraModel,
    /// Every marker, in scene order (sheets expanded).
    pub markers: Vec<MarkerTruth>,
    /// Every chessboard, in scene order.
    pub chessboards: Vec<ChessboardTruth>,
    /// The scene's displacement annotation (nanopositioner: A's displacement), scene units.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub displacement: Option<f64>,
}

impl GroundTruth {
    /// The truth of the marker with this ID (the first one, if repeated).
    pub fn marker(&self, id: u16) -> Option<&MarkerTruth> {
        self.markers.iter().find(|m| m.id == id)
    }
}

fn inside(p: &Point2<f64>, w: u32, h: u32) -> bool {
    p.x >= -0.5 && p.y >= -0.5 && p.x <= f64::from(w) - 0.5 && p.y <= f64::from(h) - 0.5
}

fn marker_truth(
    camera: &CameraModel,
    w: u32,
    h: u32,
    m: &MarkerObject,
    object: usize,
) -> Result<MarkerTruth> {
    let pose = m.marker_pose()?;
    let s = m.side;
    let obj = [
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(s, 0.0, 0.0),
        Point3::new(s, s, 0.0),
        Point3::new(0.0, s, 0.0),
    ];
    let px = camera.project_points(&pose, &obj)?;
    let c = Point3::new(s / 2.0, s / 2.0, 0.0);
    let center = camera.project(&pose.transform_point(&c))?;
    let ahead = camera.project(&pose.transform_point(&(c + Vector3::new(1e-3 * s, 0.0, 0.0))))?;
    let angle = (-(ahead.y - center.y))
        .atan2(ahead.x - center.x)
        .to_degrees();
    let rotation = ((angle / 90.0).round() as i64).rem_euclid(4) as u8;
    let r = pose.rvec();
    let t = pose.tvec();
    let normal = pose.transform_vector(&Vector3::z());
    Ok(MarkerTruth {
        id: m.id,
        side: s,
        polarity: m.polarity,
        corners: [0, 1, 2, 3].map(|k| [px[k].x, px[k].y]),
        center: [center.x, center.y],
        rotation,
        rvec: [r.x, r.y, r.z],
        tvec: [t.x, t.y, t.z],
        in_image: px.iter().all(|p| inside(p, w, h)),
        facing: normal.dot(&t) < 0.0,
        object,
    })
}

impl Scene {
    /// The ground truth of this scene (no rendering needed).
    ///
    /// # Errors
    ///
    /// Invalid parameters, or a marker or chessboard point behind the camera.
    pub fn ground_truth(&self) -> Result<GroundTruth> {
        self.validate()?;
        let camera = &self.camera.model;
        let (w, h) = (self.camera.width, self.camera.height);
        let mut markers = Vec::new();
        let mut chessboards = Vec::new();
        for (index, object) in self.objects.iter().enumerate() {
            match object {
                Object::Marker(m) => markers.push(marker_truth(camera, w, h, m, index)?),
                Object::Sheet(s) => {
                    for m in s.to_markers()? {
                        markers.push(marker_truth(camera, w, h, &m, index)?);
                    }
                }
                Object::Chessboard(c) => {
                    let pose = c.board_pose()?;
                    let mut truth = ChessboardTruth {
                        cols: c.cols,
                        rows: c.rows,
                        square: c.square,
                        corners: Vec::new(),
                        rvec: [0.0; 3],
                        tvec: [0.0; 3],
                        in_image: false,
                        object: index,
                    };
                    let px = camera.project_points(&pose, &truth.object_points())?;
                    truth.in_image = px.iter().all(|p| inside(p, w, h));
                    truth.corners = px.iter().map(|p| [p.x, p.y]).collect();
                    let (r, t) = (pose.rvec(), pose.tvec());
                    truth.rvec = [r.x, r.y, r.z];
                    truth.tvec = [t.x, t.y, t.z];
                    chessboards.push(truth);
                }
                Object::Rect(_) => {}
            }
        }
        Ok(GroundTruth {
            image: None,
            width: w,
            height: h,
            unit: self.unit.clone(),
            camera: *camera,
            markers,
            chessboards,
            displacement: self.displacement,
        })
    }
}
