//! Line plots (PNG) of the tracking commands: displacement against time, jitter against the
//! number of averaged markers, Allan deviations.

use std::path::Path;

use anyhow::Context;

/// Registers a TrueType font for plot text: `$MICROFID_FONT`, else a common system font.
/// Returns false when none is found (plots are then drawn without text).
fn font_available() -> bool {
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

/// Draws named series of (x, y) points as lines with markers into a PNG (log-log when
/// `log` is set; non-positive values are then left out).
pub(crate) fn line_plot(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    log: bool,
) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let text = font_available();
    if !text {
        eprintln!("microfid: warning: no font found (set MICROFID_FONT): plot drawn without text");
    }
    let keep = |p: &(f64, f64)| plottable(*p, log);
    let (x0, x1, y0, y1) =
        bounds(series, log).with_context(|| format!("nothing to plot in {}", path.display()))?;
    // The usual failure (no such folder, no permission) as a plain I/O error, before the
    // plotting library reports it in its own (Debug) words.
    std::fs::File::create(path).with_context(|| format!("cannot write plot {}", path.display()))?;
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("plot {}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let colours = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart;
            {
                let mut mesh = chart.configure_mesh();
                if text {
                    mesh.x_desc(xlabel).y_desc(ylabel);
                } else {
                    mesh.x_labels(0).y_labels(0);
                }
                mesh.draw().map_err(|e| err(&e))?;
            }
            for (k, (name, s)) in series.iter().enumerate() {
                let colour = colours[k % colours.len()];
                let pts: Vec<(f64, f64)> = s.iter().copied().filter(keep).collect();
                let drawn = chart
                    .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                    .map_err(|e| err(&e))?;
                if text {
                    drawn.label(*name).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
                }
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .map_err(|e| err(&e))?;
            }
            if text && series.len() > 1 {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()
                    .map_err(|e| err(&e))?;
            }
        }};
    }
    let mut builder = ChartBuilder::on(&root);
    builder
        .margin(20)
        .x_label_area_size(if text { 45 } else { 10 })
        .y_label_area_size(if text { 70 } else { 10 });
    if text {
        builder.caption(title, ("sans-serif", 24));
    }
    if log {
        draw!(
            builder
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(|e| err(&e))?
        );
    } else {
        draw!(
            builder
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| err(&e))?
        );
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
