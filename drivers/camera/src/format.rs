//! Pixel formats, what a device offers, and picking the mode a config asks for.
//!
//! Negotiation is a pure function over the capability list the device reported, so that the
//! "cannot give what the config asks" error, which lists what it *can* give, is tested
//! without hardware.

use std::fmt;
use std::path::PathBuf;

/// The pixel formats the driver captures and decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    /// Motion JPEG: each buffer one JPEG image (often without Huffman tables).
    Mjpeg,
    /// YUYV 4:2:2, packed: Y0 U Y1 V for every two pixels.
    Yuyv,
}

impl PixelFormat {
    /// The V4L2 four-character code.
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            PixelFormat::Mjpeg => *b"MJPG",
            PixelFormat::Yuyv => *b"YUYV",
        }
    }

    /// The format for a four-character code, if it is one we handle.
    pub fn from_fourcc(code: [u8; 4]) -> Option<Self> {
        match &code {
            b"MJPG" | b"JPEG" => Some(PixelFormat::Mjpeg),
            b"YUYV" | b"YUY2" => Some(PixelFormat::Yuyv),
            _ => None,
        }
    }

    /// Parse a config string: `"MJPG"`, `"MJPEG"`, `"YUYV"` (any case).
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_uppercase().as_str() {
            "MJPG" | "MJPEG" | "JPEG" => Some(PixelFormat::Mjpeg),
            "YUYV" | "YUY2" => Some(PixelFormat::Yuyv),
            _ => None,
        }
    }

    /// File extension for one frame in a recording.
    pub fn extension(self) -> &'static str {
        match self {
            PixelFormat::Mjpeg => "jpg",
            PixelFormat::Yuyv => "yuyv",
        }
    }
}

impl fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(fourcc_str(self.fourcc()).as_str())
    }
}

/// A four-character code as text (non-printable bytes as `?`).
pub fn fourcc_str(code: [u8; 4]) -> String {
    code.iter()
        .map(|&b| {
            if b.is_ascii_graphic() || b == b' ' {
                b as char
            } else {
                '?'
            }
        })
        .collect()
}

/// A frame interval as a fraction of a second (V4L2 gives intervals, not rates).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Interval {
    /// Numerator (seconds).
    pub numerator: u32,
    /// Denominator.
    pub denominator: u32,
}

impl Interval {
    /// Frames per second, or 0 for a degenerate interval.
    pub fn fps(self) -> f64 {
        if self.numerator == 0 {
            0.0
        } else {
            f64::from(self.denominator) / f64::from(self.numerator)
        }
    }

    /// Whether this interval is `fps` frames per second, within 0.5 %.
    pub fn matches_fps(self, fps: u32) -> bool {
        fps > 0 && (self.fps() - f64::from(fps)).abs() <= f64::from(fps) * 0.005
    }
}

/// The frame intervals a device offers for one format and size.
#[derive(Debug, Clone, PartialEq)]
pub enum Intervals {
    /// A list of discrete intervals.
    Discrete(Vec<Interval>),
    /// Any interval between min and max (stepwise/continuous); the driver rounds.
    Range {
        /// Shortest interval (highest rate).
        min: Interval,
        /// Longest interval (lowest rate).
        max: Interval,
    },
}

impl Intervals {
    fn offers(&self, fps: u32) -> bool {
        match self {
            Intervals::Discrete(list) => list.iter().any(|i| i.matches_fps(fps)),
            Intervals::Range { min, max } => {
                let f = f64::from(fps);
                f <= min.fps() * 1.005 && f >= max.fps() * 0.995
            }
        }
    }
}

impl fmt::Display for Intervals {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Intervals::Discrete(list) => {
                let rates: Vec<String> = list.iter().map(|i| format!("{:.4}", i.fps())).collect();
                let rates: Vec<String> = rates
                    .iter()
                    .map(|r| r.trim_end_matches('0').trim_end_matches('.').to_string())
                    .collect();
                write!(f, "{} fps", rates.join("/"))
            }
            Intervals::Range { min, max } => {
                write!(f, "{:.1}–{:.1} fps", max.fps(), min.fps())
            }
        }
    }
}

/// One frame size a device offers for a format, with its rates.
#[derive(Debug, Clone, PartialEq)]
pub struct SizeCaps {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Frame rates offered at this size.
    pub intervals: Intervals,
}

/// One pixel format a device offers.
#[derive(Debug, Clone, PartialEq)]
pub struct FormatCaps {
    /// The four-character code.
    pub fourcc: [u8; 4],
    /// The driver's description ("Motion-JPEG").
    pub description: String,
    /// Discrete sizes (stepwise sizes are listed by their min and max).
    pub sizes: Vec<SizeCaps>,
}

/// Everything a device offers, as enumerated through VIDIOC_ENUM_FMT/FRAMESIZES/FRAMEINTERVALS.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DeviceCaps {
    /// Formats in the driver's order.
    pub formats: Vec<FormatCaps>,
}

impl fmt::Display for DeviceCaps {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.formats.is_empty() {
            return f.write_str("(no capture formats)");
        }
        for (i, fmt_caps) in self.formats.iter().enumerate() {
            if i > 0 {
                f.write_str("; ")?;
            }
            write!(
                f,
                "{} ({}):",
                fourcc_str(fmt_caps.fourcc),
                fmt_caps.description
            )?;
            for s in &fmt_caps.sizes {
                write!(f, " {}x{}@{}", s.width, s.height, s.intervals)?;
            }
        }
        Ok(())
    }
}

/// What the config asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModeRequest {
    /// Pixel format.
    pub format: PixelFormat,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
}

impl fmt::Display for ModeRequest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {}x{}@{} fps",
            self.format, self.width, self.height, self.fps
        )
    }
}

/// The device cannot give what the config asks; the message lists what it can.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{device}: cannot capture {asked}: {missing}; the device supports {supported}")]
pub struct NegotiationError {
    /// Device path.
    pub device: PathBuf,
    /// The request.
    pub asked: ModeRequest,
    /// Which part failed ("no MJPG format", "no 640x480 size for MJPG", …).
    pub missing: String,
    /// Everything the device offers.
    pub supported: DeviceCaps,
}

/// Check `asked` against what the device reported; the error lists the device's offer.
pub fn negotiate(
    device: &std::path::Path,
    caps: &DeviceCaps,
    asked: ModeRequest,
) -> Result<ModeRequest, NegotiationError> {
    let fail = |missing: String| NegotiationError {
        device: device.to_path_buf(),
        asked,
        missing,
        supported: caps.clone(),
    };
    let fmt_caps = caps
        .formats
        .iter()
        .find(|f| PixelFormat::from_fourcc(f.fourcc) == Some(asked.format))
        .ok_or_else(|| fail(format!("no {} format", asked.format)))?;
    let size = fmt_caps
        .sizes
        .iter()
        .find(|s| s.width == asked.width && s.height == asked.height)
        .ok_or_else(|| {
            fail(format!(
                "no {}x{} size for {}",
                asked.width, asked.height, asked.format
            ))
        })?;
    if !size.intervals.offers(asked.fps) {
        return Err(fail(format!(
            "no {} fps at {}x{} {}",
            asked.fps, asked.width, asked.height, asked.format
        )));
    }
    Ok(asked)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn iv(n: u32, d: u32) -> Interval {
        Interval {
            numerator: n,
            denominator: d,
        }
    }

    fn webcam() -> DeviceCaps {
        DeviceCaps {
            formats: vec![
                FormatCaps {
                    fourcc: *b"MJPG",
                    description: "Motion-JPEG".into(),
                    sizes: vec![
                        SizeCaps {
                            width: 640,
                            height: 480,
                            intervals: Intervals::Discrete(vec![iv(1, 30), iv(1, 15)]),
                        },
                        SizeCaps {
                            width: 1280,
                            height: 720,
                            intervals: Intervals::Discrete(vec![iv(1, 30)]),
                        },
                    ],
                },
                FormatCaps {
                    fourcc: *b"YUYV",
                    description: "YUYV 4:2:2".into(),
                    sizes: vec![SizeCaps {
                        width: 640,
                        height: 480,
                        intervals: Intervals::Range {
                            min: iv(1, 30),
                            max: iv(1, 5),
                        },
                    }],
                },
            ],
        }
    }

    fn req(format: PixelFormat, width: u32, height: u32, fps: u32) -> ModeRequest {
        ModeRequest {
            format,
            width,
            height,
            fps,
        }
    }

    #[test]
    fn accepts_offered_modes() {
        let dev = Path::new("/dev/video0");
        assert!(negotiate(dev, &webcam(), req(PixelFormat::Mjpeg, 640, 480, 30)).is_ok());
        assert!(negotiate(dev, &webcam(), req(PixelFormat::Mjpeg, 640, 480, 15)).is_ok());
        assert!(negotiate(dev, &webcam(), req(PixelFormat::Yuyv, 640, 480, 10)).is_ok());
    }

    #[test]
    fn refusal_lists_what_the_device_supports() {
        let dev = Path::new("/dev/v4l/by-path/usb-0:1");
        let e = negotiate(dev, &webcam(), req(PixelFormat::Mjpeg, 800, 600, 30)).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("no 800x600 size for MJPG"), "{msg}");
        assert!(msg.contains("640x480@30/15 fps"), "{msg}");
        assert!(msg.contains("1280x720@30 fps"), "{msg}");
        assert!(
            msg.contains("YUYV (YUYV 4:2:2): 640x480@5.0–30.0 fps"),
            "{msg}"
        );
        assert!(msg.contains("usb-0:1"), "{msg}");

        let e = negotiate(dev, &webcam(), req(PixelFormat::Mjpeg, 1280, 720, 60)).unwrap_err();
        assert!(e.to_string().contains("no 60 fps at 1280x720 MJPG"), "{e}");
        let e = negotiate(dev, &webcam(), req(PixelFormat::Yuyv, 640, 480, 60)).unwrap_err();
        assert!(e.to_string().contains("no 60 fps"), "{e}");
        let only_yuyv = DeviceCaps {
            formats: vec![webcam().formats[1].clone()],
        };
        let e = negotiate(dev, &only_yuyv, req(PixelFormat::Mjpeg, 640, 480, 30)).unwrap_err();
        assert!(e.to_string().contains("no MJPG format"), "{e}");
    }

    #[test]
    fn fourcc_round_trip_and_parse() {
        for f in [PixelFormat::Mjpeg, PixelFormat::Yuyv] {
            assert_eq!(PixelFormat::from_fourcc(f.fourcc()), Some(f));
            assert_eq!(PixelFormat::parse(&f.to_string()), Some(f));
        }
        assert_eq!(PixelFormat::parse("mjpeg"), Some(PixelFormat::Mjpeg));
        assert_eq!(PixelFormat::parse("H264"), None);
        assert_eq!(fourcc_str([b'M', b'J', 0, 1]), "MJ??");
    }
}
