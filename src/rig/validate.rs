//! Checks a parsed rig once, at the edge, so that later stages can trust it.
//! Every error names the camera, the field and why.

use super::{extrinsic, Camera, Rig, RigError};

/// Largest tolerated entry of `RᵀR − I` (and of `|det R − 1|`). Tight on
/// purpose: a rotation typed with three decimals is not a rotation; write
/// `rpy_deg` instead, or all digits from the calibration tool.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// Checks the whole rig: the `[lidar]` section, every camera, and that no
/// two cameras share a name or a device.
pub fn validate(rig: &Rig) -> Result<(), RigError> {
    validate_lidar(rig)?;
    if rig.cameras.is_empty() {
        return Err(RigError::NoCameras);
    }
    for (i, cam) in rig.cameras.iter().enumerate() {
        validate_camera(i, cam)?;
    }
    for (i, a) in rig.cameras.iter().enumerate() {
        for b in &rig.cameras[i + 1..] {
            if a.name == b.name {
                return Err(duplicate("name", &a.name, a, b));
            }
            if a.device == b.device {
                return Err(duplicate("device", &a.device, a, b));
            }
        }
    }
    Ok(())
}

fn duplicate(field: &'static str, value: &str, a: &Camera, b: &Camera) -> RigError {
    RigError::Duplicate {
        field,
        value: value.to_string(),
        first: a.name.clone(),
        second: b.name.clone(),
    }
}

fn validate_lidar(rig: &Rig) -> Result<(), RigError> {
    let l = &rig.lidar;
    let bad = |field, reason: String| Err(RigError::Lidar { field, reason });
    if l.model != "auto" {
        if let Err(e) = l.model.parse::<velodyne::Model>() {
            return bad(
                "model",
                format!("{e}; use \"auto\" or a model name such as \"VLP-16\""),
            );
        }
    }
    if !(l.rpm.is_finite() && l.rpm > 0.0) {
        return bad("rpm", format!("must be a positive number, got {}", l.rpm));
    }
    if !(l.cut_azimuth_deg.is_finite() && (-360.0..=360.0).contains(&l.cut_azimuth_deg)) {
        return bad(
            "cut_azimuth_deg",
            format!("must be in [-360, 360] degrees, got {}", l.cut_azimuth_deg),
        );
    }
    Ok(())
}

/// Checks one camera; `index` names it when its name is empty.
pub fn validate_camera(index: usize, cam: &Camera) -> Result<(), RigError> {
    let who = if cam.name.is_empty() {
        format!("#{index}")
    } else {
        cam.name.clone()
    };
    let bad = |field: &'static str, reason: String| {
        Err(RigError::Camera {
            camera: who.clone(),
            field,
            reason,
        })
    };
    if cam.name.trim().is_empty() {
        return bad("name", "must not be empty".into());
    }
    if cam.device.trim().is_empty() {
        return bad("device", "must not be empty".into());
    }
    if cam.width == 0 {
        return bad("width", "must be at least 1 pixel, got 0".into());
    }
    if cam.height == 0 {
        return bad("height", "must be at least 1 pixel, got 0".into());
    }
    let positive = [("fps", cam.fps), ("fx", cam.fx), ("fy", cam.fy)];
    for (field, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            return bad(field, format!("must be a positive number, got {v}"));
        }
    }
    if !(cam.cx.is_finite() && (0.0..=f64::from(cam.width)).contains(&cam.cx)) {
        return bad(
            "cx",
            format!(
                "must lie inside the image [0, {}], got {}",
                cam.width, cam.cx
            ),
        );
    }
    if !(cam.cy.is_finite() && (0.0..=f64::from(cam.height)).contains(&cam.cy)) {
        return bad(
            "cy",
            format!(
                "must lie inside the image [0, {}], got {}",
                cam.height, cam.cy
            ),
        );
    }
    if let Some(k) = cam.distortion.iter().position(|v| !v.is_finite()) {
        let names = ["k1", "k2", "p1", "p2", "k3"];
        return bad("distortion", format!("{} is not a finite number", names[k]));
    }
    if cam.rotation.iter().flatten().any(|v| !v.is_finite()) {
        return bad("rotation", "has a non-finite entry".into());
    }
    let ortho = extrinsic::orthonormality_error(&cam.rotation);
    if ortho > ROTATION_TOLERANCE {
        return bad(
            "rotation",
            format!(
                "is not orthonormal: largest |RᵀR − I| entry is {ortho:.3e} (tolerance {ROTATION_TOLERANCE:.0e})"
            ),
        );
    }
    let det = extrinsic::determinant(&cam.rotation);
    if (det - 1.0).abs() > ROTATION_TOLERANCE {
        return bad(
            "rotation",
            format!("has determinant {det:.6}, a rotation has +1 (a reflection has −1)"),
        );
    }
    if cam.translation.iter().any(|v| !v.is_finite()) {
        return bad("translation", "has a non-finite entry".into());
    }
    if !cam.latency_ms.is_finite() {
        return bad(
            "latency_ms",
            format!("must be finite, got {}", cam.latency_ms),
        );
    }
    if !(cam.exposure_ms.is_finite() && cam.exposure_ms >= 0.0) {
        return bad(
            "exposure_ms",
            format!("must be ≥ 0, got {}", cam.exposure_ms),
        );
    }
    if let Some(g) = cam.gain {
        if !(g.is_finite() && g >= 0.0) {
            return bad("gain", format!("must be ≥ 0, got {g}"));
        }
    }
    Ok(())
}
