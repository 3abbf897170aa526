//! The sync-gap plot (like Figs. 13–14 of the HydraView paper): per camera
//! and scan, the chosen frame's time minus the camera's target time, in
//! ms, with the ±threshold band the synchronizer accepted frames within.
//! Axis titles carry their units, the legend names the cameras, and the
//! band says what it is and how wide.

use plotters::prelude::*;

use super::rig_top::CAMERA_COLOURS;
use super::{draw_err, encode_png, render_rgb, PlotError, FONT};

/// One camera's series.
#[derive(Clone, Debug)]
pub struct Series {
    /// The rig's name for the camera (the legend's label).
    pub name: String,
    /// (scan index, gap ms) of each decision with a frame.
    pub points: Vec<(f64, f64)>,
    /// The camera's mean threshold, ms.
    pub threshold_ms: f64,
}

/// Width of the plot, pixels.
pub const WIDTH: u32 = 960;
/// Height of the plot, pixels.
pub const HEIGHT: u32 = 480;

/// Shading of the threshold band: light enough that the lines stay legible.
const BAND_ALPHA: f64 = 0.12;

/// The legend's text for the threshold band of `series`.
pub fn band_label(series: &[Series]) -> String {
    let (lo, hi) = series.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), s| {
        (lo.min(s.threshold_ms), hi.max(s.threshold_ms))
    });
    if series.is_empty() {
        "sync threshold".to_string()
    } else if hi - lo < 0.05 {
        format!("sync threshold ±{hi:.1} ms")
    } else {
        format!("sync threshold ±{hi:.1} ms (cameras ±{lo:.1} to ±{hi:.1})")
    }
}

/// The plot as RGB8, [`WIDTH`]×[`HEIGHT`].
pub fn render_rgb_plot(series: &[Series]) -> Result<Vec<u8>, PlotError> {
    let max_x = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let max_y = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1.abs()).chain([s.threshold_ms]))
        .filter(|v| v.is_finite())
        .fold(5.0f64, f64::max);
    // Headroom above the band for the legend.
    let max_y = (max_y * 1.6 / 5.0).ceil() * 5.0;
    render_rgb(WIDTH, HEIGHT, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Sync gap per camera: chosen frame time − target time",
                (FONT, 20),
            )
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..max_x, -max_y..max_y)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc("LiDAR scan (index)")
            .y_desc("sync gap (ms)")
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:+.0}"))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(draw_err)?;
        // One band, as wide as the widest camera's threshold (the legend
        // gives the range when the cameras' differ).
        let t = series.iter().map(|s| s.threshold_ms).fold(0.0f64, f64::max);
        if t > 0.0 {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(0.0, -t), (max_x, t)],
                    BLACK.mix(BAND_ALPHA).filled(),
                )))
                .map_err(draw_err)?
                .label(band_label(series))
                .legend(|(x, y)| {
                    Rectangle::new(
                        [(x, y - 6), (x + 20, y + 6)],
                        BLACK.mix(BAND_ALPHA).filled(),
                    )
                });
        }
        for (i, s) in series.iter().enumerate() {
            let c = CAMERA_COLOURS[i % CAMERA_COLOURS.len()];
            let col = RGBColor(c[0], c[1], c[2]);
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    col.stroke_width(2),
                ))
                .map_err(draw_err)?
                .label(s.name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(3))
                });
            chart
                .draw_series(s.points.iter().map(|&p| Circle::new(p, 2, col.filled())))
                .map_err(draw_err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font((FONT, 13))
            .draw()
            .map_err(draw_err)?;
        Ok(())
    })
}

/// The plot as a PNG.
pub fn render_png(series: &[Series]) -> Result<Vec<u8>, PlotError> {
    encode_png(WIDTH, HEIGHT, &render_rgb_plot(series)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(name: &str, points: Vec<(f64, f64)>, t: f64) -> Series {
        Series {
            name: name.into(),
            points,
            threshold_ms: t,
        }
    }

    #[test]
    fn band_label_says_the_width() {
        let a = series("front", vec![], 16.66);
        let b = series("rear", vec![], 16.68);
        assert_eq!(band_label(&[a.clone(), b]), "sync threshold ±16.7 ms");
        let c = series("rear", vec![], 8.0);
        assert_eq!(
            band_label(&[a, c]),
            "sync threshold ±16.7 ms (cameras ±8.0 to ±16.7)"
        );
    }

    #[test]
    fn the_legend_shows_the_camera_names() {
        let pts = vec![(0.0, 1.0), (10.0, -2.0)];
        let a = render_rgb_plot(&[series("front", pts.clone(), 16.0)]).unwrap();
        let b = render_rgb_plot(&[series("rear_left", pts, 16.0)]).unwrap();
        let differing: Vec<usize> = (0..a.len() / 3)
            .filter(|&i| a[i * 3..i * 3 + 3] != b[i * 3..i * 3 + 3])
            .collect();
        assert!(
            differing.len() > 50,
            "the name is drawn: {}",
            differing.len()
        );
        // Only in the legend, top right.
        for &i in &differing {
            let (x, y) = (i as u32 % WIDTH, i as u32 / WIDTH);
            assert!(x > WIDTH / 2 && y < HEIGHT / 3, "pixel ({x}, {y}) changed");
        }
    }

    #[test]
    fn plot_has_camera_colours_and_the_band() {
        let s = vec![
            series("front", vec![(0.0, 1.0), (10.0, -2.0)], 16.0),
            series("rear", vec![(0.0, 8.0), (10.0, 9.0)], 16.0),
        ];
        let rgb = render_rgb_plot(&s).unwrap();
        assert_eq!(rgb.len(), (WIDTH * HEIGHT * 3) as usize);
        let count = |c: [u8; 3]| rgb.chunks(3).filter(|p| *p == c).count();
        assert!(count(CAMERA_COLOURS[0]) > 300, "front's line and swatch");
        assert!(count(CAMERA_COLOURS[1]) > 300, "rear's line and swatch");
        assert_eq!(count(CAMERA_COLOURS[2]), 0, "no third camera");
        // The band over white: 255·(1 − a).
        let band = (255.0 * (1.0 - BAND_ALPHA)) as i32;
        let shaded = rgb
            .chunks(3)
            .filter(|p| p.iter().all(|&v| (i32::from(v) - band).abs() <= 2))
            .count();
        assert!(shaded > 10_000, "threshold band: {shaded} pixels");
    }
}
