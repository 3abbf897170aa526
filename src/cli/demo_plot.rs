//! The demo's plot of sync gaps per camera over scans (like Figs. 13–14 of
//! the HydraView paper), drawn straight into an RGB buffer and written with
//! the png crate: axes with ticks and numeric labels, a dashed ±threshold
//! band, one colour per camera, and a legend of colour swatches numbered
//! by camera index.

use std::path::Path;

use anyhow::Context;

/// One camera's series: (scan index, gap ms), and its mean threshold ms.
pub struct Series {
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Threshold, ms (drawn dashed at ±).
    pub threshold_ms: f64,
}

/// Camera colours, clockwise from the front.
pub const COLOURS: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 180, 75],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 200, 200],
    [240, 50, 230],
    [128, 128, 0],
];

const W: usize = 900;
const H: usize = 420;
const LEFT: usize = 60;
const RIGHT: usize = 20;
const TOP: usize = 40;
const BOTTOM: usize = 40;

/// 3×5 digits, '-', '.', '+' for tick labels (rows top to bottom, 3 bits).
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        '.' => [0, 0, 0, 0, 2],
        _ => [0; 5],
    }
}

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = (y as usize * W + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: [u8; 3], dash: bool) {
        let n = (x1 - x0).abs().max((y1 - y0).abs()).max(1);
        for i in 0..=n {
            if dash && (i / 4) % 2 == 1 {
                continue;
            }
            let x = x0 + (x1 - x0) * i / n;
            let y = y0 + (y1 - y0) * i / n;
            self.set(x, y, c);
        }
    }

    fn dot(&mut self, x: i64, y: i64, c: [u8; 3]) {
        for dy in -1..=1 {
            for dx in -1..=1 {
                self.set(x + dx, y + dy, c);
            }
        }
    }

    /// Text at 2× scale with its top-left at (x, y).
    fn text(&mut self, x: i64, y: i64, s: &str, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        for (sx, sy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            self.set(x + k as i64 * 8 + col * 2 + sx, y + row as i64 * 2 + sy, c);
                        }
                    }
                }
            }
        }
    }
}

/// Draws the plot of `series` (one per camera) into `path`.
pub fn write_gap_plot(path: &Path, series: &[Series]) -> anyhow::Result<()> {
    let mut cv = Canvas {
        px: vec![255; W * H * 3],
    };
    let max_x = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let max_y = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1.abs()).chain([s.threshold_ms]))
        .fold(5.0f64, f64::max);
    // Round the range up to a multiple of 5 ms so ticks land on it.
    let max_y = (max_y / 5.0).ceil() * 5.0;
    let (pw, ph) = ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64);
    let px = |x: f64| (LEFT as f64 + x / max_x * pw).round() as i64;
    let py = |y: f64| (TOP as f64 + (max_y - y) / (2.0 * max_y) * ph).round() as i64;
    let black = [0, 0, 0];
    let grey = [170, 170, 170];
    // Axes and the zero line.
    cv.line((px(0.0), py(max_y)), (px(0.0), py(-max_y)), black, false);
    cv.line((px(0.0), py(-max_y)), (px(max_x), py(-max_y)), black, false);
    cv.line((px(0.0), py(0.0)), (px(max_x), py(0.0)), grey, false);
    // Y ticks every 5 ms with labels.
    let mut y = -max_y;
    while y <= max_y + 1e-9 {
        cv.line((px(0.0) - 5, py(y)), (px(0.0), py(y)), black, false);
        cv.text(4, py(y) - 5, &format!("{y:+.0}"), black);
        y += 5.0;
    }
    // X ticks every 5 scans.
    let step = if max_x > 60.0 { 20.0 } else { 5.0 };
    let mut x = 0.0;
    while x <= max_x + 1e-9 {
        cv.line((px(x), py(-max_y)), (px(x), py(-max_y) + 5), black, false);
        cv.text(px(x) - 4, py(-max_y) + 9, &format!("{x:.0}"), black);
        x += step;
    }
    for (c, s) in series.iter().enumerate() {
        let col = COLOURS[c % COLOURS.len()];
        // Threshold band of this camera, dashed in its colour.
        for t in [s.threshold_ms, -s.threshold_ms] {
            cv.line((px(0.0), py(t)), (px(max_x), py(t)), col, true);
        }
        let mut prev: Option<(i64, i64)> = None;
        for &(x, y) in &s.points {
            let p = (px(x), py(y));
            if let Some(q) = prev {
                cv.line(q, p, col, false);
            }
            cv.dot(p.0, p.1, col);
            prev = Some(p);
        }
        // Legend: swatch + camera index, along the top.
        let lx = LEFT as i64 + 10 + c as i64 * 60;
        for dy in 0..10 {
            for dx in 0..20 {
                cv.set(lx + dx, 12 + dy, col);
            }
        }
        cv.text(lx + 26, 12, &c.to_string(), black);
    }
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), W as u32, H as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc
        .write_header()
        .with_context(|| format!("writing {}", path.display()))?;
    w.write_image_data(&cv.px)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_has_camera_colours_where_the_points_are() {
        let dir = std::env::temp_dir().join(format!("hv-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("gaps.png");
        let series = vec![
            Series {
                points: vec![(0.0, 1.0), (10.0, -2.0)],
                threshold_ms: 16.0,
            },
            Series {
                points: vec![(0.0, 8.0), (10.0, 9.0)],
                threshold_ms: 16.0,
            },
        ];
        write_gap_plot(&path, &series).unwrap();
        let dec = png::Decoder::new(std::fs::File::open(&path).unwrap());
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (W as u32, H as u32));
        let count = |c: [u8; 3]| buf.chunks(3).filter(|p| *p == c).count();
        assert!(count(COLOURS[0]) > 300, "camera 0 line, band and swatch");
        assert!(count(COLOURS[1]) > 300);
        assert_eq!(count(COLOURS[2]), 0, "no third camera");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
