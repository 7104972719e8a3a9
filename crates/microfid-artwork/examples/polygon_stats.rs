//! Prints how many GDSII polygons (simple, hole-free) and SVG regions each marker needs.
//!
//! `cargo run -p microfid-artwork --example polygon_stats`
#![allow(clippy::unwrap_used)]

use microfid_artwork::{Layout, MarkerStyle, Polarity, Unit, geometry::BrightMap};

fn main() {
    for polarity in [Polarity::Bright, Polarity::Dark] {
        let style = MarkerStyle {
            cell_size: 5.0,
            unit: Unit::Micrometre,
            quiet_zone_cells: 1,
            polarity,
        };
        let mut hist = [0usize; 40];
        let (mut total, mut regions, mut worst) = (0, 0, (0, 0));
        for id in 0..2048u16 {
            let map = BrightMap::new(&Layout::single(id, &style).unwrap()).unwrap();
            let n = map.simple_polygon_indices().len();
            hist[n.min(39)] += 1;
            total += n;
            regions += map.outline_indices().len();
            if n > worst.1 {
                worst = (id, n);
            }
        }
        println!(
            "{polarity:?}: GDS polygons per marker mean {:.2}, worst {} (ID {}); SVG regions mean {:.2}",
            total as f64 / 2048.0,
            worst.1,
            worst.0,
            regions as f64 / 2048.0
        );
        let h: Vec<String> = hist
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(n, c)| format!("{n}:{c}"))
            .collect();
        println!("  histogram (polygons:markers) {}", h.join(" "));
    }
}
