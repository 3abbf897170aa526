//! Byte-for-byte comparison with the CDR that the Python `rosbags`
//! serializer wrote (`fixtures/*.cdr`, made by `fixtures/make_fixtures.py`).

mod example_values;

use std::path::PathBuf;

use ros2_msgs::nav_msgs::Odometry;
use ros2_msgs::CdrDecode;

fn fixture(name: &str) -> Vec<u8> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(format!("{name}.cdr"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn first_difference(a: &[u8], b: &[u8]) -> Option<usize> {
    a.iter()
        .zip(b)
        .position(|(x, y)| x != y)
        .or_else(|| (a.len() != b.len()).then(|| a.len().min(b.len())))
}

#[test]
fn every_example_matches_rosbags_bytes() {
    let examples = example_values::all();
    assert_eq!(examples.len(), 8);
    for ex in examples {
        let expected = fixture(ex.name);
        if let Some(at) = first_difference(&ex.cdr, &expected) {
            panic!(
                "{} ({}): differs from rosbags at byte {at}: ours {} bytes {:02x?}, rosbags {} bytes {:02x?}",
                ex.name,
                ex.type_name,
                ex.cdr.len(),
                &ex.cdr[at.saturating_sub(8)..(at + 8).min(ex.cdr.len())],
                expected.len(),
                &expected[at.saturating_sub(8)..(at + 8).min(expected.len())],
            );
        }
    }
}

#[test]
fn odometry_from_rosbags_decodes() {
    let odom = Odometry::from_cdr(&fixture("odometry")).expect("decodes");
    assert_eq!(odom, example_values::odometry());
    assert_eq!(odom.header.frame_id, "odom");
    assert_eq!(odom.child_frame_id, "base_link");
    assert_eq!(odom.pose.pose.orientation.w, 0.8);
    assert_eq!(odom.twist.covariance[35], -8.75);
}
