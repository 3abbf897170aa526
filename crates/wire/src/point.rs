//! The element of the `points` payload: one colored LiDAR point.

use bytemuck::{Pod, Zeroable};

/// A LiDAR point that fell inside a camera image, with the colour of its
/// pixel. 32 bytes, `#[repr(C)]`, no implicit padding: this is the element
/// of the `hydraview/points` payload as C, C++ and Python read it.
///
/// A point inside two overlapping cameras appears once per camera. The
/// colour is that of the pixel it projects to even when a nearer point
/// hides it there (compare `depth` with the depth layer to tell).
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
#[repr(C)]
pub struct ColoredPoint {
    /// LiDAR frame, forward, metres.
    pub x: f32,
    /// LiDAR frame, left, metres.
    pub y: f32,
    /// LiDAR frame, up, metres.
    pub z: f32,
    /// Distorted pixel column (pixel centres at integers).
    pub u: f32,
    /// Distorted pixel row.
    pub v: f32,
    /// `Z_C`, depth along the camera's optical axis, metres.
    pub depth: f32,
    /// Reflectivity byte.
    pub intensity: u8,
    /// Red of the pixel.
    pub r: u8,
    /// Green of the pixel.
    pub g: u8,
    /// Blue of the pixel.
    pub b: u8,
    /// Camera index, clockwise from the front.
    pub camera: u8,
    /// Ring (laser index by elevation, 0 = lowest).
    pub ring: u8,
    /// Always zero; keeps the size a multiple of 4 without hidden padding.
    pub reserved: [u8; 2],
}

const _: () = assert!(std::mem::size_of::<ColoredPoint>() == 32);
