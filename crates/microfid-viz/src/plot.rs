//! Line plots (PNG) of the tracking results: displacement against time, jitter against the
//! number of averaged markers, Allan deviations.

use std::path::Path;

use microfid_track::{DisplacementLine, StabilityRecord};

use crate::{Result, VizError, io_error};

/// Registers a TrueType font for plot text: `$MICROFID_FONT`, else a common system font.
/// Returns false when none is found (plots are then drawn without text). The font is looked
/// for once per process.
pub fn font_available() -> bool {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FONT.get_or_init(|| {
        let candidates = std::env::var("MICROFID_FONT").ok().into_iter().chain(
            [
                "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/TTF/DejaVuSans.ttf",
                "/usr/share/fonts/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
                "/System/Library/Fonts/Helvetica.ttc",
                "C:\\Windows\\Fonts\\arial.ttf",
            ]
            .map(str::to_owned),
        );
        for c in candidates {
            if let Ok(bytes) = std::fs::read(&c) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(
                    "sans-serif",
                    plotters::style::FontStyle::Normal,
                    bytes,
                )
                .is_ok()
                {
                    return true;
                }
            }
        }
        false
    })
}

/// Draws the mesh (with axis labels when there is a font), each series as a line with
/// circles, and the legend (several series) on a built chart; `?` on the plotting errors
/// through `$err`. A macro because the linear and log-log charts are different types.
macro_rules! draw_chart {
    ($chart:expr, $xlabel:expr, $ylabel:expr, $series:expr, $log:expr, $text:expr, $err:expr) => {{
        use plotters::prelude::*;
        let mut chart = $chart;
        let mut mesh = chart.configure_mesh();
        if $text {
            mesh.x_desc($xlabel).y_desc($ylabel);
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| $err(&e))?;
        let colours = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
        for (k, (name, s)) in $series.iter().enumerate() {
            let colour = colours[k % colours.len()];
            let pts: Vec<(f64, f64)> = s.iter().copied().filter(|p| plottable(*p, $log)).collect();
            let drawn = chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(|e| $err(&e))?;
            if $text {
                drawn.label(*name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            }
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| $err(&e))?;
        }
        if $text && $series.len() > 1 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| $err(&e))?;
        }
    }};
}

/// Draws named series of (x, y) points as lines with markers into a 1000 × 600 PNG (log-log
/// when `log` is set; non-positive values are then left out). Without a font
/// ([`font_available`]) the plot has no title, labels or legend.
pub fn line_plot(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    log: bool,
) -> Result<()> {
    use plotters::prelude::*;
    let text = font_available();
    let (x0, x1, y0, y1) = bounds(series, log).ok_or_else(|| VizError::Empty(path.to_owned()))?;
    // The usual failure (no such folder, no permission) as a plain I/O error, before the
    // plotting library reports it in its own (Debug) words.
    std::fs::File::create(path).map_err(io_error(path))?;
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    let err = |e: &dyn std::fmt::Display| VizError::Plot {
        path: path.to_owned(),
        message: e.to_string(),
    };
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut builder = ChartBuilder::on(&root);
    builder
        .margin(20)
        .x_label_area_size(if text { 45 } else { 10 })
        .y_label_area_size(if text { 70 } else { 10 });
    if text {
        builder.caption(title, ("sans-serif", 24));
    }
    if log {
        let chart = builder
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(|e| err(&e))?;
        draw_chart!(chart, xlabel, ylabel, series, log, text, err);
    } else {
        let chart = builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(&e))?;
        draw_chart!(chart, xlabel, ylabel, series, log, text, err);
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// The axis ranges of the plottable points of `series` (finite; positive when `log`), with a
/// margin; `None` when there is no such point.
fn bounds(series: &[(&str, Vec<(f64, f64)>)], log: bool) -> Option<(f64, f64, f64, f64)> {
    let keep = |p: &(f64, f64)| plottable(*p, log);
    let mut all = series
        .iter()
        .flat_map(|(_, s)| s.iter().copied().filter(keep))
        .peekable();
    all.peek()?;
    let (x0, x1, y0, y1) = all.fold(
        (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
        |(a, b, c, d), (x, y)| (a.min(x), b.max(x), c.min(y), d.max(y)),
    );
    Some(if log {
        (x0 / 1.5, x1 * 1.5, y0 / 1.5, y1 * 1.5)
    } else {
        let (dx, dy) = ((x1 - x0).max(1e-9) * 0.03, (y1 - y0).max(1e-9) * 0.08);
        (x0 - dx, x1 + dx, y0 - dy, y1 + dy)
    })
}

/// Whether a point can be drawn: finite, and positive on log axes.
fn plottable((x, y): (f64, f64), log: bool) -> bool {
    x.is_finite() && y.is_finite() && (!log || (x > 0.0 && y > 0.0))
}

/// The displacement against time (or frame index when no line has a time), like the paper's
/// Fig. 8; `unit` labels the axis (the lines' displacement unit).
pub fn displacement_plot(path: &Path, lines: &[DisplacementLine], unit: &str) -> Result<()> {
    let timed = lines.iter().any(|l| l.time.is_some());
    let series: Vec<(f64, f64)> = lines
        .iter()
        .filter_map(|l| Some((l.time.unwrap_or(l.index as f64), l.displacement?)))
        .collect();
    line_plot(
        path,
        "Displacement of A relative to B",
        if timed { "time (s)" } else { "frame" },
        &format!("displacement ({unit})"),
        &[("A", series)],
        false,
    )
}

/// σ against the number of averaged markers (`path`) and the overlapping Allan deviations of
/// the average and of the first five markers (`STEM-allan.png` beside it); in µm when the
/// record has a scale, else in pixels.
pub fn stability_plots(path: &Path, r: &StabilityRecord) -> Result<()> {
    let (k, unit) = match r.scale_um_per_px {
        Some(s) => (s, "µm"),
        None => (1.0, "px"),
    };
    let counts: Vec<(f64, f64)> = r
        .by_count
        .iter()
        .map(|c| (c.count as f64, c.sigma_px * k))
        .collect();
    line_plot(
        path,
        "Jitter against the number of averaged markers",
        "markers averaged",
        &format!("σ ({unit})"),
        &[("σ", counts)],
        false,
    )?;
    let mut series: Vec<(String, Vec<(f64, f64)>)> = vec![(
        "average of all".to_owned(),
        r.allan.iter().map(|a| (a.tau, a.px * k)).collect(),
    )];
    for m in r.markers.iter().take(5) {
        let pts = m.allan_x.iter().zip(&m.allan_y).map(|(x, y)| {
            let rms = ((x.px.powi(2) + y.px.powi(2)) / 2.0).sqrt();
            (x.tau, k * rms)
        });
        series.push((format!("marker {}", m.id), pts.collect()));
    }
    let named: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(n, s)| (n.as_str(), s.clone()))
        .collect();
    let stem = path
        .file_stem()
        .map_or_else(|| "stability".into(), |s| s.to_string_lossy().into_owned());
    line_plot(
        &path.with_file_name(format!("{stem}-allan.png")),
        "Overlapping Allan deviation",
        &format!("τ ({})", r.tau_unit),
        &format!("σ_A ({unit})"),
        &named,
        true,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_leave_out_what_cannot_be_drawn() {
        let series = [("a", vec![(1.0, 2.0), (f64::NAN, 1.0), (4.0, -1.0)])];
        let (x0, x1, y0, y1) = bounds(&series, false).expect("finite points");
        assert!(x0 < 1.0 && x1 > 4.0 && y0 < -1.0 && y1 > 2.0);
        let (x0, x1, y0, y1) = bounds(&series, true).expect("one positive point");
        assert!((x0 - 1.0 / 1.5).abs() < 1e-12 && (x1 - 1.5).abs() < 1e-12);
        assert!((y0 - 2.0 / 1.5).abs() < 1e-12 && (y1 - 3.0).abs() < 1e-12);
        assert!(bounds(&[("b", vec![(0.0, 1.0)])], true).is_none());
    }

    #[test]
    fn a_plot_is_a_png_and_an_empty_one_an_error() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let path = dir.path().join("p.png");
        line_plot(
            &path,
            "t",
            "x",
            "y",
            &[("s", vec![(0.0, 1.0), (1.0, 3.0)])],
            false,
        )
        .expect("plotted");
        let img = image::open(&path).expect("a picture");
        assert_eq!((img.width(), img.height()), (1000, 600));
        let empty = line_plot(&path, "t", "x", "y", &[("s", vec![])], false);
        assert!(matches!(empty, Err(VizError::Empty(_))));
        let missing = dir.path().join("no/such/folder/p.png");
        let gone = line_plot(&missing, "t", "x", "y", &[("s", vec![(1.0, 1.0)])], false);
        assert!(matches!(gone, Err(VizError::Io { .. })));
    }
}
