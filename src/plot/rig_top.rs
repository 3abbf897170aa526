//! The rig seen from above: the LiDAR at the centre, each camera's ROI as a
//! wedge in its own colour (translucent, so overlaps show as the two
//! colours mixed, and each overlap is labelled in degrees), its optical
//! axis, and its name. Front is up, left is left (LiDAR x up, y left).
//!
//! The wedges are schematic: their radius is a fixed share of the image,
//! not a distance; their angles are the ROIs at the given depth.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{draw_err, encode_png, render_rgb, PlotError, FONT};
use crate::rig::validate::optical_axis_azimuth_deg;
use crate::rig::Rig;
use crate::roi::Roi;

/// One colour per camera (the wire format carries up to 8), in rig order.
pub const CAMERA_COLOURS: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 140, 60],
    [0, 90, 200],
    [245, 130, 48],
    [145, 30, 180],
    [0, 160, 160],
    [200, 160, 0],
    [128, 128, 128],
];

/// Opacity of a wedge: low enough that an overlap shows both colours.
pub const WEDGE_ALPHA: f64 = 0.35;

/// The view's geometry: a square image, the LiDAR at its centre.
#[derive(Clone, Copy, Debug)]
pub struct TopView {
    /// Width and height, pixels.
    pub size: u32,
}

impl TopView {
    /// The wedges' radius, pixels: room outside it for the names.
    pub fn wedge_radius(&self) -> f64 {
        f64::from(self.size) * 0.36
    }

    /// The pixel at LiDAR-frame azimuth `az_deg` (counter-clockwise from
    /// the front) and `r` pixels from the centre.
    pub fn pixel(&self, az_deg: f64, r: f64) -> (i32, i32) {
        let c = f64::from(self.size) / 2.0;
        let a = az_deg.to_radians();
        // x forward is up (−row), y left is left (−column).
        (
            (c - r * a.sin()).round() as i32,
            (c - r * a.cos()).round() as i32,
        )
    }

    /// The colour a pixel covered by the wedges of `cameras` (indices)
    /// only has: each wedge blended over the white background in turn.
    pub fn blended(cameras: &[usize]) -> [f64; 3] {
        let mut c = [255.0; 3];
        for &i in cameras {
            let w = CAMERA_COLOURS[i % CAMERA_COLOURS.len()];
            for k in 0..3 {
                c[k] = c[k] * (1.0 - WEDGE_ALPHA) + f64::from(w[k]) * WEDGE_ALPHA;
            }
        }
        c
    }

    /// The rig drawn as RGB8, ROIs at depth `depth_m`.
    pub fn render_rgb(&self, rig: &Rig, depth_m: f64) -> Result<Vec<u8>, PlotError> {
        let rois: Vec<Roi> = rig
            .cameras
            .iter()
            .map(|c| Roi::of_camera(c, depth_m))
            .collect();
        let r = self.wedge_radius();
        let label_size = (f64::from(self.size) / 40.0).max(10.0);
        render_rgb(self.size, self.size, |area| {
            for (i, roi) in rois.iter().enumerate() {
                let col = CAMERA_COLOURS[i % CAMERA_COLOURS.len()];
                let rgb = RGBColor(col[0], col[1], col[2]);
                let width = roi.width_deg();
                // A fan: the centre, then the arc every half degree.
                let steps = (width * 2.0).ceil().max(1.0) as usize;
                let mut pts = vec![self.pixel(0.0, 0.0)];
                pts.extend(
                    (0..=steps)
                        .map(|k| self.pixel(roi.min_deg + width * k as f64 / steps as f64, r)),
                );
                area.draw(&Polygon::new(pts.clone(), rgb.mix(WEDGE_ALPHA).filled()))
                    .map_err(draw_err)?;
                pts.push(self.pixel(0.0, 0.0));
                area.draw(&PathElement::new(pts, rgb.stroke_width(1)))
                    .map_err(draw_err)?;
            }
            for (i, cam) in rig.cameras.iter().enumerate() {
                let col = CAMERA_COLOURS[i % CAMERA_COLOURS.len()];
                let rgb = RGBColor(col[0], col[1], col[2]);
                let axis = optical_axis_azimuth_deg(cam);
                area.draw(&PathElement::new(
                    vec![self.pixel(axis, r * 0.08), self.pixel(axis, r * 1.04)],
                    rgb.stroke_width(2),
                ))
                .map_err(draw_err)?;
                let style = TextStyle::from((FONT, label_size).into_font())
                    .color(&BLACK)
                    .pos(Pos::new(HPos::Center, VPos::Center));
                let at = self.pixel(rois[i].center_deg(), r * 1.17);
                area.draw(&Text::new(cam.name.clone(), at, style))
                    .map_err(draw_err)?;
            }
            // Each overlap with the clockwise neighbour, at the arc where
            // the two wedges meet.
            let n = rois.len();
            if n > 1 {
                for i in 0..n {
                    let next = (i + 1) % n;
                    let o = rois[i].overlap_deg(&rois[next]);
                    let style = TextStyle::from((FONT, label_size * 0.8).into_font())
                        .color(&RGBColor(60, 60, 60))
                        .pos(Pos::new(HPos::Center, VPos::Center));
                    // Overlap with next: from rois[i].min_deg (its clockwise edge)
                    // counter-clockwise to next.max_deg, `o` degrees on.
                    let at = self.pixel(rois[i].min_deg + o / 2.0, r * 0.78);
                    area.draw(&Text::new(format!("{o:+.1}°"), at, style))
                        .map_err(draw_err)?;
                }
            }
            let centre = self.pixel(0.0, 0.0);
            area.draw(&Circle::new(centre, (r * 0.05) as i32, BLACK.filled()))
                .map_err(draw_err)?;
            let style = TextStyle::from((FONT, label_size).into_font())
                .color(&BLACK)
                .pos(Pos::new(HPos::Left, VPos::Top));
            area.draw(&Text::new(
                format!(
                    "LiDAR {} at the centre; front up; ROIs at {depth_m} m",
                    rig.lidar.model
                ),
                (8, 8),
                style,
            ))
            .map_err(draw_err)?;
            Ok(())
        })
    }

    /// The rig drawn as a PNG.
    pub fn render_png(&self, rig: &Rig, depth_m: f64) -> Result<Vec<u8>, PlotError> {
        let rgb = self.render_rgb(rig, depth_m)?;
        encode_png(self.size, self.size, &rgb)
    }
}
