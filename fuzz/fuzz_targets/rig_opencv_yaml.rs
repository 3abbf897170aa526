//! OpenCV FileStorage YAML: the generic `opencv_yaml::parse`, the intrinsics
//! reader `from_opencv_yaml`, and its writer's output reading back equal.
#![no_main]

use hydraview::rig::opencv_yaml::{from_opencv_yaml, parse, to_opencv_yaml};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = parse(text);
    let Ok(intrinsics) = from_opencv_yaml(text) else {
        return;
    };
    let written = to_opencv_yaml(&intrinsics);
    let again = from_opencv_yaml(&written)
        .unwrap_or_else(|e| panic!("written OpenCV YAML does not read back: {e}\n{written}"));
    assert_eq!(
        again, intrinsics,
        "changed through to_opencv_yaml:\n{written}"
    );
});
