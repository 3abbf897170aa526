//! PNG plots drawn with `plotters` into an RGB buffer: the rig seen from
//! above ([`rig_top`]) and the demo's sync-gap plot ([`sync_gaps`]).
//!
//! Built without plotters' default features: the bitmap backend draws into
//! memory, `png` (already a dependency) encodes it, and text goes through
//! plotters' `ab_glyph` renderer with DejaVu Sans embedded by the `dejavu`
//! crate. So no image crate, and no fontconfig or freetype: the plots look
//! the same on every host, fonts installed or not.

pub mod rig_top;
pub mod sync_gaps;

use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

/// The font family every plot names; registered once, from the embedded font.
pub const FONT: &str = "sans-serif";

/// Why a plot could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// plotters failed (a degenerate coordinate range, the font).
    #[error("drawing the plot: {0}")]
    Draw(String),
    /// PNG encoding failed.
    #[error("encoding the PNG: {0}")]
    Png(#[from] png::EncodingError),
}

/// Registers the embedded font under [`FONT`] (once per process).
fn register_font() -> Result<(), PlotError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Draw(
            "the embedded DejaVu Sans font did not load".into(),
        ))
    }
}

/// Turns any plotters error into a [`PlotError`].
pub(crate) fn draw_err(e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw(e.to_string())
}

/// An RGB8 image drawn by `draw` on a white `width`×`height` canvas.
pub fn render_rgb<F>(width: u32, height: u32, draw: F) -> Result<Vec<u8>, PlotError>
where
    F: FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<(), PlotError>,
{
    register_font()?;
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        draw(&root)?;
        root.present().map_err(draw_err)?;
    }
    Ok(rgb)
}

/// PNG (RGB8) of an image from [`render_rgb`].
pub fn encode_png(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, PlotError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header()?;
        w.write_image_data(rgb)?;
    }
    Ok(out)
}
