//! Camera recording index (`frames.csv`): `Recording::from_index`, the
//! parser behind `Recording::open`, on any bytes.
#![no_main]

use std::path::Path;

use camera::recording::Recording;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = Path::new("/recordings/front");
    if let Ok(rec) = Recording::from_index(dir, data) {
        for f in &rec.frames {
            // The index may only name files inside its own directory.
            assert_eq!(
                f.path.parent(),
                Some(dir),
                "frame path {} escapes",
                f.path.display()
            );
            assert_eq!((f.meta.width, f.meta.height), (rec.width, rec.height));
        }
    }
});
