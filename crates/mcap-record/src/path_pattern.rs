//! File names from a strftime-like pattern: `%Y %m %d %H %M %S` (UTC) and
//! `%%`; anything else is kept as written.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// UTC calendar fields of a time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UtcTime {
    /// Year, e.g. 2024.
    pub year: i64,
    /// 1..=12
    pub month: u32,
    /// 1..=31
    pub day: u32,
    /// 0..=23
    pub hour: u32,
    /// 0..=59
    pub minute: u32,
    /// 0..=59
    pub second: u32,
}

impl UtcTime {
    /// The UTC fields of `t` (times before 1970 count as 1970-01-01).
    pub fn from_system_time(t: SystemTime) -> Self {
        let secs = t
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        let days = (secs / 86_400) as i64;
        let rem = secs % 86_400;
        // Howard Hinnant's civil_from_days.
        let z = days + 719_468;
        let era = z.div_euclid(146_097);
        let doe = z.rem_euclid(146_097);
        let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
        let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
        let mp = (5 * doy + 2) / 153;
        let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
        let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
        let year = yoe + era * 400 + i64::from(month <= 2);
        Self {
            year,
            month,
            day,
            hour: (rem / 3600) as u32,
            minute: (rem / 60 % 60) as u32,
            second: (rem % 60) as u32,
        }
    }
}

/// Substitutes `%Y %m %d %H %M %S %%` in `pattern` with the UTC fields of `t`.
pub fn expand(pattern: &str, t: SystemTime) -> String {
    let u = UtcTime::from_system_time(t);
    let mut out = String::with_capacity(pattern.len() + 16);
    let mut chars = pattern.chars();
    while let Some(c) = chars.next() {
        if c != '%' {
            out.push(c);
            continue;
        }
        match chars.next() {
            Some('Y') => out.push_str(&format!("{:04}", u.year)),
            Some('m') => out.push_str(&format!("{:02}", u.month)),
            Some('d') => out.push_str(&format!("{:02}", u.day)),
            Some('H') => out.push_str(&format!("{:02}", u.hour)),
            Some('M') => out.push_str(&format!("{:02}", u.minute)),
            Some('S') => out.push_str(&format!("{:02}", u.second)),
            Some('%') => out.push('%'),
            Some(other) => {
                out.push('%');
                out.push(other);
            }
            None => out.push('%'),
        }
    }
    out
}

/// `path` with `_n` inserted before its extension (`a/rec.mcap` -> `a/rec_2.mcap`).
pub fn with_counter(path: &Path, n: u32) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match path.extension() {
        Some(ext) => format!("{stem}_{n}.{}", ext.to_string_lossy()),
        None => format!("{stem}_{n}"),
    };
    path.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn expands_utc_fields() {
        // 2024-02-29T23:59:58Z
        let t = UNIX_EPOCH + Duration::from_secs(1_709_251_198);
        assert_eq!(
            expand("/data/hv_%Y%m%d_%H%M%S_%%_%q.mcap", t),
            "/data/hv_20240229_235958_%_%q.mcap"
        );
        assert_eq!(expand("%Y-%m-%d", UNIX_EPOCH), "1970-01-01");
        // 2000-03-01T00:00:00Z
        let t = UNIX_EPOCH + Duration::from_secs(951_868_800);
        assert_eq!(expand("%Y%m%d%H%M%S", t), "20000301000000");
    }

    #[test]
    fn counter_goes_before_the_extension() {
        assert_eq!(
            with_counter(Path::new("a/rec.mcap"), 2),
            PathBuf::from("a/rec_2.mcap")
        );
        assert_eq!(with_counter(Path::new("rec"), 1), PathBuf::from("rec_1"));
    }
}
