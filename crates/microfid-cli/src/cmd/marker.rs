//! `microfid marker`: write marker artwork (PNG, SVG or GDSII), one marker or a sheet with
//! `LAYOUT.json` (`cli-contract.md`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use microfid_artwork::gds::GdsOptions;
use microfid_artwork::{
    ArtworkFormat, ArtworkRecord, Layout, MarkerStyle, Polarity, parse_id_list, write_artwork,
};

use microfid_units::Length;

/// Options of `microfid marker`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output file (its folder is created if needed); the format follows the extension: .png (raster), .svg (vector, physical
    /// units) or .gds (GDSII mask layout).
    #[arg(long, short = 'o', value_name = "FILE")]
    pub output: PathBuf,
    /// One marker with this ID (0..=2047).
    #[arg(
        long,
        value_name = "N",
        conflicts_with = "ids",
        required_unless_present = "ids"
    )]
    pub id: Option<u16>,
    /// A sheet of markers: IDs and inclusive ranges, e.g. `0-11` or `1,16,0` (kept in order,
    /// laid out in reading order from the top-left).
    #[arg(long, value_name = "LIST")]
    pub ids: Option<String>,
    /// Markers per row of a sheet [default: ceil(sqrt(number of markers))].
    #[arg(long, value_name = "C")]
    pub cols: Option<u32>,
    /// Centre-to-centre distance of neighbouring markers, e.g. `50um` (a bare number is in the
    /// cell's unit) [default: marker side + 2 quiet zones].
    #[arg(long, value_name = "P")]
    pub pitch: Option<Length>,
    /// Physical cell size (the marker side is 6 cells), with a unit, e.g. `5um`.
    #[arg(long, value_name = "SIZE", default_value = "5um")]
    pub cell: Length,
    /// Pixels per cell in PNG output.
    #[arg(long, value_name = "P", default_value_t = 10)]
    pub cell_px: u32,
    /// Clear margin around each marker, in cells.
    #[arg(long, value_name = "CELLS", default_value_t = 1)]
    pub quiet_zone: u32,
    /// Which colour the border is (bright = bright border on a dark ground). In SVG and GDS
    /// output the drawn polygons are the bright area, i.e. the metal of a mask.
    #[arg(long, default_value = "bright", value_parser = crate::parse::polarity())]
    pub polarity: Polarity,
    /// GDSII layer of the polygons (0 to 32767).
    #[arg(long, value_name = "L", default_value_t = 1, value_parser = clap::value_parser!(i16).range(0..))]
    pub layer: i16,
    /// GDSII datatype of the polygons (0 to 32767).
    #[arg(long, value_name = "D", default_value_t = 0, value_parser = clap::value_parser!(i16).range(0..))]
    pub datatype: i16,
    /// Where to write the layout (every marker's ID, position and size). A sheet (`--ids`)
    /// writes `LAYOUT.json` beside the output by default; a single marker only with this option.
    #[arg(long, value_name = "FILE")]
    pub layout: Option<PathBuf>,
    /// Replace an existing layout file that describes another layout (without it, a
    /// `LAYOUT.json` left by another sheet is an error, and one of the same sheet is kept).
    #[arg(long)]
    pub force: bool,
    /// Write the annotated documentation picture of one marker (cell indices, bit numbers,
    /// corners, origin, axes) instead of the artwork; needs `--id` and an .svg output.
    #[arg(long)]
    pub annotate: bool,
    /// Print a JSON summary on stdout instead of the human one.
    #[arg(long)]
    pub json: bool,
}

/// Builds the layout the options describe.
fn build_layout(args: &Args) -> anyhow::Result<Layout> {
    let unit = args
        .cell
        .unit
        .with_context(|| format!("--cell {} needs a unit, e.g. `5um`", args.cell))?;
    let cell_m = args.cell.value * unit.metres();
    if !(1e-9..=1.0).contains(&cell_m) {
        bail!(
            "--cell {:e}{}: the cell size must be 1 nm to 1 m",
            args.cell.value,
            unit.symbol()
        );
    }
    let style = MarkerStyle {
        cell_size: args.cell.value,
        unit,
        quiet_zone_cells: args.quiet_zone,
        polarity: args.polarity,
    };
    let pitch = args.pitch.map(|p| p.in_unit(unit));
    let layout = match (&args.ids, args.id) {
        (Some(list), _) => {
            let ids = parse_id_list(list)?;
            let cols = match args.cols {
                Some(c) => c,
                None => (ids.len() as f64).sqrt().ceil() as u32,
            };
            Layout::sheet(&ids, cols, pitch, &style)?
        }
        (None, Some(id)) => {
            if args.cols.is_some() {
                bail!("--cols applies to a sheet (--ids), not to --id");
            }
            Layout::single(id, &style)?
        }
        (None, None) => bail!("give --id N for one marker or --ids LIST for a sheet"),
    };
    Ok(layout)
}

/// Runs `microfid marker`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let format = ArtworkFormat::from_path(&args.output)?;
    // The output's folder is created like `synth --output-dir`'s.
    if let Some(dir) = args.output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    if args.annotate {
        return run_annotate(args, format);
    }
    let layout = build_layout(args)?;
    let out = &args.output;
    let layout_path = match (&args.layout, &args.ids) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(_)) => Some(out.with_file_name("LAYOUT.json")),
        (None, None) => None,
    };
    if let Some(p) = layout_path.as_ref().filter(|p| p.exists() && !args.force) {
        // Checked before anything is written: the artwork and its layout stay a pair.
        if Layout::load(p).ok().as_ref() != Some(&layout) {
            bail!(
                "{} exists and describes another layout: give --force to replace it, or \
                 --layout FILE (or another output folder) to keep both",
                p.display()
            );
        }
    }
    let gds = GdsOptions {
        layer: args.layer,
        datatype: args.datatype,
        ..Default::default()
    };
    let mut record = write_artwork(&layout, format, args.cell_px, &gds, out)
        .with_context(|| format!("writing {}", out.display()))?;
    if let Some(p) = &layout_path {
        layout
            .save(p)
            .with_context(|| format!("writing the layout {}", p.display()))?;
        record.layout = Some(p.display().to_string());
    }
    if args.json {
        outln!("{}", serde_json::to_string(&record)?);
    } else {
        print_human(&record, args.cell_px)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The human summary, from the same record as the JSON.
fn print_human(r: &ArtworkRecord, cell_px: u32) -> anyhow::Result<()> {
    let u = &r.unit;
    let what = match r.ids.as_slice() {
        [id] => format!("marker {id}"),
        ids => format!("{} markers, {} x {}", ids.len(), r.cols, r.rows),
    };
    outln!(
        "wrote {} ({}): {what}, cell {}{u}, marker {}{u}, sheet {} x {} {u}",
        r.output,
        r.format.name(),
        r.cell_size,
        r.marker_size,
        r.sheet_size[0],
        r.sheet_size[1],
    );
    if let Some([w, h]) = r.pixels {
        outln!("  {w} x {h} pixels, {cell_px} px per cell");
    }
    if let Some(k) = r.shapes {
        let kind = if r.format == ArtworkFormat::Gds {
            "boundaries"
        } else {
            "paths"
        };
        outln!("  {k} {kind}");
    }
    if let Some(p) = &r.layout {
        outln!("  layout {p}");
    }
    Ok(())
}

/// `--annotate`: the documentation picture of one marker.
fn run_annotate(args: &Args, format: ArtworkFormat) -> anyhow::Result<ExitCode> {
    let Some(id) = args.id else {
        bail!("--annotate draws one marker: give --id N");
    };
    if format != ArtworkFormat::Svg {
        bail!("--annotate writes SVG: use an .svg output");
    }
    let text = microfid_artwork::annotate::annotated_svg(id, args.polarity)?;
    std::fs::write(&args.output, text)
        .with_context(|| format!("writing {}", args.output.display()))?;
    if args.json {
        outln!(
            "{}",
            serde_json::json!({"output": args.output.display().to_string(), "format": "svg", "annotated": true, "ids": [id]})
        );
    } else {
        outln!(
            "wrote {} (annotated picture of marker {id})",
            args.output.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
